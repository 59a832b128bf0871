"""gymnasium tasks and SB3-style policies in the loop (dropdagger.bridge)."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest

from dropdagger import bridge, rules
from dropdagger.loop import dagger


class Proportional:
    """A policy with SB3's predict: torque against the pendulum's angle and speed (it cannot swing it up)."""

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        cos, sin, speed = np.moveaxis(np.atleast_2d(observation), -1, 0)
        return np.clip(-(2.0 * np.arctan2(sin, cos) + 0.5 * speed), -2, 2)[:, None].astype(np.float32), None


def test_the_adapter_keeps_dm_envs_ending_kinds_and_the_seed() -> None:
    task = bridge.gym_task("Pendulum-v1")
    env = task(7)
    first = env.reset()
    assert first.first() and first.observation[bridge.KEY].shape == (3,)
    assert env.observation_spec()[bridge.KEY].shape == (3,) and env.action_spec().maximum.tolist() == [2.0]
    again = task(7).reset()
    np.testing.assert_array_equal(first.observation[bridge.KEY], again.observation[bridge.KEY])  # same seed, same start
    steps = [env.step(np.array([5.0])) for _ in range(200)]  # clipped to the bound
    assert steps[-1].last() and steps[-1].discount == 1.0  # Pendulum's time limit is a truncation
    assert all(s.mid() for s in steps[:-1]) and env.step(np.zeros(1)).first()  # then a new episode

    class Falls(gymnasium.Env):
        observation_space = gymnasium.spaces.Box(-1, 1, (1,))
        action_space = gymnasium.spaces.Box(-1, 1, (1,))

        def reset(self, *, seed=None, options=None):
            return np.zeros(1, np.float32), {}

        def step(self, action):
            return np.zeros(1, np.float32), 1.0, True, False, {}

    ended = bridge.DmEnvFromGym(Falls())
    ended.reset()
    assert ended.step(np.zeros(1)).discount == 0.0  # a termination


def test_bad_spaces_and_policies_are_named() -> None:
    with pytest.raises(ValueError, match="action space must be a gymnasium Box"):
        bridge.gym_task("CartPole-v1")
    with pytest.raises(ValueError, match="predict"):
        bridge.PolicyExpert(object(), (3,), (1,))

    class ActionsOnly:  # predict without SB3's (actions, state) pair
        def predict(self, observation, deterministic=True):
            return Proportional().predict(observation)[0]

    expert = bridge.PolicyExpert(ActionsOnly(), (3,), (1,))
    with pytest.raises(ValueError, match=r"ActionsOnly.predict must return \(actions, state\)"):
        expert.batch({bridge.KEY: np.zeros((1, 3))})


def test_the_loop_closes_every_gymnasium_environment_it_replaces() -> None:
    made, closed = [], []

    class Counted(gymnasium.Wrapper):
        def __init__(self):
            super().__init__(gymnasium.make("Pendulum-v1", max_episode_steps=5))
            made.append(self)

        def close(self):
            closed.append(self)
            super().close()

    task = bridge.gym_task(Counted)
    config = dagger.DaggerConfig(epochs=2, episodes=3, eval_episodes=3)
    probe = task(random=0)
    expert = bridge.PolicyExpert.for_env(Proportional(), probe)
    probe.close()
    dagger.run(task, expert, rules.BehaviorCloning(), config, seed=0)
    alive = [env for env in made if env not in closed]
    assert len(made) > 10 and len(alive) <= 3  # at most the batch's own, still in use when the run ends


def test_dropout_dagger_runs_on_a_gymnasium_task_with_a_policy_expert() -> None:
    task = bridge.gym_task("Pendulum-v1")
    expert = bridge.PolicyExpert.for_env(Proportional(), task(random=0))
    config = dagger.DaggerConfig(epochs=2, episodes=2, eval_episodes=2)
    records = dagger.run(task, expert, rules.DropoutDAgger(tau=0.5), config, seed=0)
    again = dagger.run(task, expert, rules.DropoutDAgger(tau=0.5), config, seed=0)
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("time_")} for r in rows]  # noqa: E731
    assert len(records) == 2 and strip(records) == strip(again)  # reproducible from the seed
    assert records[0]["novice_fraction"] == 0.0 and records[1]["dataset_size"] == 800  # 2 epochs of 2 x 200 states
    assert np.isfinite(records[0]["expert_return"]) and records[0]["expert_return"] < 0  # Pendulum pays costs


def test_the_default_novice_sees_a_small_observation_whole_and_its_folder_says_so(tmp_path) -> None:
    """Pendulum's 3 numbers are not dropped by the default novice (`NoviceConfig.for_observations`),
    and the run's recorded identity names that, unlike a run of the paper's input dropout."""
    import json

    from dropdagger.novice import NoviceConfig

    task = bridge.gym_task("Pendulum-v1", max_episode_steps=5)
    expert = bridge.PolicyExpert.for_env(Proportional(), task(0))
    config = dagger.DaggerConfig(epochs=1, episodes=2, eval_episodes=2, novice=NoviceConfig(train_epochs=1))
    dagger.run(task, expert, rules.BehaviorCloning(), config, seed=0, out=tmp_path / "auto")
    recorded = json.loads((tmp_path / "auto" / "config.json").read_text())["config"]["novice"]
    assert recorded["dropout_inputs"] is False
    spec = dagger.RunSpec(task, expert, rules.BehaviorCloning(), config)
    assert spec.identity(3) == dagger.RunSpec(task, expert, rules.BehaviorCloning(), dataclasses.replace(
        config, novice=NoviceConfig(train_epochs=1, dropout_inputs=False))).identity()
    assert spec.identity(100)["config"]["novice"]["dropout_inputs"] is True


class _Faulty(gymnasium.Env):
    """A small environment whose reset or step goes wrong in a given way."""

    observation_space = gymnasium.spaces.Box(-1, 1, (2,))
    action_space = gymnasium.spaces.Box(-1, 1, (1,))

    def __init__(self, reset=None, step=None) -> None:
        self.bad_reset, self.bad_step = reset, step

    def reset(self, *, seed=None, options=None):
        return self.bad_reset() if self.bad_reset else (np.zeros(2, np.float32), {})

    def step(self, action):
        return self.bad_step() if self.bad_step else (np.zeros(2, np.float32), 0.0, False, False, {})


class _Still:
    """A policy with SB3's predict that always answers 0."""

    def predict(self, observation, deterministic=True):
        return np.zeros((len(observation), 1), np.float32), None


def _boom():
    raise RuntimeError("the simulator died")


@pytest.mark.parametrize("faults, match", [
    ({"reset": lambda: (np.zeros(3), {})}, r"its reset returned an observation of shape \(3,\), not its observation "
                                           r"space's \(2,\)"),
    ({"reset": lambda: (np.array([np.nan, 0.0]), {})}, r"its reset returned a non-finite observation: \[nan, 0.0\]"),
    ({"reset": lambda: (np.array(["a", "b"]), {})}, r"its reset returned an observation that is not numbers"),
    ({"reset": lambda: np.zeros(2)}, r"its reset must return \(observation, info\) as gymnasium's API does, got ndarray"),
    ({"step": _boom}, r"its step raised RuntimeError: the simulator died"),
    ({"step": lambda: (np.zeros(2), 0.0, False, {})}, r"its step must return \(observation, reward, terminated, truncated, "
                                                      r"info\) as gymnasium's API does, got a 4-tuple \(gym's old 4-tuple step\)"),
    ({"step": lambda: (np.zeros(2), "much", False, False, {})}, r"its step returned the reward 'much', not a finite number"),
])
def test_a_faulty_gymnasium_environment_is_named_not_the_expert(faults, match: str) -> None:
    task = bridge.gym_task(lambda: _Faulty(**faults)) if "step" in faults else None
    env = bridge.DmEnvFromGym(_Faulty(**faults))
    with pytest.raises(ValueError, match=r"^gymnasium environment _Faulty: " + match):
        env.reset()
        env.step(np.zeros(1))
    if task is not None:  # in the loop, the same line (not the expert's or the rule's)
        expert = bridge.PolicyExpert(_Still(), (2,), (1,))
        with pytest.raises(ValueError, match=r"gymnasium environment _Faulty: " + match):
            dagger.run(task, expert, rules.BehaviorCloning(), dagger.DaggerConfig(epochs=1, episodes=1, eval_episodes=1))

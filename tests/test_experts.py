"""The shipped HalfCheetah experts (per convention, frame skip and variant), sampling experts,
and the experts' registry."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from dropdagger import tasks
from dropdagger import experts
from dropdagger.experts.half_cheetah import (
    WEIGHTS, HalfCheetahExpert, MLPPolicy, load_policy, save_policy, shipped, weights_path,
)

# Well under the measured mean over 50 episodes (see docs/experts.md and the weights' record).
RETURN_THRESHOLD = 0.75


def _returns(expert: HalfCheetahExpert, seeds, **task_kwargs) -> list[float]:
    returns = []
    for seed in seeds:
        env = tasks.load("half_cheetah", "run", task_kwargs={"random": seed, **task_kwargs})
        timestep, total = env.reset(), 0.0
        while not timestep.last():
            timestep = env.step(expert(timestep.observation))
            total += timestep.reward
        returns.append(total)
    return returns


@pytest.mark.parametrize("convention, frame_skip, floor", [("rllab", 1, 150), ("rllab", 5, 400), ("gym", 5, 300)])
def test_shipped_expert_runs_well(convention: str, frame_skip: int, floor: float) -> None:
    env = tasks.load("half_cheetah", "run", task_kwargs={"frame_skip": frame_skip, "convention": convention})
    expert = HalfCheetahExpert.for_task(env)
    assert expert.observation_shapes == {"state": env.observation_spec()["state"].shape}
    measured = expert.record["eval_50"]["mean"]
    assert measured > floor
    returns = _returns(expert, range(100, 103), frame_skip=frame_skip, convention=convention)
    assert min(returns) > RETURN_THRESHOLD * measured, (returns, measured)


def test_stochastic_variant_samples_as_recorded() -> None:
    expert = HalfCheetahExpert.load(frame_skip=5, variant="stochastic", stochastic=True)
    sampled = expert.record["eval_50_sampled"]
    assert expert.policy.log_std is not None and sampled["mean"] > 300
    np.testing.assert_allclose(np.exp(expert.policy.log_std.numpy()), sampled["std_of_actions"], atol=1e-4)
    expert.reseed(0)
    returns = _returns(expert, range(100, 103))
    assert min(returns) > RETURN_THRESHOLD * sampled["mean"], (returns, sampled)


def test_expert_is_deterministic_and_batched() -> None:
    expert = experts.load("half_cheetah")
    obs = np.random.default_rng(0).normal(size=(5, 20))
    batch = expert.batch({"state": obs})
    assert batch.shape == (5, 6) and np.all(np.abs(batch) <= 1)
    np.testing.assert_allclose(expert({"state": obs[2]}), batch[2], atol=1e-6)
    np.testing.assert_array_equal(expert.batch({"state": obs}), batch)


def test_corrupt_or_mismatched_weights_fail_loudly(tmp_path) -> None:
    copy = tmp_path / "expert.pt"
    shutil.copy(WEIGHTS, copy)
    shutil.copy(WEIGHTS.with_suffix(".json"), copy.with_suffix(".json"))
    load_policy(copy)  # a faithful copy loads
    data = bytearray(copy.read_bytes())
    data[len(data) // 2] ^= 0xFF
    copy.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt"):
        load_policy(copy)
    wrong = tmp_path / "wrong.pt"
    save_policy(MLPPolicy(7, 2), wrong, {})
    with pytest.raises(ValueError, match=r"expected 20 -> 6 \(rllab convention\) or 17 -> 6 \(gym convention\)"):
        load_policy(wrong)
    with pytest.raises(FileNotFoundError, match="train-expert"):
        load_policy(tmp_path / "missing.pt")


def test_round_trip_keeps_every_option(tmp_path) -> None:
    policy = MLPPolicy(20, 6, (8, 8), activation="tanh", squash=False, obs_clip=10.0)
    with torch.no_grad():
        policy.obs_mean.fill_(0.5)
    save_policy(policy, tmp_path / "p.pt", {"note": "test"})
    loaded, record = load_policy(tmp_path / "p.pt")
    obs = torch.randn(4, 20) * 20
    torch.testing.assert_close(loaded(obs), policy(obs))
    assert record["note"] == "test" and json.loads((tmp_path / "p.json").read_text())["sha256"]


@pytest.mark.parametrize("observation, match", [
    ({"novice_state": np.zeros(20)}, "missing"),
    ({"state": np.zeros(19)}, r"shape \(20,\)"),
    ({"state": np.full(20, np.nan)}, "finite"),
    ([0.0] * 20, "dict"),
])
def test_bad_observations(observation, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        HalfCheetahExpert.load()(observation)


def test_expert_matches_the_tasks_frame_skip(tmp_path) -> None:
    env = tasks.load("half_cheetah", "run", task_kwargs={"frame_skip": 3})
    with pytest.raises(ValueError, match=r"frame_skip=3; experts ship for frame_skip in \[1, 5\]"):
        experts.load("half_cheetah", env=env)
    with pytest.raises(ValueError, match="frame_skip=1, not 5"):
        HalfCheetahExpert.load(WEIGHTS, frame_skip=5)
    assert experts.load("half_cheetah", env=tasks.load("half_cheetah", "run")).record["eval_50"]["mean"] > 150


def test_a_users_task_on_the_half_cheetah_physics_gets_the_expert() -> None:
    """Matched by its physics and control timestep, not by an attribute of the task."""
    from dm_control.rl import control
    from dm_control.suite import base

    from dropdagger.tasks import half_cheetah

    class Sprint(base.Task):  # a user's own task: no ImitationTask declarations
        def initialize_episode(self, physics):
            pass

        def get_observation(self, physics):
            return {"position": physics.data.qpos.copy()}

        def get_reward(self, physics):
            return float(physics.named.data.qvel["rootx"])

    physics = half_cheetah.Physics.from_xml_string(*half_cheetah.get_model_and_assets())
    for n_sub_steps in (1, 5):
        env = control.Environment(physics, Sprint(), n_sub_steps=n_sub_steps, time_limit=1.0)
        assert experts.load("half_cheetah", env=env).record["config"]["frame_skip"] == n_sub_steps
    room = tasks.load("dubins_room", "exit")
    with pytest.raises(ValueError, match="half_cheetah physics"):
        experts.load("half_cheetah", env=room)


def test_unknown_domain_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="dubins_room"):
        experts.load("cartpole")


def test_registry_follows_the_tasks_convention_and_frame_skip() -> None:
    for kwargs, size in [({"frame_skip": 1}, 20), ({}, 20), ({"convention": "gym"}, 17)]:
        env = tasks.load("half_cheetah", "run", task_kwargs=kwargs)
        expert = HalfCheetahExpert.for_task(env)
        assert expert.record["config"]["frame_skip"] == env.task.frame_skip
        assert expert.observation_shapes == {"state": (size,)}
    assert HalfCheetahExpert.load().record["config"]["frame_skip"] == 5  # no task: the default task's expert


def test_experts_load_follows_the_tasks_convention_and_default_frame_skip() -> None:
    gym = experts.load("half_cheetah", env=tasks.load("half_cheetah", "run", task_kwargs={"convention": "gym"}))
    assert gym.observation_shapes == {"state": (17,)}
    assert experts.load("half_cheetah").record["config"]["frame_skip"] == 5


def test_expert_names_and_mismatched_conventions() -> None:
    assert weights_path(5).name == "half_cheetah_expert_fs5.pt" and weights_path(1) == WEIGHTS
    assert weights_path(5, "gym").name == "half_cheetah_expert_gym_fs5.pt"
    assert weights_path(5, variant="stochastic").name == "half_cheetah_expert_fs5_stochastic.pt"
    assert {("rllab", 1, None), ("rllab", 5, None), ("gym", 5, None), ("rllab", 5, "stochastic")} <= set(shipped())
    with pytest.raises(ValueError, match=r"gym convention at frame_skip=1; experts ship for frame_skip in \[5\]"):
        HalfCheetahExpert.load(frame_skip=1, convention="gym")
    with pytest.raises(ValueError, match="trained for the rllab convention .20-d observation., not the gym"):
        HalfCheetahExpert.load(weights_path(5), frame_skip=5, convention="gym")
    with pytest.raises(ValueError, match="convention must be one of"):
        HalfCheetahExpert.load(convention="Gym")
    with pytest.raises(ValueError, match=r"variant must be .*got 'Stochastic!'"):
        HalfCheetahExpert.load(variant="Stochastic!")
    gym = HalfCheetahExpert.load(convention="gym")
    with pytest.raises(ValueError, match=r"shape \(17,\)"):
        gym({"state": np.zeros(20)})


def _gaussian_policy(log_std: list[float], obs_size: int = 20) -> MLPPolicy:
    """A TRPO-like policy whose mean is 0 everywhere, so samples show the noise alone."""
    policy = MLPPolicy(obs_size, 6, (8, 8), activation="tanh", squash=False)
    with torch.no_grad():
        policy.mu.weight.zero_()
        policy.mu.bias.zero_()
    policy.log_std = torch.log(torch.tensor(log_std))
    return policy


def test_stochastic_expert_is_seeded_and_round_trips(tmp_path) -> None:
    save_policy(_gaussian_policy([0.3] * 6), tmp_path / "p.pt", {"config": {"frame_skip": 5}})
    expert = HalfCheetahExpert.load(tmp_path / "p.pt", stochastic=True)
    torch.testing.assert_close(expert.policy.log_std, torch.log(torch.full((6,), 0.3)))
    obs = {"state": np.random.default_rng(0).normal(size=(4, 20))}
    expert.reseed(7)
    first = np.stack([expert.batch(obs), expert.batch(obs)])
    expert.reseed(7)
    np.testing.assert_array_equal(np.stack([expert.batch(obs), expert.batch(obs)]), first)
    assert not np.array_equal(first[0], first[1])  # fresh noise every query
    expert.reseed(8)
    assert not np.array_equal(expert.batch(obs), first[0])
    mean = HalfCheetahExpert.load(tmp_path / "p.pt")  # the same weights act with the mean by default
    np.testing.assert_array_equal(mean.batch(obs), np.zeros((4, 6)))


def test_sampled_actions_have_the_policys_std_and_are_clipped() -> None:
    std = [0.05, 0.1, 0.2, 0.3, 0.25, 2.0]
    expert = HalfCheetahExpert(_gaussian_policy(std), stochastic=True)
    expert.reseed(0)
    actions = expert.batch({"state": np.zeros((20_000, 20))})
    np.testing.assert_allclose(actions[:, :5].std(axis=0), std[:5], rtol=0.03)
    np.testing.assert_allclose(actions[:, :5].mean(axis=0), 0.0, atol=0.01)
    assert np.abs(actions).max() == 1.0 and np.mean(np.abs(actions[:, 5]) == 1.0) > 0.5  # std 2: mostly clipped


def test_stochastic_needs_log_std() -> None:
    assert load_policy(weights_path(5))[0].log_std is None  # files from before log_std still load
    with pytest.raises(ValueError, match="stochastic=True needs weights with the policy's log_std"):
        HalfCheetahExpert.load(stochastic=True)
    with pytest.raises(ValueError, match="stochastic must be True or False"):
        HalfCheetahExpert(_gaussian_policy([0.1] * 6), stochastic="yes")


def test_stochastic_expert_acts_with_samples_and_labels_with_the_mean() -> None:
    expert = HalfCheetahExpert(_gaussian_policy([0.2] * 6), stochastic=True)
    obs = {"state": np.zeros((500, 20))}
    expert.reseed(1)
    actions, labels = expert.propose(obs)
    np.testing.assert_array_equal(labels, np.zeros((500, 6)))
    assert actions.std() == pytest.approx(0.2, rel=0.1)
    expert.reseed(1)
    np.testing.assert_array_equal(expert.batch(obs), actions)  # one draw per query, as `batch`
    mean = HalfCheetahExpert(expert.policy)
    np.testing.assert_array_equal(*mean.propose(obs))  # a mean expert acts as it labels


def test_identity_names_the_weights_and_the_mode() -> None:
    shipped_expert = HalfCheetahExpert.load()
    assert shipped_expert.identity() == {"expert": "HalfCheetahExpert", "weights": shipped_expert.record["sha256"],
                                         "stochastic": False}
    sampling = HalfCheetahExpert.load(variant="stochastic", stochastic=True)
    assert sampling.identity()["stochastic"] and sampling.identity()["weights"] != shipped_expert.identity()["weights"]
    a, b = (HalfCheetahExpert(_gaussian_policy([s] * 6)).identity()["weights"] for s in (0.1, 0.2))
    assert a.startswith("params:") and a != b


def test_a_stochastic_expert_can_label_with_its_samples() -> None:
    expert = HalfCheetahExpert.load(variant="stochastic", stochastic=True, labels="sample")
    obs = {"state": np.random.default_rng(0).normal(size=(7, 20))}
    expert.reseed(1)
    actions, labels = expert.propose(obs)
    np.testing.assert_array_equal(actions, labels)
    with pytest.raises(ValueError, match="labels must be one of"):
        HalfCheetahExpert.load(variant="stochastic", stochastic=True, labels="median")


def test_an_expert_needs_only_its_public_act() -> None:
    """A subclass writing `act` alone labels one observation, a batch and a DAgger loop's states;
    one still naming the hook `_act` is read as `act` with a DeprecationWarning."""
    from dropdagger.loop import dagger
    from dropdagger.experts.base import Expert
    from dropdagger.rules import BehaviorCloning

    class Straight(Expert):
        domain = "dubins_room"
        observation_shapes = {"pose": (3,)}
        action_shape = (1,)

        def act(self, observations):
            return np.zeros((len(observations["pose"]), 1))

    expert = Straight()
    assert expert({"pose": np.zeros(3)}).shape == (1,)
    assert expert.batch({"pose": np.zeros((4, 3))}).shape == (4, 1)
    config = dagger.DaggerConfig(epochs=1, episodes=2, eval_episodes=2,
                                 task_kwargs={"time_limit": 2.0})
    rows = dagger.run("dubins_room/exit", expert, BehaviorCloning(), config, seed=0)
    assert len(rows) == 1 and rows[0]["expert_share"] == 1.0

    with pytest.warns(DeprecationWarning, match="_act: name the method act"):
        class Legacy(Expert):
            domain = "dubins_room"
            observation_shapes = {"pose": (3,)}
            action_shape = (1,)

            def _act(self, observations):
                return np.ones((len(observations["pose"]), 1))

    assert Legacy().batch({"pose": np.zeros((2, 3))}).tolist() == [[1.0], [1.0]]

"""A catalogue of answers to notebook 6's exercises: wrong ones (each a mistake a student can
make) that the checkers must refuse with a message naming what is wrong, and right ones written
in other ways than the worked solutions, which they must pass. The task, the expert and the
worked solutions come from the notebook itself (tests/test_checkers.py reads them)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from test_checkers import NB, _factory

from dropdagger import rules
from dropdagger.loop import dagger
from dropdagger.teaching import tutorial
from dropdagger.loop.dagger import DaggerConfig
from dropdagger.novice import NoviceConfig

Annealed = NB["AnnealedDropoutDAgger"]


def _rule(name: str, base: type = Annealed, fields: dict[str, Any] | None = None, **methods: Any) -> type:
    """A dataclass rule `name` (its id too) derived from `base`, with `methods` and extra
    `fields` (name -> default)."""
    namespace = {"id": name, "__annotations__": {k: type(v) for k, v in (fields or {}).items()}, **(fields or {}), **methods}
    return dataclasses.dataclass(type(name, (base,), namespace))


def _annealed(self: Any, epoch: int) -> float:
    return max(self.p_min, self.p * self.decay**epoch)


def _l2_share(q: Any, tau: float) -> np.ndarray:
    return (np.linalg.norm(q.samples - q.expert_action[None], axis=-1) <= tau).mean(0)


def _acts(share: Callable[[Any, Any], np.ndarray]) -> Callable[[Any, Any], np.ndarray]:
    """novice_acts: `share(self, q)` >= the annealed threshold."""
    return lambda self, q: share(self, q) >= self.threshold_at(q.epoch)


def _mutating(self: Any, q: Any) -> np.ndarray:
    q.samples -= q.expert_action[None]
    return (np.linalg.norm(q.samples, axis=-1) <= self.tau).mean(0) >= self.threshold_at(q.epoch)


def _coin_at_ties(self: Any, q: Any) -> np.ndarray:
    share = _l2_share(q, self.tau)
    threshold = self.threshold_at(q.epoch)
    return (share > threshold) | ((share == threshold) & (q.rng.uniform(size=len(share)) < 0.5))


class _UndeclaredFields(rules.DropoutDAgger):
    """p_min and decay as class attributes, not dataclass fields."""

    id = "undeclared_fields"
    p_min = 0.2
    decay = 0.7
    threshold_at = _annealed
    novice_acts = _acts(lambda self, q: _l2_share(q, self.tau))


def _cached(self: Any, q: Any) -> np.ndarray:
    if not hasattr(self, "_first_threshold"):
        object.__setattr__(self, "_first_threshold", self.threshold_at(q.epoch))
    return _l2_share(q, self.tau) >= self._first_threshold


def _mutating_expert(self: Any, q: Any) -> np.ndarray:
    answer = Annealed.novice_acts(self, q)
    q.expert_action[answer] = q.samples.mean(0)[answer]
    return answer


def _inline(self: Any, q: Any) -> np.ndarray:
    return _l2_share(q, self.tau) >= max(self.p_min, self.p * self.decay**q.epoch)


WRONG_RULES = {
    "always the novice after epoch 0": _rule("loose_later", novice_acts=lambda self, q: Annealed.novice_acts(self, q)
                                             if q.epoch == 0 else np.ones(len(q.expert_action), dtype=bool)),
    "no floor": _rule("no_floor", threshold_at=lambda self, e: self.p * self.decay**e),
    "or a coin flip": _rule("or_coin", novice_acts=lambda self, q: Annealed.novice_acts(self, q)
                            | rules.VanillaDAgger(decay=self.decay).novice_acts(q)),
    "against its own action": _rule("own_action", novice_acts=_acts(lambda self, q: (np.linalg.norm(
        q.samples - q.novice_action[None], axis=-1) <= self.tau).mean(0))),
    "a radius of its own": _rule("fixed_radius", novice_acts=_acts(lambda self, q: _l2_share(q, 0.3))),
    "strict >": _rule("strict", novice_acts=lambda self, q: _l2_share(q, self.tau) > self.threshold_at(q.epoch)),
    "strict < inside the ball": _rule("strict_ball", novice_acts=_acts(lambda self, q: (np.linalg.norm(
        q.samples - q.expert_action[None], axis=-1) < self.tau).mean(0))),
    "decisions as floats": _rule("floats", novice_acts=lambda self, q: Annealed.novice_acts(self, q).astype(float)),
    "decisions as 0/1 integers": _rule("ints", novice_acts=lambda self, q: Annealed.novice_acts(self, q).astype(int)),
    "decisions as a list": _rule("as_list", novice_acts=lambda self, q: Annealed.novice_acts(self, q).tolist()),
    "an L-infinity ball through its own p_hat": _rule("linf_p_hat", p_hat=staticmethod(
        lambda samples, expert, tau, space=None: (np.abs(samples - expert[None]).max(-1) <= tau).mean(0))),
    "norm max": _rule("norm_max", fields={"norm": "max"},
                      novice_acts=lambda self, q: self.confidence(q) >= self.threshold_at(q.epoch)),
    "an L1 ball": _rule("l1", novice_acts=_acts(lambda self, q: (np.abs(q.samples - q.expert_action[None]).sum(-1)
                                                                  <= self.tau).mean(0))),
    "squared distance against tau": _rule("squared", novice_acts=_acts(lambda self, q: (((
        q.samples - q.expert_action[None]) ** 2).sum(-1) <= self.tau).mean(0))),
    "the first action dimension only": _rule("first_dim", novice_acts=_acts(lambda self, q: (np.abs(
        q.samples[..., 0] - q.expert_action[None, :, 0]) <= self.tau).mean(0))),
    "the samples' mean within tau": _rule("mean_within", novice_acts=lambda self, q: np.linalg.norm(
        q.samples.mean(0) - q.expert_action, axis=-1) <= self.tau),
    "acts with the expert's action": _rule("acts_expert", novice_action=lambda self, q: q.expert_action),
    "acts with the deterministic action": _rule("acts_det", novice_action=lambda self, q: q.novice_action),
    "acts_with deterministic by default": _rule("det_default", fields={"acts_with": "deterministic"}),
    "acts with the samples' median": _rule("median", novice_action=lambda self, q: np.median(q.samples, 0)),
    "acts with the first sample": _rule("first_sample", novice_action=lambda self, q: q.samples[0]),
    "no threshold_at": _rule("no_threshold_at", base=rules.DropoutDAgger, fields={"p_min": 0.2, "decay": 0.7},
                             novice_acts=_inline),
    "threshold_at without the floor": _rule("shown_wrong", threshold_at=lambda self, e: self.p * self.decay**e,
                                            novice_acts=_inline),
    "threshold_at one epoch late": _rule("late", threshold_at=lambda self, e: _annealed(self, max(e - 1, 0))),
    "decay from epoch 1": _rule("plus_one", threshold_at=lambda self, e: _annealed(self, e + 1)),
    "a linear schedule": _rule("linear", threshold_at=lambda self, e: max(self.p_min, self.p - (1 - self.decay) * e)),
    "min for max": _rule("min_floor", threshold_at=lambda self, e: min(self.p_min, self.p * self.decay**e)),
    "a rounded threshold": _rule("rounded", threshold_at=lambda self, e: round(_annealed(self, e), 2)),
    "the epoch capped at 5": _rule("capped", threshold_at=lambda self, e: _annealed(self, min(e, 5))),
    "no annealing": _rule("fixed", novice_acts=lambda self, q: _l2_share(q, self.tau) >= self.p),
    "mutates the samples": _rule("mutates", novice_acts=_mutating),
    "asks the expert only where it acts": _rule("queries", expert_queried=lambda self, q, acts: ~acts),
    "a coin at ties": _rule("coin_ties", novice_acts=_coin_at_ties),
    "the samples' agreement with their mean": _rule("self_agreement", novice_acts=_acts(lambda self, q: (np.linalg.norm(
        q.samples - q.samples.mean(0)[None], axis=-1) <= self.tau).mean(0))),
    "the schedule named threshold": _rule("threshold_method", threshold=lambda self, e=0: _annealed(self, e),
                                          novice_acts=lambda self, q: _l2_share(q, self.tau) >= self.threshold(q.epoch)),
    "p_min and decay not fields": _UndeclaredFields,
    "the id of DropoutDAgger": _rule("dropout_dagger"),
    "the first threshold kept": _rule("cached", novice_acts=_cached),
    "decisions of shape (B, 1)": _rule("column", novice_acts=lambda self, q: Annealed.novice_acts(self, q)[:, None]),
    "mutates the expert's action": _rule("mutates_expert", novice_acts=_mutating_expert),
}


@pytest.mark.parametrize("name", WRONG_RULES)
def test_exercise_1_refuses(name: str) -> None:
    rule = WRONG_RULES[name]
    try:
        built = rule(tau=0.3, p=0.6, p_min=0.2, decay=0.7)
    except TypeError:
        built = rule(tau=0.3, p=0.6)
    with pytest.raises(AssertionError) as refused:
        tutorial.check_exercise_1(built)
    message = str(refused.value)
    assert message and "\n" not in message, message
    if message.startswith("case"):
        assert "tau=" in message and "epoch=" in message, message  # it names the case


def _loop_threshold(self: Any, epoch: int) -> float:
    threshold = self.p
    for _ in range(epoch):
        threshold = max(self.p_min, threshold * self.decay)
    return max(self.p_min, threshold)


def _validated(self: Any) -> None:
    rules.DropoutDAgger.__post_init__(self)
    if not (0.0 <= self.p_min <= 1.0 and 0.0 < self.decay <= 1.0):
        raise ValueError(f"p_min must be in [0, 1] and decay in (0, 1], got {self.p_min}, {self.decay}")


def _per_state(self: Any, q: Any) -> np.ndarray:
    threshold = self.threshold_at(q.epoch)
    answer = np.zeros(len(q.expert_action), dtype=bool)
    for i in range(len(answer)):
        inside = sum(float(np.sqrt(np.sum((s - q.expert_action[i]) ** 2))) <= self.tau for s in q.samples[:, i])
        answer[i] = inside / len(q.samples) >= threshold
    return answer


RIGHT_RULES = {
    "the worked solution": Annealed,
    "through confidence": _rule("via_confidence", novice_acts=lambda self, q: self.confidence(q) >= self.threshold_at(q.epoch)),
    "through DropoutDAgger at the epoch's p": _rule("via_dropout", novice_acts=lambda self, q: rules.DropoutDAgger(
        tau=self.tau, p=self.threshold_at(q.epoch), n=self.n).novice_acts(q)),
    "an inline share and np.maximum": _rule("inline", threshold_at=lambda self, e: float(np.maximum(
        self.p_min, self.p * np.power(self.decay, e))), novice_acts=_acts(lambda self, q: _l2_share(q, self.tau))),
    "a loop per state": _rule("per_state", novice_acts=_per_state),
    "the schedule multiplied epoch by epoch": _rule("loop_schedule", threshold_at=_loop_threshold),
    "its settings validated": _rule("validated", __post_init__=_validated),
    "an explicit mean action": _rule("mean_action", novice_action=lambda self, q: q.samples.sum(0) / len(q.samples)),
}


@pytest.mark.parametrize("name", RIGHT_RULES)
def test_exercise_1_passes(name: str) -> None:
    for p_min, decay in [(0.2, 0.7), (0.7, 1.0)]:
        assert "passes" in tutorial.check_exercise_1(RIGHT_RULES[name](tau=0.3, p=0.6, p_min=p_min, decay=decay))


# --- exercise 2 ---------------------------------------------------------------------------------
PointReach, Noisy = NB["PointReach"], NB["NoisyPointReach"]


def _task(name: str, draw: Callable[[Any, Any, dict], np.ndarray] | None = None, keys: tuple[str, ...] | None = None,
          base: type = Noisy, **methods: Any) -> type:
    """A noisy point reach whose noise is `draw(task, physics, observation)` and whose novice
    sees `keys` (the worked solution's where None)."""
    namespace = dict(methods)
    if draw is not None:
        def get_observation(self, physics):
            observation = PointReach.get_observation(self, physics)
            observation["noisy_to_target"] = observation["to_target"] + draw(self, physics, observation)
            return observation
        namespace["get_observation"] = get_observation
    if keys is not None:
        namespace["__init__"] = lambda self, random=None: PointReach.__init__(self, novice_keys=keys, random=random)
    return type(name, (base,), namespace)


def _counted(self: Any) -> int:
    self.count = getattr(self, "count", -1) + 1
    return self.count


def _ar1(self: Any, physics: Any, observation: dict) -> np.ndarray:
    if physics.data.time == 0:
        self.previous = self.random.normal(0.0, 0.1, 2)
    else:
        self.previous = 0.25 * self.previous + np.sqrt(1 - 0.25**2) * self.random.normal(0.0, 0.1, 2)
    return self.previous


def _step(physics: Any) -> int:
    return int(round(physics.data.time / 0.04))


def _init_table(self: Any, random: Any = None) -> None:
    Noisy.__init__(self, random=random)
    self.table = self.random.normal(0.0, 0.1, (51, 2))


def _lazy_table(self: Any, physics: Any, observation: dict) -> np.ndarray:
    if not hasattr(self, "table"):
        self.table = self.random.normal(0.0, 0.1, (51, 2))
    return self.table[_step(physics)]


_SHARED_TABLE = np.random.default_rng(0).normal(0.0, 0.1, (200, 2))


def _noisy_velocity(self: Any, physics: Any) -> dict:
    observation = Noisy.get_observation(self, physics)
    observation["velocity"] = observation["velocity"] + self.random.normal(0.0, 0.1, 2)
    return observation


def _noisy_reward(self: Any, physics: Any) -> float:
    observation = self.get_observation(physics)
    return -float(np.linalg.norm(observation["noisy_to_target"]))


def _shifted_reset_table(self: Any, physics: Any) -> None:
    PointReach.initialize_episode(self, physics)
    self.start = int(self.random.randint(0, 150))


WRONG_TASKS = {
    "the novice also sees to_target": _task("KeepsClean", keys=("noisy_to_target", "to_target", "velocity")),
    "noisy position for the expert": _task("NoisyPosition", get_observation=lambda self, ph: {
        **Noisy.get_observation(self, ph), "position": ph.data.qpos + self.random.normal(0.0, 0.1, 2)}),
    "np.random instead of the task's stream": _task("GlobalNoise", lambda self, ph, o: np.random.normal(0.0, 0.1, 2)),
    "one draw per episode": _task("OncePerEpisode", lambda self, ph, o: self.offset, initialize_episode=lambda self, ph: (
        PointReach.initialize_episode(self, ph), setattr(self, "offset", self.random.normal(0.0, 0.1, 2)))[0]),
    "the novice sees position and target": _task("SeesAll", keys=("noisy_to_target", "velocity", "position", "target")),
    "one draw for both axes": _task("OneDraw", lambda self, ph, o: self.random.normal(0.0, 0.1)),
    "uniform noise": _task("Uniform", lambda self, ph, o: self.random.uniform(-0.1 * 3**0.5, 0.1 * 3**0.5, 2)),
    "biased noise": _task("Biased", lambda self, ph, o: self.random.normal(0.04, 0.1, 2)),
    "sd 0.125": _task("TooWide", lambda self, ph, o: self.random.normal(0.0, 0.125, 2)),
    "sd 0.075": _task("TooNarrow", lambda self, ph, o: self.random.normal(0.0, 0.075, 2)),
    "variance 0.1 read as sd 0.01": _task("Variance", lambda self, ph, o: self.random.normal(0.0, 0.01, 2)),
    "sd 0.1 squared as the scale": _task("Sqrt", lambda self, ph, o: self.random.normal(0.0, 0.1**0.5, 2)),
    "noise every other step": _task("EveryOther", lambda self, ph, o: self.random.normal(0.0, 0.14, 2) * (_counted(self) % 2)),
    "a table drawn when the task is built": _task("InitTable", lambda self, ph, o: self.table[_step(ph)], __init__=_init_table),
    "a table drawn in the first episode": _task("LazyTable", _lazy_table),
    "one table for every task": _task("SharedTable", lambda self, ph, o: _SHARED_TABLE[_step(ph)]),
    "a flat table read two at a time": _task("FlatTable", lambda self, ph, o: _SHARED_TABLE.ravel()[2 * _step(ph):][:2]),
    "a table read from a random start": _task("ShiftedTable", lambda self, ph, o: _SHARED_TABLE[(self.start + _step(ph)) % 200],
                                              initialize_episode=_shifted_reset_table),
    "a counter through a table across episodes": _task("Counter", lambda self, ph, o: _SHARED_TABLE[_counted(self) % 200]),
    "AR(1) noise, coefficient 0.25": _task("AR1", _ar1),
    "the novice without velocity": _task("NoVelocity", keys=("noisy_to_target",)),
    "the novice also sees target": _task("SeesTarget", keys=("noisy_to_target", "velocity", "target")),
    "a noisy velocity as well": _task("NoisyVelocity", get_observation=_noisy_velocity),
    "clipped noise": _task("Clipped", lambda self, ph, o: np.clip(self.random.normal(0.0, 0.1, 2), -0.15, 0.15)),
    "clipped at 3 sd": _task("Clipped3", lambda self, ph, o: np.clip(self.random.normal(0.0, 0.1, 2), -0.3, 0.3)),
    "rounded noise": _task("Rounded", lambda self, ph, o: np.round(self.random.normal(0.0, 0.1, 2), 2)),
    "Laplace noise of sd 0.1": _task("Laplace", lambda self, ph, o: self.random.laplace(0.0, 0.1 / 2**0.5, 2)),
    "Student's t noise": _task("StudentT", lambda self, ph, o: 0.1 * self.random.standard_t(3, 2) / 3**0.5),
    "noise growing with the distance": _task("Scaled", lambda self, ph, o: o["to_target"] * self.random.normal(0.0, 0.15, 2)),
    "noise in the first observation only": _task("FirstOnly", lambda self, ph, o: self.random.normal(0.0, 0.1, 2)
                                                 * (ph.data.time == 0)),
    "noisy_to_target of shape (2, 1)": _task("Column", get_observation=lambda self, ph: {
        **Noisy.get_observation(self, ph), "noisy_to_target": Noisy.get_observation(self, ph)["noisy_to_target"][:, None]}),
    "the reward from the noisy view": _task("NoisyReward", get_reward=_noisy_reward),
    "the expert sees the noise": _task("ExpertNoisy", __init__=lambda self, random=None: tasks_init(self, random)),
    "noise on one axis only": _task("OneAxis", lambda self, ph, o: np.array([self.random.normal(0.0, 0.1), 0.0])),
    "sd 0.1 on one axis, 0.2 on the other": _task("Unequal", lambda self, ph, o: self.random.normal(0.0, [0.1, 0.2])),
    "the stream reseeded at every step": _task("Reseeding", lambda self, ph, o: (self.random.seed(3),
                                                                                 self.random.normal(0.0, 0.1, 2))[1]),
    "noise drawn from a fixed generator per step": _task("Reseeded", lambda self, ph, o: np.random.default_rng(5).normal(
        0.0, 0.1, 2)),
}


def tasks_init(self: Any, random: Any) -> None:
    import dropdagger.tasks as tasks

    tasks.ImitationTask.__init__(self, expert_keys=("position", "velocity", "target", "noisy_to_target"),
                                 novice_keys=("noisy_to_target", "velocity"), random=random)


@pytest.mark.parametrize("name", WRONG_TASKS)
def test_exercise_2_refuses(name: str) -> None:
    with pytest.raises(AssertionError) as refused:
        tutorial.check_exercise_2(_factory(WRONG_TASKS[name]))
    assert str(refused.value) and "\n" not in str(refused.value)


def _episode_table(self: Any, physics: Any) -> None:
    PointReach.initialize_episode(self, physics)
    self.table = self.random.normal(0.0, 0.1, (51, 2))


def _from_scratch(self: Any, physics: Any) -> dict:
    position, target = physics.data.qpos.copy(), physics.named.model.site_pos["target", :2].copy()
    return {"position": position, "velocity": physics.data.qvel.copy(), "target": target,
            "noisy_to_target": target - position + 0.1 * self.random.standard_normal(2)}


def _episode_generator(self: Any, physics: Any) -> None:
    PointReach.initialize_episode(self, physics)
    self.generator = np.random.default_rng(self.random.randint(2**31))


def _box_muller(self: Any, physics: Any, observation: dict) -> np.ndarray:
    u, v = self.random.uniform(size=2), self.random.uniform(size=2)
    return 0.1 * np.sqrt(-2.0 * np.log1p(-u)) * np.cos(2 * np.pi * v)


def _in_place(self: Any, physics: Any) -> dict:
    observation = PointReach.get_observation(self, physics)
    observation["to_target"] += self.random.normal(0.0, 0.1, 2)  # seen by no one once the novice's key is the noisy one
    observation["noisy_to_target"] = observation["to_target"]
    return observation


RIGHT_TASKS = {
    "the worked solution": Noisy,
    "to_target made noisy in place": _task("InPlace", get_observation=_in_place),
    "one draw per axis": _task("PerAxis", lambda self, ph, o: np.array([self.random.normal(0.0, 0.1),
                                                                          self.random.normal(0.0, 0.1)])),
    "standard normal times 0.1": _task("Standard", lambda self, ph, o: 0.1 * self.random.standard_normal(2)),
    "randn": _task("Randn", lambda self, ph, o: self.random.randn(2) / 10),
    "a fresh table every episode": _task("EpisodeTable", lambda self, ph, o: self.table[_step(ph)],
                                         initialize_episode=_episode_table),
    "the keys in the other order": _task("Reordered", keys=("velocity", "noisy_to_target")),
    "an observation built from scratch": _task("Scratch", get_observation=_from_scratch),
    "a generator seeded from the task's stream each episode": _task(
        "Generator", lambda self, ph, o: self.generator.normal(0.0, 0.1, 2), initialize_episode=_episode_generator),
    "Box-Muller from the task's uniforms": _task("BoxMuller", _box_muller),
}


@pytest.mark.parametrize("name", RIGHT_TASKS)
def test_exercise_2_passes(name: str) -> None:
    assert "passes" in tutorial.check_exercise_2(_factory(RIGHT_TASKS[name]))


# --- exercise 3 ---------------------------------------------------------------------------------
def _records(rule: str, tau: float | str = "", p: float | str = "", dropout: float = 0.1, share: float = 0.3,
             learning: float = -20.0, seed: int = 0, epochs: int = 3, expert: float = -5.0, steps: int = 500) -> list[dict]:
    """Rows as `dagger.run` returns them (the columns the checker reads)."""
    return [{"rule": rule, "tau": tau, "p": p, "dropout": dropout, "seed": seed, "epoch": e, "novice_fraction": share,
             "safety_return": -10.0 - e, "learning_return": learning + e, "expert_return": expert - 0.1 * e,
             "combined_steps": steps, "expert_queries": steps, "dataset_size": steps * (e + 1)} for e in range(epochs)]


def _pairs(**changed: tuple) -> dict:
    pairs = {"d=0": (_records("dropout_dagger", 0.3, 0.6, 0.0), _records("safe_dagger_star", 0.3, "", 0.0)),
             "tau=0": (_records("dropout_dagger", 0.0, 0.6, share=0.0), _records("behavior_cloning", share=0.0)),
             "p=0": (_records("dropout_dagger", 0.3, 0.0, share=1.0), _records("expert_labels_only", share=1.0,
                                                                                 learning=-21.0))}
    return {**pairs, **{key.replace("d0", "d=0").replace("tau0", "tau=0").replace("p0", "p=0"): pair
                        for key, pair in changed.items()}}


def _without(records: list[dict], key: str) -> list[dict]:
    return [{k: v for k, v in r.items() if k != key} for r in records]


_P0 = _pairs()["p=0"][0]
_CONFIG = DaggerConfig(epochs=3, episodes=10, eval_episodes=10, novice=NoviceConfig(train_epochs=40))
_OTHER = dataclasses.replace(_CONFIG, novice=NoviceConfig(train_epochs=40, hidden=(32, 32)))


def _spec(rule: rules.DecisionRule, config: DaggerConfig = _CONFIG, task: Any = None) -> dagger.RunSpec:
    from dropdagger.experts.base import Expert

    class _Labeller(Expert):
        domain, observation_shapes, action_shape = "point_reach", {"position": (2,)}, (2,)

        def act(self, obs):
            return np.zeros((len(obs["position"]), 2))

    return dagger.RunSpec(task or NB["point_reach"], _Labeller(), rule, config, seed=0)


WRONG_PAIRS = {
    "p=0 against BehaviorCloning": _pairs(p0=(_P0, _records("behavior_cloning", share=0.0))),
    "p=0 against itself": _pairs(p0=(_P0, _P0)),
    "empty records": _pairs(tau0=([], [])),
    "d=0 with other shares": _pairs(d0=(_records("dropout_dagger", 0.3, 0.6, 0.0),
                                        _records("safe_dagger_star", 0.3, "", 0.0, share=0.5))),
    "tau=0 run with tau 0.3": _pairs(tau0=(_records("dropout_dagger", 0.3, 0.6, share=0.0),
                                           _records("behavior_cloning", share=0.0))),
    "one limit only": {"d=0": _pairs()["d=0"]},
    "a list of pairs, not a dict": list(_pairs().values()),
    "d=0 against SafeDAgger* of another tau": _pairs(d0=(_records("dropout_dagger", 0.3, 0.6, 0.0),
                                                         _records("safe_dagger_star", 0.5, "", 0.0))),
    "a NaN return": _pairs(d0=(_records("dropout_dagger", 0.3, 0.6, 0.0), [
        {**r, "safety_return": float("nan")} for r in _records("safe_dagger_star", 0.3, "", 0.0)])),
    "records without dropout": _pairs(d0=(_without(_records("dropout_dagger", 0.3, 0.6, 0.0), "dropout"),
                                          _records("safe_dagger_star", 0.3, "", 0.0))),
    "one run, not a pair": _pairs(d0=_records("dropout_dagger", 0.3, 0.6, 0.0)),
    "p=0 against ExpertLabelsOnly on another task": _pairs(p0=(_P0, _records("expert_labels_only", share=1.0,
                                                                              expert=-7.0))),
    "p=0 against ExpertLabelsOnly with another dropout": _pairs(p0=(_P0, _records("expert_labels_only", share=1.0,
                                                                                   dropout=0.2))),
    "p=0 against ExpertLabelsOnly with fewer episodes": _pairs(p0=(_P0, _records("expert_labels_only", share=1.0,
                                                                                  steps=250))),
    "p=0 against ExpertLabelsOnly over fewer epochs": _pairs(p0=(_P0, _records("expert_labels_only", share=1.0,
                                                                                epochs=2))),
    "d=0 of two seeds": _pairs(d0=(_records("dropout_dagger", 0.3, 0.6, 0.0),
                                   _records("safe_dagger_star", 0.3, "", 0.0, seed=1))),
    "d=0 with DropoutDAgger's dropout 0.1": _pairs(d0=(_records("dropout_dagger", 0.3, 0.6, 0.1),
                                                       _records("safe_dagger_star", 0.3, "", 0.1))),
    "tau=0 where the novice acts": _pairs(tau0=(_records("dropout_dagger", 0.0, 0.6, share=0.2),
                                                _records("behavior_cloning", share=0.2))),
    "p=0 where the novice does not always act": _pairs(p0=(_records("dropout_dagger", 0.3, 0.0, share=0.9),
                                                           _records("expert_labels_only", share=0.9))),
    "d=0 against SafeDAgger* with dropout": _pairs(d0=(_records("dropout_dagger", 0.3, 0.6, 0.0),
                                                       _records("safe_dagger_star", 0.3, "", 0.05))),
    "run_group's records, which name no rule": _pairs(d0=tuple(_without(side, "rule") for side in _pairs()["d=0"])),
    "the rules swapped": _pairs(d0=tuple(reversed(_pairs()["d=0"]))),
    "specs of two novice configurations": _pairs(p0=((_spec(rules.DropoutDAgger(tau=0.3, p=0.0)), _without(_P0, "rule")),
                                                     (_spec(rules.ExpertLabelsOnly(), _OTHER), _without(_P0, "rule")))),
    "specs of two tasks": _pairs(p0=((_spec(rules.DropoutDAgger(tau=0.3, p=0.0)), _without(_P0, "rule")),
                                     (_spec(rules.ExpertLabelsOnly(), task=NB["noisy_point_reach"]), _without(_P0, "rule")))),
}


@pytest.mark.parametrize("name", WRONG_PAIRS)
def test_exercise_3_refuses(name: str) -> None:
    with pytest.raises(AssertionError) as refused:
        tutorial.check_exercise_3(WRONG_PAIRS[name])
    assert str(refused.value) and "\n" not in str(refused.value)


def _as_spec_records(pair: tuple, rule_a: rules.DecisionRule, rule_b: rules.DecisionRule) -> tuple:
    keep = ("rule", "tau", "p", "dropout", "seed")
    return ((_spec(rule_a), [{k: v for k, v in r.items() if k not in keep} for r in pair[0]]),
            (_spec(rule_b), [{k: v for k, v in r.items() if k not in keep} for r in pair[1]]))


RIGHT_PAIRS = {
    "dagger.run's records": _pairs(),
    "records as tuples of dicts": {k: tuple(tuple(side) for side in v) for k, v in _pairs().items()},
    "p=0 from run_group, as (spec, records)": _pairs(p0=_as_spec_records(
        (_without(_P0, "rule"), _without(_pairs()["p=0"][1], "rule")), rules.DropoutDAgger(tau=0.3, p=0.0),
        rules.ExpertLabelsOnly())),
}


@pytest.mark.parametrize("name", RIGHT_PAIRS)
def test_exercise_3_passes(name: str) -> None:
    assert "passes" in tutorial.check_exercise_3(RIGHT_PAIRS[name])


def test_the_catalogue_is_large() -> None:
    """At least 60 wrong answers and 15 right ones written differently (besides the runs of
    tests/test_checkers.py)."""
    wrong = len(WRONG_RULES) + len(WRONG_TASKS) + len(WRONG_PAIRS)
    right = len(RIGHT_RULES) + len(RIGHT_TASKS) + len(RIGHT_PAIRS)
    assert wrong >= 60 and right >= 15, (wrong, right)

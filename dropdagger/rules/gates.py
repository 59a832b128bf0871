"""Gates that carry who drives between steps: HG-DAgger, LazyDAgger and ThriftyDAgger.

Each keeps a mode per episode (does the expert drive now?), reset at the episode's start and
batched over the loop's environments: the expert, once it takes over, drives until the gate
hands back (`ModeRule.takes_over`, `ModeRule.hands_back`), and only the steps it drove enter
the data (`expert_queried`). LazyDAgger and ThriftyDAgger own learned parts (a discrepancy
classifier; a Q-function of task success and the thresholds calibrated to a target share of
the expert), fit after each novice training from the run's `rule_fit` stream and saved in its
checkpoint. What each reads into its paper where the paper leaves a choice: docs/gates.md.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from dropdagger.util import checks
from dropdagger.rules.base import DecisionRule, check_number, check_tau
from dropdagger.rules.decisions import CONTINUOUS, ActionSpace, Decision, DiscreteActions, Query
from dropdagger.rules.paper import SafeDAgger, SamplingRule
from dropdagger.util.threads import torch_threads

if TYPE_CHECKING:
    from dropdagger.novice.protocol import NovicePolicy
    from dropdagger.rules.learned import SuccessQ


class ModeRule(DecisionRule):
    """Base of the gates with a mode per episode. A `Query` without episodes is read as
    episodes 0..B-1 (a hand-made query); every episode starts with the novice driving."""

    def _drives(self, size: int) -> np.ndarray:
        """Per episode id, whether the expert drives (grown to hold `size` ids)."""
        drives = self.__dict__.get("_expert_drives")
        if drives is None or len(drives) < size:
            grown = np.zeros(max(size, 64), dtype=bool)
            if drives is not None:
                grown[: len(drives)] = drives
            self.__dict__["_expert_drives"] = drives = grown
        return drives

    def begin_episodes(self, episodes: np.ndarray) -> None:
        episodes = np.asarray(episodes, dtype=int)
        if len(episodes):
            self._drives(int(episodes.max()) + 1)[episodes] = False

    def takes_over(self, q: Query) -> np.ndarray:
        """Boolean (B,): where the expert takes over from a driving novice."""
        raise NotImplementedError

    def hands_back(self, q: Query) -> np.ndarray:
        """Boolean (B,): where a driving expert hands control back to the novice."""
        raise NotImplementedError

    def novice_acts(self, q: Query) -> np.ndarray:
        episodes = np.arange(len(q.expert_action)) if q.episodes is None else np.asarray(q.episodes, dtype=int)
        drives = self._drives(int(episodes.max()) + 1 if len(episodes) else 0)
        expert = np.where(drives[episodes], ~np.asarray(self.hands_back(q), bool), np.asarray(self.takes_over(q), bool))
        drives[episodes] = expert
        return ~expert

    def expert_queried(self, q: Query, novice_acts: np.ndarray) -> np.ndarray:
        """Only the steps the expert drove are labelled (its intervention segments)."""
        return ~novice_acts


@dataclasses.dataclass
class HGDAgger(ModeRule):
    """Kelly et al. (2019): the expert watches the novice drive, takes over where it judges the
    novice unsafe and hands back where it judges the state safe again; only its intervention
    segments enter the data. The simulated expert's judgment: its own action and the novice's
    differ by more than `tau` (takes over) or by at most `tau_back` (hands back), and where
    `clearance` > 0 on a task whose expert sees the car's pose (the room), the car's centre
    lies within `clearance` m of the room's walls (takes over; no hand-back there)."""

    id: ClassVar[str] = "hg_dagger"
    tau: float = 0.6
    tau_back: float = 0.3
    clearance: float = 0.0
    room_size: float = 100.0
    """The square room's side, m (the room's default), for `clearance`."""

    def __post_init__(self) -> None:
        check_tau(self.tau)
        check_number("tau_back", self.tau_back, lambda v: 0.0 <= v <= self.tau, f"in [0, tau = {self.tau}]")
        check_tau(self.clearance, "clearance")
        check_number("room_size", self.room_size, lambda v: v > 2 * self.clearance, f"> 2 * clearance = {2 * self.clearance}")

    def _clear(self, q: Query) -> np.ndarray:
        """Where the car is at least `clearance` from every wall (everywhere where clearance is 0)."""
        if self.clearance == 0:
            return np.ones(len(q.expert_action), dtype=bool)
        pose = (q.expert_observation or {}).get("pose")
        if pose is None:
            raise ValueError("hg_dagger's clearance needs a task whose expert sees the car's 'pose' (the Dubins "
                             "room); set clearance = 0 on this task")
        xy = np.asarray(pose)[:, :2]
        return np.minimum(xy, self.room_size - xy).min(1) >= self.clearance

    def takes_over(self, q: Query) -> np.ndarray:
        return (q.space.distance(q.novice_action, q.expert_action) > self.tau) | ~self._clear(q)

    def hands_back(self, q: Query) -> np.ndarray:
        return (q.space.distance(q.novice_action, q.expert_action) <= self.tau_back) & self._clear(q)


@dataclasses.dataclass
class LazyDAgger(ModeRule, SafeDAgger):
    """Hoque et al. (2021a): SafeDAgger's classifier (the novice would deviate from the expert
    by more than `tau`, beta_H) hands control to the expert, which drives until the novice's
    action lies within `tau_back` (beta_R < beta_H) of its own, so interventions are fewer and
    longer; during interventions the expert acts with Gaussian noise of sd `noise` per action
    dimension (its labels stay its own actions). The classifier is fit as SafeDAgger's is."""

    id: ClassVar[str] = "lazy_dagger"
    tau_back: float = 0.3
    noise: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number("tau_back", self.tau_back, lambda v: 0.0 <= v <= self.tau, f"in [0, tau = {self.tau}]")
        check_tau(self.noise, "noise")

    def takes_over(self, q: Query) -> np.ndarray:
        return ~SafeDAgger.novice_acts(self, q)

    def hands_back(self, q: Query) -> np.ndarray:
        return q.space.distance(q.novice_action, q.expert_action) <= self.tau_back

    def fit(self, novice: NovicePolicy, observations: np.ndarray, expert_actions: np.ndarray, seed: int,
            space: ActionSpace = CONTINUOUS) -> None:
        with torch_threads(1):  # a small network: one thread is faster, and the same on any machine
            super().fit(novice, observations, expert_actions, seed, space)

    def expert_acts_with(self, q: Query) -> np.ndarray:
        if self.noise == 0 or isinstance(q.space, DiscreteActions):
            return q.expert_action
        expert = np.asarray(q.expert_action)
        return expert + q.rng.normal(0.0, self.noise, expert.shape)


@dataclasses.dataclass
class ThriftyDAgger(ModeRule, SamplingRule):
    """Hoque et al. (2021b): the novice's MC-dropout samples stand in for its ensemble; the
    expert takes over where their spread (novelty) exceeds one threshold or the risk (1 minus a
    learned Q-function of task success at the novice's action) exceeds another, and hands back
    where neither does and the novice's action lies within `tau_back` of the expert's. After
    each epoch both thresholds are set on the epoch's visited states so that a share `alpha` of
    them would call the expert. A step succeeds where its reward >= `success_reward`; the
    Q-function's target is gamma ** (steps to the episode's next success), 0 where none follows.
    Before the first fit the expert drives everywhere."""

    id: ClassVar[str] = "thrifty_dagger"
    min_samples: ClassVar[int] = 2
    alpha: float = 0.1
    tau_back: float = 0.3
    gamma: float = 0.99
    success_reward: float = 0.5
    fit_steps: int = 500
    """Minibatch updates (256 steps each) of the Q-function per DAgger epoch."""
    keep_steps: int = 5000
    """Visited steps per epoch kept for the Q-function and the calibration (drawn at random)."""
    n: int = dataclasses.field(default=10, kw_only=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number("alpha", self.alpha, lambda v: 0.0 < v < 1.0, "in (0, 1)")
        check_tau(self.tau_back, "tau_back")
        check_number("gamma", self.gamma, lambda v: 0.0 < v <= 1.0, "in (0, 1]")
        check_number("success_reward", self.success_reward, lambda v: True, "a finite number")
        checks.integer("fit_steps", self.fit_steps, 1, 1_000_000)
        checks.integer("keep_steps", self.keep_steps, 1, 10_000_000)
        self._steps: list[tuple] = []
        self._state: dict = {}

    def novelty(self, q: Query) -> np.ndarray:
        return q.space.spread(q.samples)

    def risk(self, observations: np.ndarray, actions: np.ndarray, space: ActionSpace) -> np.ndarray:
        """1 - Q(o, a), (B,); 1 before the first fit."""
        if "net" not in self._state:
            return np.ones(len(observations))
        return self._q(space).risk(observations, actions)

    def _q(self, space: ActionSpace) -> SuccessQ:
        """The Q-function over this rule's kept steps (built once; `load_state_dict` drops it)."""
        q = self.__dict__.get("_success_q")
        if q is None:
            from dropdagger.rules.learned import SuccessQ

            levels = len(space.values) if isinstance(space, DiscreteActions) else None
            self.__dict__["_success_q"] = q = SuccessQ(self._state, levels)
        return q

    def _flags(self, q: Query) -> np.ndarray:
        """Where the expert is called: novelty or risk above its threshold (everywhere before a fit)."""
        if "delta" not in self._state:
            return np.ones(len(q.expert_action), dtype=bool)
        risk = self.risk(q.novice_observation, self.novice_action(q), q.space)
        return (self.novelty(q) > self._state["delta"]) | (risk > self._state["beta"])

    def takes_over(self, q: Query) -> np.ndarray:
        return self._flags(q)

    def hands_back(self, q: Query) -> np.ndarray:
        close = q.space.distance(self.novice_action(q), q.expert_action) <= self.tau_back
        return close & ~self._flags(q)

    def after_step(self, q: Query, decision: Decision, rewards: np.ndarray, last: np.ndarray) -> None:
        episodes = np.arange(len(rewards)) if q.episodes is None else np.asarray(q.episodes)
        self._steps.append((episodes, np.asarray(q.novice_observation, np.float32), np.asarray(decision.action),
                            np.asarray(rewards, dtype=float), np.asarray(q.expert_action),
                            np.asarray(decision.novice_acted, dtype=bool)))

    def fit(self, novice: NovicePolicy, observations: np.ndarray, expert_actions: np.ndarray, seed: int,
            space: ActionSpace = CONTINUOUS) -> None:
        """Adds the epoch's visited steps (a random `keep_steps` of them) with their success
        targets, fits the Q-function on all kept steps, and calibrates the thresholds on the
        epoch's episodes."""
        if self._steps:
            with torch_threads(1):  # a small network: one thread is faster, and the same on any machine
                self._fit(novice, seed, space)

    def _fit(self, novice: NovicePolicy, seed: int, space: ActionSpace) -> None:
        rng = np.random.default_rng(seed)
        episodes, obs, act, target, expert, novice_acted = _targets(self._steps, self.success_reward, self.gamma)
        self._steps = []
        if "delta" in self._state:  # thresholds were in force: steer the aim by the share they gave
            factor = float(np.clip(np.sqrt(self.alpha / max(1.0 - novice_acted.mean(), 1e-3)), 0.5, 2.0))  # damped
            self._state["aim"] = float(np.clip(self._state.get("aim", self.alpha) * factor, self.alpha / 10,
                                               min(0.95, 10 * self.alpha)))
        keep = np.sort(rng.permutation(len(obs))[: self.keep_steps])
        state = self._state
        q = self._q(space)
        q.add(obs[keep], act[keep], target[keep])
        q.fit(int(rng.integers(2**31)), self.fit_steps)
        novice.reseed(int(rng.integers(2**31)))
        probe = Query(0, obs, novice.act(obs), expert, novice.sample(obs, self.n), rng, space)
        center = self.novice_action(probe)
        close = space.distance(center, expert) <= self.tau_back
        state["delta"], state["beta"] = calibrate(self.novelty(probe), self.risk(obs, center, space), close, episodes,
                                                  state.get("aim", self.alpha))

    def state_dict(self) -> dict:
        return dict(self._state)

    def load_state_dict(self, state: dict) -> None:
        self._state = dict(state)
        self.__dict__.pop("_success_q", None)


def _targets(steps: list[tuple], success_reward: float, gamma: float) -> tuple[np.ndarray, ...]:
    """The recorded steps (per lockstep step: episode ids, observations, actions, rewards, the
    expert's actions, where the novice acted) as arrays in order of episode, then time, with each step's target:
    gamma ** (steps until its episode's next success), 0 where none follows."""
    columns = [np.concatenate([s[i] for s in steps]) for i in range(6)]
    order = np.argsort(columns[0], kind="stable")  # each episode's steps stay in time order
    episodes, obs, act, rewards, expert, novice_acted = (c[order] for c in columns)
    success = rewards >= success_reward
    target = np.zeros(len(episodes))
    value, previous = 0.0, None
    for row in range(len(episodes) - 1, -1, -1):
        if episodes[row] != previous:
            value, previous = 0.0, episodes[row]
        value = 1.0 if success[row] else gamma * value
        target[row] = value
    return episodes, obs, act, target, expert, novice_acted


def expert_share(flagged: np.ndarray, close: np.ndarray, episodes: np.ndarray) -> float:
    """The share of steps a ThriftyDAgger gate would give the expert on recorded episodes (rows
    in order of episode, then time): it takes over where `flagged`, and hands back where the
    novice is `close` and nothing is flagged."""
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    lengths = np.diff(np.r_[starts, len(episodes)])
    drives = np.zeros(len(starts), dtype=bool)
    expert = 0
    for t in range(int(lengths.max())):
        live = lengths > t
        rows = starts[live] + t
        drives[live] = np.where(drives[live], ~(close[rows] & ~flagged[rows]), flagged[rows])
        expert += int(drives[live].sum())
    return expert / len(episodes)


def calibrate(novelty: np.ndarray, risk: np.ndarray, close: np.ndarray, episodes: np.ndarray,
              alpha: float) -> tuple[float, float]:
    """Thresholds (delta on novelty, beta on risk) at one quantile level of both, the lowest
    level at which the gate gives the expert at most a share `alpha` of the recorded steps
    (bisection: the share falls as the level rises)."""
    low, high = 0.0, 1.0
    for _ in range(20):
        level = (low + high) / 2
        delta, beta = np.quantile(novelty, level), np.quantile(risk, level)
        if expert_share((novelty > delta) | (risk > beta), close, episodes) > alpha:
            low = level
        else:
            high = level
    return float(np.quantile(novelty, high)), float(np.quantile(risk, high))


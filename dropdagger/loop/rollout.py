"""Episodes in lockstep: the one episode loop of the package, and who acts in it.

`run_episodes` steps a pool of environments together, one controller call per step for all
live episodes: the combined system of the DAgger loop (`CombinedController`: expert and
novice propose, the rule decides), the novice alone (`NoviceController`), or an expert alone
(`ExpertController`, for demos and the expert's own evaluation). A task's `ImitationTask`
declarations (tasks/base.py) say which observation keys each side sees, the values of a
discrete action space, and what counts as a crash.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable, Mapping, Sequence

import dm_env
import numpy as np
from dm_control.suite import base

from dropdagger.experts.base import Expert
from dropdagger.novice.protocol import NovicePolicy, finite_output
from dropdagger.rules import CONTINUOUS, ActionSpace, Decision, DecisionRule, Query
from dropdagger import tasks
# Re-exported: how the loop resolves and sees a task (dropdagger.loop.environments) was first here.
from dropdagger.loop.environments import EnvFactory, TaskFactory, View, crashed, env_factory  # noqa: F401
from dropdagger.util.threads import torch_threads
from dropdagger.loop.config import EVAL_POLICIES

MEAN_SAMPLES = 50  # MC-dropout samples averaged by the "mean" evaluation policy (DropoutDAgger's N)


class EnvBatch:
    """A fixed pool of environments stepped in lockstep; episodes are reseeded, not rebuilt.

    `initialize(env, episode)`, if given, runs after each reset and returns the episode's
    first time step (e.g. to place the car at a chosen pose). A pool of a registered task
    (a `TaskFactory`) whose physics `tasks.load_batch` steps in one pass (the room, HalfCheetah)
    is stepped that way (`stepper`): each environment's time steps are its own step's, bit for bit.
    """

    def __init__(self, make_env: EnvFactory | None, size: int = 0, envs: Sequence[dm_env.Environment] = (),
                 initialize: Callable[[dm_env.Environment, int], dm_env.TimeStep] | None = None) -> None:
        self.make_env = make_env
        self.stepper: tasks.BatchEnvironment | None = None
        if not envs and size >= 1 and isinstance(make_env, TaskFactory) and initialize is None:
            stepper = tasks.load_batch(make_env.domain, make_env.name, size, make_env.kwargs, seeds=range(size))
            self.stepper = stepper if type(stepper) is not tasks.BatchEnvironment else None  # a loop gains nothing
            envs = stepper.envs
        self.envs = list(envs) or [make_env(random=i) for i in range(size)]
        if not self.envs:
            raise ValueError("an EnvBatch needs at least one environment")
        self.view = View.of(self.envs[0])
        self.initialize = initialize

    @classmethod
    def of(cls, envs: Sequence[dm_env.Environment],
           initialize: Callable[[dm_env.Environment, int], dm_env.TimeStep] | None = None) -> EnvBatch:
        """A batch of given environments (episodes with seed None keep each one's own stream)."""
        return cls(None, envs=envs, initialize=initialize)

    def reset(self, slot: int, seed: int | None, episode: int = 0) -> dm_env.TimeStep:
        """Starts episode `episode` in `slot` from `seed` (dm_control tasks: reseeded in place)."""
        if self.stepper is not None:  # the same reseed and reset, and the stepper's own state
            return self.stepper.start(slot, seed)
        env = self.envs[slot]
        task = getattr(env, "task", None)
        if seed is None:
            pass
        elif isinstance(task, base.Task):
            task.random.seed(seed)
        elif self.make_env is not None:
            env.close()  # the one it replaces (a gymnasium environment may hold a window, a process or files)
            env = self.envs[slot] = self.make_env(random=seed)
        else:
            raise ValueError("a seed was given for an environment that can neither be reseeded nor rebuilt")
        timestep = env.reset()
        return self.initialize(env, episode) if self.initialize is not None else timestep

    def step(self, slots: Sequence[int], actions: np.ndarray) -> list[dm_env.TimeStep]:
        """Steps the environments of `slots` with their rows of `actions`: their own time steps,
        in one pass of the stepper's where there is one."""
        if self.stepper is None:
            return [self.envs[slot].step(action) for slot, action in zip(slots, actions)]
        batched = self.stepper.step_slots(slots, actions)
        return [dm_env.TimeStep(dm_env.StepType(int(batched.step_type[row])), float(batched.reward[row]),
                                float(batched.discount[row]), {k: v[row] for k, v in batched.observation.items()})
                for row in range(len(slots))]

    def split(self, observations: Sequence[Mapping]) -> tuple[np.ndarray, dict]:
        """Stacks observations into the novice's flat view and the expert's dict view."""
        view = self.view
        n = len(observations)  # one stack per key, not one concatenation per observation
        novice = np.concatenate([np.stack([o[k] for o in observations]).reshape(n, -1) for k in view.novice_keys],
                                axis=1).astype(np.float32)
        expert = {k: np.stack([o[k] for o in observations]) for k in view.expert_keys}
        return novice, expert


@dataclasses.dataclass
class Step:
    """A controller's answer for the live episodes: the actions taken, who took them, where
    the expert was queried, and its labels (None where no expert was asked)."""

    actions: np.ndarray
    novice_acted: np.ndarray
    expert_queried: np.ndarray
    labels: np.ndarray | None = None


class Controller:
    """Who acts in a phase of episodes: called once per lockstep step with the live episodes."""

    expert_seconds: float = 0.0
    """Time spent in the expert so far (labelling, as the wall-time split reports it)."""

    def begin(self, episodes: np.ndarray, expert_obs: dict) -> None:
        """Episodes `episodes` (ids) start at these expert observations."""

    def end(self, episodes: np.ndarray) -> None:
        """Episodes `episodes` ended."""

    def stepped(self, episodes: np.ndarray, rewards: np.ndarray, last: np.ndarray) -> None:
        """The last call's episodes were stepped: their rewards, and where they ended."""

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray) -> Step:
        raise NotImplementedError


class _ExpertQueries(Controller):
    """A controller that queries an expert: announces episodes to it and times it."""

    def __init__(self, expert: Expert) -> None:
        self.expert = expert
        self.expert_seconds = 0.0

    def begin(self, episodes: np.ndarray, expert_obs: dict) -> None:
        self.expert.begin_episodes(episodes, expert_obs)

    def end(self, episodes: np.ndarray) -> None:
        self.expert.end_episodes(episodes)

    def propose(self, expert_obs: dict, episodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tic = time.perf_counter()
        actions, labels = self.expert.propose(expert_obs, episodes)
        self.expert_seconds += time.perf_counter() - tic
        return actions, labels


class ExpertController(_ExpertQueries):
    """The expert alone (a demo, the expert's evaluation, the loop's BehaviorCloning limit)."""

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray) -> Step:
        actions, labels = self.propose(expert_obs, episodes)
        n = len(actions)
        return Step(actions, np.zeros(n, dtype=bool), np.ones(n, dtype=bool), labels)


class CombinedController(_ExpertQueries):
    """The combined system: expert and novice propose, the rule decides."""

    def __init__(self, expert: Expert, novice: NovicePolicy, rule: DecisionRule, epoch: int, rng: np.random.Generator,
                 space: ActionSpace = CONTINUOUS) -> None:
        super().__init__(expert)
        self.novice, self.rule, self.epoch, self.rng, self.space = novice, rule, epoch, rng, space
        self.last_query: Query | None = None
        self.last_decision: Decision | None = None

    def begin(self, episodes: np.ndarray, expert_obs: dict) -> None:
        super().begin(episodes, expert_obs)
        self.rule.begin_episodes(episodes)

    def stepped(self, episodes: np.ndarray, rewards: np.ndarray, last: np.ndarray) -> None:
        self.rule.after_step(self.last_query, self.last_decision, rewards, last)

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray) -> Step:
        actions, labels = self.propose(expert_obs, episodes)
        n = self.rule.n_samples
        query = Query(
            epoch=self.epoch,
            novice_observation=novice_obs,
            novice_action=finite_output(self.novice, "act", self.novice.act(novice_obs)),
            expert_action=actions,
            samples=finite_output(self.novice, "sample", self.novice.sample(novice_obs, n)) if n > 0 else None,
            rng=self.rng,
            space=self.space,
            episodes=episodes,
            expert_observation=expert_obs,
        )
        decision = self.rule.checked_decision(query)
        self.last_query, self.last_decision = query, decision  # what the rule saw (animations draw its p_hat)
        return Step(decision.action, decision.novice_acted, decision.expert_queried, labels)


class NoviceController(Controller):
    """The novice alone (learning performance): its deterministic action (dropout off), one
    MC-dropout sample ("sample"), or the summary of `MEAN_SAMPLES` samples ("mean")."""

    def __init__(self, novice: NovicePolicy, policy: str = "deterministic", space: ActionSpace = CONTINUOUS) -> None:
        if policy not in EVAL_POLICIES:
            raise ValueError(f"policy must be one of {list(EVAL_POLICIES)}, got {policy!r}")
        self.novice, self.policy, self.space = novice, policy, space

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray) -> Step:
        n = len(novice_obs)
        if self.policy == "deterministic":
            actions = self.novice.act(novice_obs)
        elif self.policy == "sample":
            actions = self.novice.sample(novice_obs, 1)[0]
        else:
            actions = self.space.center(self.novice.sample(novice_obs, MEAN_SAMPLES))
        return Step(finite_output(self.novice, self.policy, actions), np.ones(n, dtype=bool), np.zeros(n, dtype=bool))


@dataclasses.dataclass
class Rollouts:
    """What a phase of episodes produced."""

    returns: np.ndarray
    crashed: np.ndarray
    steps: int
    novice_steps: int
    expert_queries: int
    observations: np.ndarray
    """The novice's view of every state where the expert was queried, (N, obs_size)."""
    labels: np.ndarray
    """The expert's labels of those states, (N, label_size)."""
    seconds_expert: float = 0.0
    trajectories: list | None = None
    """Per episode, the (expert observation, novice acted) of each step, when asked for."""
    lengths: np.ndarray | None = None
    """Steps per episode."""
    handovers: int = 0  # hand-overs from the novice to the expert (interventions), all episodes
    intervention_steps: int = 0  # steps the expert drove after a hand-over, until the novice acted

    def burden(self) -> dict:
        """Interventions per episode, the expert's share of steps, mean intervention length (0: none)."""
        return {"interventions": self.handovers / max(len(self.returns), 1),
                "expert_share": (self.steps - self.novice_steps) / max(self.steps, 1),
                "intervention_length": self.intervention_steps / max(self.handovers, 1)}


class _Tally:
    """What `run_episodes` accumulates over a phase of episodes."""

    def __init__(self, n: int, keep_trajectories: bool) -> None:
        self.returns, self.crashes, self.lengths = np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=int)
        self.steps = self.novice_steps = self.queries = 0
        self.observations: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.trajectories: list | None = [[] for _ in range(n)] if keep_trajectories else None
        self.novice_drove = np.zeros(n, dtype=bool)  # per episode: did the novice act at its last step
        self.intervening = np.zeros(n, dtype=bool)  # per episode: is the expert driving after a hand-over
        self.handovers = self.intervention_steps = 0

    def decided(self, step: Step, novice_obs: np.ndarray, episodes: np.ndarray) -> None:
        """Counts a lockstep step's decisions (and the expert's hand-overs) and keeps its labelled states."""
        novice = np.asarray(step.novice_acted, dtype=bool)
        handover = ~novice & self.novice_drove[episodes]
        self.intervening[episodes] = (self.intervening[episodes] | handover) & ~novice
        self.novice_drove[episodes] = novice
        self.handovers += int(handover.sum())
        self.intervention_steps += int(self.intervening[episodes].sum())
        if step.labels is not None and step.expert_queried.any():
            self.observations.append(novice_obs[step.expert_queried])
            labels = np.asarray(step.labels, dtype=np.float32).reshape(len(novice_obs), -1)
            self.labels.append(labels[step.expert_queried])
        self.steps += len(novice_obs)
        self.novice_steps += int(step.novice_acted.sum())
        self.queries += int(step.expert_queried.sum())

    def rollouts(self, view: View, seconds_expert: float) -> Rollouts:
        return Rollouts(
            returns=self.returns, crashed=self.crashes, steps=self.steps, novice_steps=self.novice_steps,
            expert_queries=self.queries,
            observations=np.concatenate(self.observations) if self.observations else np.zeros((0, view.obs_size),
                                                                                              np.float32),
            labels=np.concatenate(self.labels) if self.labels else np.zeros((0, view.label_size), np.float32),
            seconds_expert=seconds_expert, trajectories=self.trajectories, lengths=self.lengths,
            handovers=self.handovers, intervention_steps=self.intervention_steps)


def _start_episodes(batch: EnvBatch, seeds: Sequence[int | None], live: dict[int, tuple[int, dm_env.TimeStep]],
                    next_episode: int, controller: Controller,
                    on_step: Callable[[int, dm_env.Environment, dm_env.TimeStep], None] | None) -> int:
    """Resets every free slot to the next episodes (while any are left), tells the controller
    they began, and returns the number of the next episode to start."""
    started = [slot for slot in range(len(batch.envs)) if slot not in live][: len(seeds) - next_episode]
    for slot in started:
        seed = seeds[next_episode]
        live[slot] = (next_episode, batch.reset(slot, None if seed is None else int(seed), next_episode))
        if on_step is not None:
            on_step(next_episode, batch.envs[slot], live[slot][1])
        next_episode += 1
    if started:
        controller.begin(np.array([live[s][0] for s in started]),
                         batch.split([live[s][1].observation for s in started])[1])
    return next_episode


def run_episodes(
    batch: EnvBatch,
    seeds: Sequence[int | None],
    controller: Controller,
    keep_trajectories: bool = False,
    on_episode: Callable[[int, int], None] | None = None,
    on_step: Callable[[int, dm_env.Environment, dm_env.TimeStep], None] | None = None,
) -> Rollouts:
    """Runs one episode per seed, up to `len(batch.envs)` at a time in lockstep.

    Args:
      batch: the environments.
      seeds: one episode seed each (episode i is numbered i for stateful experts); None keeps
        an environment's own stream.
      controller: called once per step with the live episodes.
      keep_trajectories: keep each step's expert observation and who acted.
      on_episode: called as `on_episode(done, total)` when episodes end (progress bars).
      on_step: called as `on_step(episode, env, timestep)` for every time step, the first
        included (e.g. to render frames).

    Returns:
      The episodes' returns, crashes, counts, and the labelled states.
    """
    # A step's novice calls are a few dozen rows: torch's threads cost more than they give there,
    # and on a busy machine a 2-thread forward pass of this size took 65x a 1-thread one
    # (24 ms against 0.37). Worker processes run on one thread anyway; the numbers are the same.
    with torch_threads(1):
        return _run_episodes(batch, seeds, controller, keep_trajectories, on_episode, on_step)


def _run_episodes(batch: EnvBatch, seeds: Sequence[int | None], controller: Controller, keep_trajectories: bool,
                  on_episode: Callable[[int, int], None] | None,
                  on_step: Callable[[int, dm_env.Environment, dm_env.TimeStep], None] | None) -> Rollouts:
    n = len(seeds)
    tally = _Tally(n, keep_trajectories)
    live: dict[int, tuple[int, dm_env.TimeStep]] = {}  # slot -> (episode, its last time step)
    next_episode, finished = 0, 0
    expert_before = controller.expert_seconds
    while live or next_episode < n:
        next_episode = _start_episodes(batch, seeds, live, next_episode, controller, on_step)
        order = sorted(live)
        novice_obs, expert_obs = batch.split([live[s][1].observation for s in order])
        episodes = np.array([live[s][0] for s in order])
        step = controller(novice_obs, expert_obs, episodes)
        tally.decided(step, novice_obs, episodes)
        rewards, last = np.zeros(len(order)), np.zeros(len(order), dtype=bool)
        # All at once where a stepper can (frames want each environment stepped by itself).
        stepped = batch.step(order, step.actions) if batch.stepper is not None and on_step is None else None
        for row, slot in enumerate(order):
            episode, env = live[slot][0], batch.envs[slot]
            timestep = stepped[row] if stepped is not None else env.step(step.actions[row])
            tally.returns[episode] += timestep.reward or 0.0
            rewards[row], last[row] = timestep.reward or 0.0, timestep.last()
            tally.lengths[episode] += 1
            if on_step is not None:
                on_step(episode, env, timestep)
            if keep_trajectories:
                tally.trajectories[episode].append(({k: v[row] for k, v in expert_obs.items()},
                                                    bool(step.novice_acted[row])))
            if not timestep.last():
                live[slot] = (episode, timestep)
                continue
            tally.crashes[episode] = crashed(env)
            del live[slot]
            controller.end(np.array([episode]))
            finished += 1
            if on_episode is not None:
                on_episode(finished, n)
        controller.stepped(episodes, rewards, last)
    return tally.rollouts(batch.view, controller.expert_seconds - expert_before)


def episode_seeds(seed: int, epoch: int, phase: int, count: int) -> np.ndarray:
    """Episode seeds for (run seed, epoch, phase): shared by every rule, so all see the same starts."""
    return np.random.SeedSequence([seed, epoch, phase]).generate_state(count)


def stream(seed: int, epoch: int, name: str) -> int:
    """A named random stream of (run seed, epoch): a 32-bit seed."""
    tag = int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")
    return int(np.random.SeedSequence([seed, epoch, tag]).generate_state(1)[0])


@dataclasses.dataclass(frozen=True)
class Phase:
    """One phase of a DAgger epoch: its controller and which of the epoch's starts it drives."""

    controller: Controller
    starts: int
    """`episode_seeds`' phase: 0 the combined system's starts, 1 the novice-alone evaluation's."""

    def seeds(self, seed: int, epoch: int, episodes: int) -> np.ndarray:
        return episode_seeds(seed, epoch, self.starts, episodes)


def phase(expert: Expert, novice: NovicePolicy | None, rule: DecisionRule | None, seed: int, epoch: int,
          space: ActionSpace, policy: str = "deterministic") -> Phase:
    """The controller of DAgger epoch `epoch` of run seed `seed`, seeded as the loop seeds it, so
    the loop, `rollout` and `animation.record` drive the same episodes: the combined system under
    `rule` (the rule's stream, the novice's MC samples and the expert reseeded for the epoch), the
    novice alone (`rule=None`, acting by `policy`, on the evaluation's starts) or the expert alone
    (`novice=None`, reseeded as in the combined system, on its starts)."""
    if novice is None:
        expert.reseed(stream(seed, epoch, "expert"))
        return Phase(ExpertController(expert), 0)
    if rule is None:
        return Phase(NoviceController(novice, policy, space), 1)
    novice.reseed(stream(seed, epoch, "samples"))
    expert.reseed(stream(seed, epoch, "expert"))
    rng = np.random.default_rng(stream(seed, epoch, "rule"))
    return Phase(CombinedController(expert, novice, rule, epoch, rng, space), 0)


def rollout(
    task: str | EnvFactory,
    expert: Expert,
    novice: NovicePolicy | None,
    rule: DecisionRule | None,
    episodes: int,
    seed: int = 0,
    epoch: int = 0,
    task_kwargs: Mapping | None = None,
    policy: str = "deterministic",
) -> Rollouts:
    """Episodes of the combined system under `rule`, of the novice alone (`rule=None`), or of
    the expert alone (`novice=None`), keeping each step's expert observation and who acted
    (``Rollouts.trajectories``). The starts and streams are the loop's for (seed, epoch) (`phase`)."""
    batch = EnvBatch(env_factory(task, task_kwargs), min(episodes, 64))
    step = phase(expert, novice, rule, seed, epoch, batch.view.space, policy)
    return run_episodes(batch, step.seeds(seed, epoch, episodes), step.controller, keep_trajectories=True)


def drive(expert: Expert, envs: Sequence[dm_env.Environment],
          start_poses: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Runs one episode per env with `expert` driving, all in lockstep (`run_episodes`): the
    expert's own evaluation, here rather than beside the expert so that experts never import
    the loop.

    Each env is reset (its own seed picks the start); `start_poses` (N, 3), if given, then
    places the cars (a room's `physics.set_pose`). Returns each episode's total reward (N,)
    and number of steps (N,).
    """
    def place(env: dm_env.Environment, episode: int) -> dm_env.TimeStep:
        env.physics.set_pose(*np.asarray(start_poses, dtype=np.float64)[episode])
        return dm_env.restart(env.task.get_observation(env.physics))

    batch = EnvBatch.of(envs, place if start_poses is not None else None)
    result = run_episodes(batch, [None] * len(envs), ExpertController(expert))
    return result.returns, result.lengths

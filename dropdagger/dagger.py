"""The DAgger loop (the paper's Algorithm 1) for any decision rule, with lockstep rollouts.

Per DAgger epoch i = 0..K-1: run the combined system (the rule picks who acts at every step)
for `episodes` episodes, all in lockstep; keep the expert's label of every state where it
was queried (everywhere, for the paper's rules); aggregate; train the novice on all data;
evaluate the novice alone. Every random draw derives from (seed, epoch), so a run that is
interrupted and resumed from its per-epoch checkpoint ends with the same results as one that
was not. `run_group` advances several runs on one task together and trains their novices
in one batched optimisation (`novice.fit_many`); each run's results are the same as alone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import dm_env
import numpy as np
import torch
from dm_env import specs
from tqdm.auto import tqdm

import tasks
from dropdagger.experts.base import Expert
from dropdagger.novice import Novice, NoviceConfig, fit_many, optimiser_key
from dropdagger.rules import CONTINUOUS, ActionSpace, DecisionRule, DiscreteActions, Query
from dropdagger.tables import write_csv

EnvFactory = Callable[[int], dm_env.Environment]


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """One DAgger run's settings (PAPER.md); the rule's hyperparameters live in the rule."""

    epochs: int = 10
    episodes: int = 50
    """Combined-system episodes per DAgger epoch (safety performance)."""
    eval_episodes: int = 50
    """Novice-alone episodes per DAgger epoch (learning performance)."""
    novice: NoviceConfig = NoviceConfig()
    task_kwargs: Mapping = dataclasses.field(default_factory=dict)
    """Passed to the task's factory when the task is given by name (e.g. lidar noise)."""

    def __post_init__(self) -> None:
        for name in ("epochs", "episodes", "eval_episodes"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: Mapping) -> "DaggerConfig":
        data = dict(data)
        return cls(novice=NoviceConfig.from_dict(data.pop("novice", {})), **data)


def env_factory(task: str | EnvFactory, task_kwargs: Mapping | None = None) -> EnvFactory:
    """A seed -> environment function for a registered "domain/task" name or a user factory."""
    if callable(task):
        return task
    domain, name = tasks.parse_task(task)
    kwargs = dict(task_kwargs or {})
    if "random" in kwargs:
        raise ValueError(f"task_kwargs['random'] = {kwargs['random']!r} would be ignored: the loop seeds every "
                         "episode from the run's seed; set the seed instead (`seed=`, `--seed`, `--seeds`)")
    tasks.load(domain, name, task_kwargs=kwargs)  # refuse bad parameters before any work
    return lambda seed: tasks.load(domain, name, task_kwargs={**kwargs, "random": seed})


class EnvBatch:
    """A fixed pool of environments stepped in lockstep; episodes are reseeded, not rebuilt."""

    def __init__(self, make_env: EnvFactory, size: int) -> None:
        self.make_env = make_env
        self.envs = [make_env(i) for i in range(size)]
        task = getattr(self.envs[0], "task", None)
        spec = self.envs[0].observation_spec()
        self.novice_keys = tuple(getattr(task, "novice_keys", spec.keys()))
        self.expert_keys = tuple(getattr(task, "expert_keys", spec.keys()))
        self.obs_size = int(sum(np.prod(spec[k].shape, dtype=int) for k in self.novice_keys))
        action_spec = self.envs[0].action_spec()
        if isinstance(action_spec, specs.DiscreteArray):
            # Discrete actions: the novice has one logit per action, labels are indices, and
            # rules measure distances between the actions' values (the task's `action_values`).
            values = getattr(task, "action_values", np.arange(action_spec.num_values))
            self.space: ActionSpace = DiscreteActions(tuple(float(v) for v in values))
            self.act_size, self.label_size = int(action_spec.num_values), 1
        else:
            self.space = CONTINUOUS
            self.act_size = self.label_size = int(np.prod(action_spec.shape, dtype=int))

    def reset(self, slot: int, seed: int) -> dm_env.TimeStep:
        env = self.envs[slot]
        random = getattr(getattr(env, "task", None), "random", None)
        if isinstance(random, np.random.RandomState):
            random.seed(seed)
        else:
            env = self.envs[slot] = self.make_env(seed)
        return env.reset()

    def split(self, observations: Sequence[Mapping]) -> tuple[np.ndarray, dict]:
        """Stacks observations into the novice's flat view and the expert's dict view."""
        novice = np.stack(
            [np.concatenate([np.ravel(o[k]) for k in self.novice_keys]) for o in observations]
        ).astype(np.float32)
        expert = {k: np.stack([o[k] for o in observations]) for k in self.expert_keys}
        return novice, expert


@dataclasses.dataclass
class Rollouts:
    """What a phase of episodes produced."""

    returns: np.ndarray
    crashed: np.ndarray
    steps: int
    novice_steps: int
    expert_queries: int
    observations: np.ndarray
    labels: np.ndarray
    seconds_expert: float = 0.0
    trajectories: list | None = None
    """Per episode, the (expert observation, novice acted) of each step, when asked for."""


class Controller:
    """Who acts in a phase of episodes: called once per lockstep step with the live episodes."""

    def begin(self, episodes: np.ndarray, expert_obs: dict) -> None:
        """Episodes `episodes` (ids) start at these expert observations."""

    def end(self, episodes: np.ndarray) -> None:
        """Episodes `episodes` ended."""

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray):
        """(actions, novice_acted, expert_queried, expert_actions or None) for the live episodes."""
        raise NotImplementedError


def run_episodes(
    batch: EnvBatch,
    seeds: Sequence[int],
    controller: Controller,
    keep_trajectories: bool = False,
    on_episode: Callable[[int, int], None] | None = None,
) -> Rollouts:
    """Runs one episode per seed, up to `len(batch.envs)` at a time in lockstep.

    `controller(novice_obs, expert_obs)` returns (actions, novice_acted, expert_queried,
    expert_actions or None) for the live episodes; labelled states are those queried.
    `on_episode(done, total)` is called as episodes end (for progress bars).
    """
    n = len(seeds)
    returns, crashed = np.zeros(n), np.zeros(n, dtype=bool)
    steps = novice_steps = queries = 0
    obs_out, label_out = [], []
    trajectories: list = [[] for _ in range(n)] if keep_trajectories else None
    slots = len(batch.envs)
    live: dict[int, tuple[int, dm_env.TimeStep]] = {}
    next_episode = 0
    seconds_expert = 0.0
    while live or next_episode < n:
        started = []
        for slot in range(slots):
            if slot not in live and next_episode < n:
                live[slot] = (next_episode, batch.reset(slot, int(seeds[next_episode])))
                started.append(slot)
                next_episode += 1
        if started:
            controller.begin(np.array([live[s][0] for s in started]),
                             batch.split([live[s][1].observation for s in started])[1])
        order = sorted(live)
        novice_obs, expert_obs = batch.split([live[s][1].observation for s in order])
        episode_ids = np.array([live[s][0] for s in order])
        actions, novice_acted, queried, expert_actions = controller(novice_obs, expert_obs, episode_ids)
        seconds_expert += getattr(controller, "last_expert_seconds", 0.0)
        if expert_actions is not None and queried.any():
            obs_out.append(novice_obs[queried])
            label_out.append(np.asarray(expert_actions, dtype=np.float32).reshape(len(queried), -1)[queried])
        steps += len(order)
        novice_steps += int(novice_acted.sum())
        queries += int(queried.sum())
        for row, slot in enumerate(order):
            episode, _ = live[slot]
            timestep = batch.envs[slot].step(actions[row])
            returns[episode] += timestep.reward or 0.0
            if keep_trajectories:
                trajectories[episode].append(({k: v[row] for k, v in expert_obs.items()}, bool(novice_acted[row])))
            if timestep.last():
                crashed[episode] = timestep.discount == 0.0 and (timestep.reward or 0.0) < 0.0
                del live[slot]
                controller.end(np.array([episode]))
                if on_episode is not None:
                    on_episode(next_episode - len(live), n)
            else:
                live[slot] = (episode, timestep)
    obs_size, label_size = batch.obs_size, batch.label_size
    return Rollouts(
        returns=returns,
        crashed=crashed,
        steps=steps,
        novice_steps=novice_steps,
        expert_queries=queries,
        observations=np.concatenate(obs_out) if obs_out else np.zeros((0, obs_size), np.float32),
        labels=np.concatenate(label_out) if label_out else np.zeros((0, label_size), np.float32),
        seconds_expert=seconds_expert,
        trajectories=trajectories,
    )


def _seeds(seed: int, epoch: int, phase: int, count: int) -> np.ndarray:
    """Episode seeds for (run seed, epoch, phase): shared by every rule, so all see the same starts."""
    return np.random.SeedSequence([seed, epoch, phase]).generate_state(count)


def _stream(seed: int, epoch: int, name: str) -> int:
    tag = int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")
    return int(np.random.SeedSequence([seed, epoch, tag]).generate_state(1)[0])


class CombinedController(Controller):
    """The combined system: expert and novice propose, the rule decides (one call per step)."""

    def __init__(
        self, expert: Expert, novice: Novice, rule: DecisionRule, epoch: int, rng: np.random.Generator,
        space: ActionSpace = CONTINUOUS,
    ) -> None:
        self.expert, self.novice, self.rule, self.epoch, self.rng = expert, novice, rule, epoch, rng
        self.space = space
        self.last_expert_seconds = 0.0

    def begin(self, episodes: np.ndarray, expert_obs: dict) -> None:
        self.expert.begin_episodes(episodes, expert_obs)

    def end(self, episodes: np.ndarray) -> None:
        self.expert.end_episodes(episodes)

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray):
        tic = time.perf_counter()
        expert_action = self.expert.batch(expert_obs, episodes)
        self.last_expert_seconds = time.perf_counter() - tic
        n = self.rule.n_samples
        query = Query(
            epoch=self.epoch,
            novice_observation=novice_obs,
            novice_action=self.novice.act(novice_obs),
            expert_action=expert_action,
            samples=self.novice.sample(novice_obs, n) if n > 0 else None,
            rng=self.rng,
            space=self.space,
        )
        decision = self.rule.decide(query)
        return decision.action, decision.novice_acted, decision.expert_queried, expert_action


class NoviceController(Controller):
    """The novice alone (learning performance): its deterministic action everywhere."""

    def __init__(self, novice: Novice) -> None:
        self.novice = novice

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray):
        n = len(novice_obs)
        return self.novice.act(novice_obs), np.ones(n, dtype=bool), np.zeros(n, dtype=bool), None


novice_controller = NoviceController


@dataclasses.dataclass
class RunSpec:
    """One run: a rule on a task with a config and a seed; `out` holds its checkpoint."""

    task: str | EnvFactory
    expert: Expert
    rule: DecisionRule
    config: DaggerConfig = DaggerConfig()
    seed: int = 0
    out: Path | None = None
    label: str = ""


class _Run:
    """A run's state between epochs, saved to and restored from its checkpoint."""

    def __init__(self, spec: RunSpec, batch: EnvBatch) -> None:
        self.spec = spec
        self.batch = batch
        config = spec.config.novice
        if isinstance(batch.space, DiscreteActions) and config.loss != "cross_entropy":
            config = dataclasses.replace(config, loss="cross_entropy")  # a categorical novice
        self.novice = Novice(batch.obs_size, batch.act_size, config, seed=spec.seed)
        self.obs = np.zeros((0, batch.obs_size), np.float32)
        self.labels = np.zeros((0, batch.label_size), np.float32)
        self.hold_obs, self.hold_labels = self.obs.copy(), self.labels.copy()
        self.records: list[dict] = []
        self.epoch = 0
        self.pending: dict = {}
        if spec.out is not None:
            self._restore()

    @property
    def checkpoint(self) -> Path:
        return Path(self.spec.out) / "checkpoint.pt"

    def identity(self) -> dict:
        task = self.spec.task if isinstance(self.spec.task, str) else getattr(self.spec.task, "__name__", "custom")
        return {"task": task, "rule": self.spec.rule.id, "rule_params": self.spec.rule.params(),
                "config": self.spec.config.to_dict(), "seed": self.spec.seed, "expert": self.spec.expert.domain}

    def _restore(self) -> None:
        out = Path(self.spec.out)
        out.mkdir(parents=True, exist_ok=True)
        config_path = out / "config.json"
        identity = json.loads(json.dumps(self.identity()))
        if config_path.exists():
            saved = json.loads(config_path.read_text())
            saved_identity = {k: saved.get(k) for k in identity}
            if saved_identity != identity:
                raise ValueError(
                    f"{out} holds results of another configuration ({saved_identity}); "
                    f"refusing to mix them with {identity}: choose another output directory"
                )
        else:
            from dropdagger import __version__

            config_path.write_text(json.dumps({**identity, "version": __version__}, indent=2) + "\n")
        if not self.checkpoint.exists():
            return
        state = torch.load(self.checkpoint, map_location="cpu", weights_only=True)
        self.epoch = int(state["epoch"])
        self.records = list(state["records"])
        self.obs, self.labels = state["obs"].numpy(), state["labels"].numpy()
        self.hold_obs, self.hold_labels = state["hold_obs"].numpy(), state["hold_labels"].numpy()
        self.novice.load_state_dict(state["novice"])
        self.spec.rule.load_state_dict(state["rule"])

    def save(self) -> None:
        if self.spec.out is None:
            return
        state = {
            "epoch": self.epoch,
            "records": self.records,
            "obs": torch.from_numpy(self.obs),
            "labels": torch.from_numpy(self.labels),
            "hold_obs": torch.from_numpy(self.hold_obs),
            "hold_labels": torch.from_numpy(self.hold_labels),
            "novice": self.novice.state_dict(),
            "rule": self.spec.rule.state_dict(),
        }
        tmp = self.checkpoint.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, self.checkpoint)
        write_csv(Path(self.spec.out) / "results.csv", self.result_rows())

    def result_rows(self) -> list[dict]:
        params = self.spec.rule.params()
        base = {"rule": self.spec.rule.id, "tau": params.get("tau", ""), "p": params.get("p", ""),
                "dropout": self.spec.config.novice.rate_label, "seed": self.spec.seed}
        return [{**base, **record} for record in self.records]

    # -- the phases of one epoch -------------------------------------------------------------
    def collect(self, on_episode: Callable[[int, int], None] | None = None) -> None:
        """Combined-system episodes and labelling (Algorithm 1, lines 5-7)."""
        spec, epoch = self.spec, self.epoch
        tic = time.perf_counter()
        rng = np.random.default_rng(_stream(spec.seed, epoch, "rule"))
        self.novice.reseed(_stream(spec.seed, epoch, "samples"))
        controller = CombinedController(spec.expert, self.novice, spec.rule, epoch, rng, self.batch.space)
        rollouts = run_episodes(self.batch, _seeds(spec.seed, epoch, 0, spec.config.episodes), controller,
                                on_episode=on_episode)
        obs, labels = rollouts.observations, rollouts.labels
        holdout = float(getattr(spec.rule, "holdout", 0.0))
        if holdout > 0 and len(obs):
            held = np.random.default_rng(_stream(spec.seed, epoch, "holdout")).uniform(size=len(obs)) < holdout
            self.hold_obs = np.concatenate([self.hold_obs, obs[held]])
            self.hold_labels = np.concatenate([self.hold_labels, labels[held]])
            obs, labels = obs[~held], labels[~held]
        self.obs = np.concatenate([self.obs, obs])
        self.labels = np.concatenate([self.labels, labels])
        self.pending = {
            "epoch": epoch,
            "safety_return": float(rollouts.returns.mean()),
            "safety_return_std": float(rollouts.returns.std()),
            "novice_fraction": rollouts.novice_steps / max(rollouts.steps, 1),
            "crashes": int(rollouts.crashed.sum()),
            "combined_steps": rollouts.steps,
            "expert_queries": rollouts.expert_queries,
            "time_rollout": time.perf_counter() - tic - rollouts.seconds_expert,
            "time_label": rollouts.seconds_expert,
        }

    def training_data(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self.obs) == 0:  # e.g. SafeDAgger trusting its novice everywhere: keep the old novice
            return self.hold_obs, self.hold_labels
        return self.obs, self.labels

    def _learned_rates(self) -> dict:
        """Concrete Dropout's learned rate per layer (mean over members), for the records."""
        if not self.novice.config.concrete:
            return {}
        return {f"dropout_rate_{i}": float(r) for i, r in enumerate(self.novice.dropout_rates().mean(0))}

    def finish(self, train_seconds: float, group_size: int,
               on_episode: Callable[[int, int], None] | None = None) -> None:
        """Rule fitting, novice-alone evaluation, the epoch's record and checkpoint."""
        spec, epoch = self.spec, self.epoch
        tic = time.perf_counter()
        fit_data = (self.hold_obs, self.hold_labels) if len(self.hold_obs) else (self.obs, self.labels)
        if len(fit_data[0]):
            spec.rule.fit(self.novice, *fit_data, _stream(spec.seed, epoch, "rule_fit"), self.batch.space)
        fit_seconds = time.perf_counter() - tic
        tic = time.perf_counter()
        evaluation = run_episodes(self.batch, _seeds(spec.seed, epoch, 1, spec.config.eval_episodes),
                                  novice_controller(self.novice), on_episode=on_episode)
        self.records.append({
            **self.pending,
            "learning_return": float(evaluation.returns.mean()),
            "learning_return_std": float(evaluation.returns.std()),
            "learning_crashes": int(evaluation.crashed.sum()),
            "dataset_size": int(len(self.obs) + len(self.hold_obs)),
            "time_train": train_seconds + fit_seconds,
            "train_group_size": group_size,
            "time_eval": time.perf_counter() - tic,
            **self._learned_rates(),
        })
        self.epoch += 1
        self.save()


def run_group(specs: Sequence[RunSpec], progress: bool = False) -> list[list[dict]]:
    """Runs several DAgger runs that share a task; returns each run's per-epoch records
    (with its rule, tau, p, dropout and seed, as rows of a results table)."""
    if not specs:
        return []
    first = specs[0]
    make_env = env_factory(first.task, first.config.task_kwargs)
    for spec in specs[1:]:
        if spec.task != first.task or dict(spec.config.task_kwargs) != dict(first.config.task_kwargs):
            raise ValueError("run_group needs runs on the same task with the same task parameters")
    size = max(max(s.config.episodes, s.config.eval_episodes) for s in specs)
    batch = EnvBatch(make_env, min(size, 64))
    runs = [_Run(spec, batch) for spec in specs]
    total = sum(spec.config.epochs for spec in specs)
    bar = tqdm(total=total, initial=sum(r.epoch for r in runs), disable=not progress, desc="DAgger epochs")
    while True:
        todo = [r for r in runs if r.epoch < r.spec.config.epochs]
        if not todo:
            break
        epoch = min(r.epoch for r in todo)
        current = [r for r in todo if r.epoch == epoch]
        def episodes(run: _Run, phase: str) -> Callable[[int, int], None]:
            name = run.spec.label or run.spec.rule.id
            return lambda done, total: bar.set_postfix_str(f"{name} epoch {epoch}: {phase} episode {done}/{total}")

        for run in current:
            run.collect(episodes(run, "combined") if progress else None)
        bar.set_postfix_str(f"epoch {epoch}: training {len(current)} novice(s)")
        tic = time.perf_counter()
        groups: dict[tuple, list[_Run]] = {}
        for run in current:  # fit_many batches novices with identical optimiser settings
            groups.setdefault(optimiser_key(run.novice.config), []).append(run)
        for group in groups.values():
            fit_many(
                [r.novice for r in group],
                [r.training_data() for r in group],
                [_stream(r.spec.seed, epoch, "train") for r in group],
            )
        train_seconds = (time.perf_counter() - tic) / len(current)
        for run in current:
            run.finish(train_seconds, len(current), episodes(run, "novice-alone") if progress else None)
            bar.update(1)
    bar.close()
    return [r.result_rows() for r in runs]


def run(
    task: str | EnvFactory,
    expert: Expert,
    rule: DecisionRule,
    config: DaggerConfig = DaggerConfig(),
    seed: int = 0,
    out: str | Path | None = None,
    progress: bool = False,
) -> list[dict]:
    """Runs DAgger with `rule` on `task`; returns one record (dict) per DAgger epoch, with
    the run's rule, tau, p, dropout and seed.

    `task` is a registered name such as ``"dubins_room/exit"`` or a function seed -> env.
    With `out`, the run checkpoints there after every epoch and resumes from it.
    """
    spec = RunSpec(task, expert, rule, config, seed, Path(out) if out is not None else None)
    return run_group([spec], progress=progress)[0]


def load_run(out: str | Path) -> dict:
    """A run's checkpoint: ``records``, the trained ``novice``, and the dataset (``observations``,
    ``labels``) as of its last finished epoch."""
    path = Path(out) / "checkpoint.pt"
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}; pass the directory a run wrote (`out=`)")
    state = torch.load(path, map_location="cpu", weights_only=True)
    novice = Novice.from_state_dict(state["novice"])
    return {"records": list(state["records"]), "novice": novice, "epoch": int(state["epoch"]),
            "observations": state["obs"].numpy(), "labels": state["labels"].numpy()}


def rollout(
    task: str | EnvFactory,
    expert: Expert,
    novice: Novice,
    rule: DecisionRule | None,
    episodes: int,
    seed: int = 0,
    epoch: int = 0,
    task_kwargs: Mapping | None = None,
) -> Rollouts:
    """Episodes of the combined system under `rule` (or of the novice alone, `rule=None`),
    keeping each step's expert observation and who acted (``Rollouts.trajectories``)."""
    batch = EnvBatch(env_factory(task, task_kwargs), min(episodes, 64))
    if rule is None:
        controller = novice_controller(novice)
    else:
        rng = np.random.default_rng(_stream(seed, epoch, "rule"))
        controller = CombinedController(expert, novice, rule, epoch, rng, batch.space)
    return run_episodes(batch, _seeds(seed, epoch, 0 if rule is not None else 1, episodes), controller,
                        keep_trajectories=True)

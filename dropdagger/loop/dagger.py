"""The DAgger loop (the paper's Algorithm 1) for any decision rule.

Per DAgger epoch i = 0..K-1: run the combined system (the rule picks who acts at every step)
for `episodes` episodes in lockstep (`rollout.run_episodes`); keep the expert's label of every
state where it was queried (everywhere, for the paper's rules); aggregate; train the novice on
all data; evaluate the novice alone. Every random draw derives from (seed, epoch), so a run
that is interrupted and resumed from its per-epoch checkpoint (`runs.RunFolder`) ends with
the same results as one that was not. `run_group` advances several runs on one task together
and trains their novices in one call (`novice.fit_many`); each run's results are the same as
alone.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from dropdagger.util import checks
from dropdagger.experts.base import CheckedExpert, Expert
from dropdagger.loop.identity import SCHEMA, identity_columns
from dropdagger.util.progress import bar as progress_bar
from dropdagger.novice import NoviceConfig, fit_many, make_novice, novice_from_state, optimiser_key, trainer_for
from dropdagger.loop.config import DaggerConfig
from dropdagger.loop.rollout import (EnvBatch, EnvFactory, ExpertController, Rollouts, env_factory,
                                episode_seeds, phase, rollout, run_episodes, stream)
from dropdagger.rules import DecisionRule, DiscreteActions
from dropdagger.loop.runs import RunFolder, RunFolderError, open_runs

__all__ = ["DaggerConfig", "RunSpec", "env_factory", "identity_columns", "load_run", "rollout", "run", "run_group"]

CHECKPOINT_KEYS = ("epoch", "records", "obs", "labels", "hold_obs", "hold_labels", "novice", "rule")
"""What a run's checkpoint holds (beside its identity)."""
COLUMNS = ("rule", "tau", "p", "dropout", "seed", "epoch", "safety_return", "learning_return", "novice_fraction",
           "crashes", "dataset_size")


def task_identity(task: str | EnvFactory, name: str = "") -> str:
    """What names a run's task in its identity: the registered name, `name`, or the factory's
    qualified name (with a partial's arguments).

    Raises:
      ValueError: for a lambda or a function defined inside another (they cannot be told
        apart by name) without an explicit `name`.
    """
    if name:
        return name
    if isinstance(task, str):
        return task
    if isinstance(task, functools.partial):
        return f"{task_identity(task.func)}(*{task.args!r}, **{dict(sorted(task.keywords.items()))!r})"
    qualname = getattr(task, "__qualname__", "")
    if not qualname or "<lambda>" in qualname or "<locals>" in qualname:
        raise ValueError(f"the task factory {task!r} cannot be told apart from others by its name; give the run "
                         "a task_name (RunSpec(task_name=...), run(task_name=...)) or use a module-level function")
    return f"{getattr(task, '__module__', '?')}:{qualname}"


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
    task_name: str = ""
    """Names a task factory in the run's identity (needed for lambdas and local functions)."""
    run_hash: str = ""
    """The hash naming the run's folder (`presets.RunEntry.run_hash`), recorded in its config.json."""

    def __post_init__(self) -> None:
        if not isinstance(self.expert, Expert):
            raise ValueError(f"expert must be an Expert (e.g. dropdagger.experts.load(...)), got {self.expert!r}")
        if not isinstance(self.rule, DecisionRule):
            raise ValueError(f"rule must be a DecisionRule (e.g. rules.make_rule('dropout_dagger')), got {self.rule!r}")
        if not isinstance(self.config, DaggerConfig):
            raise ValueError(f"config must be a DaggerConfig, got {self.config!r}")
        checks.integer("seed", self.seed, 0, 2**63 - 1)
        if not (isinstance(self.task, str) or callable(self.task)):
            raise ValueError(f"task must be a 'domain/task' name or a task factory (random=seed) -> environment, got {self.task!r}")

    def rows(self, records: Sequence[Mapping]) -> list[dict]:
        """The run's records as rows of a results table: its rule, tau, p, dropout and seed first."""
        ident = identity_columns(self.rule.id, self.rule.params(), self.config.novice, self.seed)
        return [{**ident, **record} for record in records]

    def identity(self, obs_size: int | None = None, discrete: bool = False) -> dict:
        """What a run's results depend on, in the current schema (`identity`; its folder refuses
        anything else); given the novice's observation size and whether the actions are discrete,
        with the novice's settings decided for the task (`NoviceConfig.for_task`)."""
        config = self.config
        if obs_size is not None:
            config = dataclasses.replace(config, novice=config.novice.for_task(obs_size, discrete))
        cls = type(self.rule)
        return {"schema": SCHEMA, "task": task_identity(self.task, self.task_name), "rule": self.rule.id,
                "rule_class": f"{cls.__module__}:{cls.__qualname__}", "rule_params": self.rule.params(),
                "rule_attributes": self.rule.attributes(), "config": config.to_dict(), "seed": self.seed,
                "expert": self.expert.identity()}


class _Run:
    """A run's state between epochs, saved to and restored from its folder."""

    def __init__(self, spec: RunSpec, batch: EnvBatch, folder: RunFolder | None) -> None:
        self.spec, self.batch, self.folder = spec, batch, folder
        self.expert = CheckedExpert(spec.expert)  # its answers checked before they act
        view = batch.view
        config = spec.config.novice.for_task(view.obs_size, isinstance(view.space, DiscreteActions))
        self.novice = make_novice(view.obs_size, view.act_size, config, seed=spec.seed)
        self.obs = np.zeros((0, view.obs_size), np.float32)
        self.labels = np.zeros((0, view.label_size), np.float32)
        self.hold_obs, self.hold_labels = self.obs.copy(), self.labels.copy()
        self.records: list[dict] = []
        self.epoch = 0
        self.pending: dict = {}
        state = folder.load() if folder is not None else None
        if state is not None:
            self._restore(state, folder)
            folder.write_table(self.rows(), COLUMNS)  # repairs a deleted or truncated table
            _check_trainer(folder, self.records, self.novice.config, self.done)

    def _restore(self, state: dict, folder: RunFolder) -> None:
        """Takes up a verified checkpoint, refusing one of another layout or whose epoch
        disagrees with its records (nothing is written before it is whole)."""
        def refuse(what: str, err: Exception | None = None) -> RunFolderError:
            return RunFolderError(f"{folder.checkpoint} {what}; delete it to recompute the run"
                                  + (f" ({type(err).__name__}: {err})" if err is not None else ""))

        missing = [key for key in CHECKPOINT_KEYS if key not in state]
        if missing:
            raise refuse(f"was written by another layout of checkpoints (it lacks {missing})")
        records = list(state["records"])
        epoch = state["epoch"]
        if not (checks.is_integer(epoch) and int(epoch) == len(records)
                and [r.get("epoch") for r in records] == list(range(len(records)))):
            raise refuse(f"says epoch {epoch!r} but holds the records of epochs {[r.get('epoch') for r in records]}")
        try:
            obs, labels = state["obs"].numpy(), state["labels"].numpy()
            hold_obs, hold_labels = state["hold_obs"].numpy(), state["hold_labels"].numpy()
            self.novice.load_state_dict(state["novice"])
            self.spec.rule.load_state_dict(state["rule"])
        except (KeyError, TypeError, AttributeError, RuntimeError) as err:  # torch's for weights of other shapes
            raise refuse("does not fit this run's novice or rule", err) from err
        self.epoch, self.records = int(epoch), records
        self.obs, self.labels, self.hold_obs, self.hold_labels = obs, labels, hold_obs, hold_labels

    @property
    def done(self) -> bool:
        return self.epoch >= self.spec.config.epochs

    def rows(self) -> list[dict]:
        return self.spec.rows(self.records)

    def save(self) -> None:
        if self.folder is None:
            return
        state = {"epoch": self.epoch, "records": self.records, "obs": torch.from_numpy(self.obs),
                 "labels": torch.from_numpy(self.labels), "hold_obs": torch.from_numpy(self.hold_obs),
                 "hold_labels": torch.from_numpy(self.hold_labels), "novice": self.novice.state_dict(),
                 "rule": self.spec.rule.state_dict()}
        self.folder.save(state, self.rows(), COLUMNS)

    # -- the phases of one epoch -------------------------------------------------------------
    def collect(self, on_episode: Callable[[int, int], None] | None = None) -> None:
        """Combined-system episodes and labelling (Algorithm 1, lines 5-7)."""
        spec, epoch = self.spec, self.epoch
        tic = time.perf_counter()
        step = phase(self.expert, self.novice, spec.rule, spec.seed, epoch, self.batch.view.space)
        rollouts = finite_returns(run_episodes(self.batch, step.seeds(spec.seed, epoch, spec.config.episodes),
                                               step.controller, on_episode=on_episode), spec, "combined-system")
        obs, labels = rollouts.observations, rollouts.labels
        holdout = spec.rule.holdout_share()
        if holdout > 0 and len(obs):
            held = np.random.default_rng(stream(spec.seed, epoch, "holdout")).uniform(size=len(obs)) < holdout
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
            **rollouts.burden(),
            "crashes": int(rollouts.crashed.sum()),
            "combined_steps": rollouts.steps,
            "expert_queries": rollouts.expert_queries,
            "time_rollout": time.perf_counter() - tic - rollouts.seconds_expert,
            "time_label": rollouts.seconds_expert,
        }

    def training_data(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self.obs) == 0:  # e.g. SafeDAgger trusting its novice everywhere: train on the held-out share
            return self.hold_obs, self.hold_labels
        return self.obs, self.labels

    def finish(self, train_seconds: float, trainer: str, expert_return: float,
               on_episode: Callable[[int, int], None] | None = None) -> None:
        """Rule fitting, novice-alone evaluation, the epoch's record and checkpoint;
        `expert_return` is the expert's mean return on the same evaluation starts."""
        spec, epoch = self.spec, self.epoch
        tic = time.perf_counter()
        fit_data = (self.hold_obs, self.hold_labels) if len(self.hold_obs) else (self.obs, self.labels)
        if len(fit_data[0]):
            spec.rule.fit(self.novice, *fit_data, stream(spec.seed, epoch, "rule_fit"), self.batch.view.space)
        fit_seconds = time.perf_counter() - tic
        tic = time.perf_counter()
        step = phase(self.expert, self.novice, None, spec.seed, epoch, self.batch.view.space, spec.config.eval_policy)
        evaluation = finite_returns(run_episodes(self.batch, step.seeds(spec.seed, epoch, spec.config.eval_episodes),
                                                 step.controller, on_episode=on_episode), spec, "novice-alone")
        rates = self.novice.dropout_rates().mean(0) if self.novice.config.concrete else []
        self.records.append({
            **self.pending,
            "learning_return": float(evaluation.returns.mean()),
            "learning_return_std": float(evaluation.returns.std()),
            "learning_crashes": int(evaluation.crashed.sum()),
            "expert_return": expert_return,
            "dataset_size": int(len(self.obs) + len(self.hold_obs)),
            "time_train": train_seconds + fit_seconds,
            "trainer": trainer,
            "time_eval": time.perf_counter() - tic,
            **{f"dropout_rate_{i}": float(r) for i, r in enumerate(rates)},
        })
        self.epoch += 1
        self.save()


def _check_trainer(folder: RunFolder, records: Sequence[Mapping], config: NoviceConfig, done: bool) -> None:
    """Refuses to resume a run under another trainer than the one its records name (the native
    kernel and the torch trainer round differently: the run would not be the one it claims)."""
    saved = next((r["trainer"] for r in reversed(records) if r.get("trainer")), "")
    current = trainer_for(config)
    if saved and not done and saved != current:
        raise RunFolderError(
            f"{folder.out} was trained with the {saved!r} trainer, but this process would train with {current!r}; "
            f"resume it where {saved!r} is used (DROPDAGGER_TRAINER={saved}), or choose another output folder")


def _train(runs: Sequence[_Run], epoch: int) -> tuple[float, str]:
    """Trains the runs' novices, one `fit_many` call per set of shared optimiser settings;
    returns the seconds per run and the trainer used."""
    tic = time.perf_counter()
    groups: dict[tuple, list[_Run]] = {}
    for run in runs:
        groups.setdefault(optimiser_key(run.novice.config), []).append(run)
    trainer = ""
    for group in groups.values():
        trainer = fit_many([r.novice for r in group], [r.training_data() for r in group],
                           [stream(r.spec.seed, epoch, "train") for r in group])
    return (time.perf_counter() - tic) / len(runs), trainer


def run_group(specs: Sequence[RunSpec], progress: bool = False) -> list[list[dict]]:
    """Runs several DAgger runs that share a task; returns each run's per-epoch records.

    Raises:
      ValueError: for runs on different tasks, or bad settings.
      runs.RunFolderError: for an output folder that is locked, unwritable or holds another
        configuration's files.
    """
    if not specs:
        return []
    first = specs[0]
    for spec in specs[1:]:
        if task_identity(spec.task, spec.task_name) != task_identity(first.task, first.task_name) or \
                dict(spec.config.task_kwargs) != dict(first.config.task_kwargs):
            raise ValueError("run_group needs runs on the same task with the same task parameters")
    make_env = env_factory(first.task, first.config.task_kwargs)
    size = max(max(s.config.episodes, s.config.eval_episodes) for s in specs)
    batch = EnvBatch(make_env, min(size, 64))  # its observation size decides the novice's defaults
    folders = [RunFolder(s.out, s.identity(batch.view.obs_size, isinstance(batch.view.space, DiscreteActions)), s.run_hash) if s.out is not None else None
               for s in specs]
    with open_runs([f for f in folders if f is not None]):  # locks every folder before any training
        for spec in specs:
            _check_expert(spec.expert, batch.view)
        runs = [_Run(spec, batch, folder) for spec, folder in zip(specs, folders)]
        ceilings: dict[tuple, float] = {}  # the expert's return on each set of evaluation starts
        bar = progress_bar(sum(s.config.epochs for s in specs), sum(r.epoch for r in runs), disable=not progress)
        while not all(run.done for run in runs):
            epoch = min(r.epoch for r in runs if not r.done)
            current = [r for r in runs if not r.done and r.epoch == epoch]

            def episodes(run: _Run, phase: str) -> Callable[[int, int], None] | None:
                name = run.spec.label or run.spec.rule.id
                return (lambda done, total: bar.set_postfix_str(f"{name} epoch {epoch}: {phase} {done}/{total}",
                                                                refresh=False)) if progress else None

            for run in current:
                run.collect(episodes(run, "combined"))
            bar.set_postfix_str(f"epoch {epoch}: training {len(current)} novice(s)", refresh=False)
            seconds, trainer = _train(current, epoch)
            for run in current:
                baseline = _expert_return(run, epoch, ceilings)
                run.finish(seconds, trainer, baseline, episodes(run, "novice-alone"))
                bar.update(1)
        bar.close()
    return [r.records for r in runs]


def _expert_return(run: _Run, epoch: int, cache: dict[tuple, float]) -> float:
    """The expert's mean return on the run's evaluation starts at `epoch` (computed once per
    expert and set of starts: every rule of a seed shares them), the ceiling of its learning curve."""
    spec = run.spec
    key = (id(spec.expert), spec.seed, epoch, spec.config.eval_episodes)
    if key not in cache:
        spec.expert.reseed(stream(spec.seed, epoch, "expert_eval"))
        starts = episode_seeds(spec.seed, epoch, 1, spec.config.eval_episodes)
        rollouts = run_episodes(run.batch, starts, ExpertController(run.expert))
        cache[key] = float(finite_returns(rollouts, spec, "expert-alone").returns.mean())
    return cache[key]


def finite_returns(rollouts: Rollouts, spec: RunSpec, phase: str) -> Rollouts:
    """`rollouts` if every episode's return is finite, else ValueError naming the task (a NaN
    reward would be averaged into the results)."""
    bad = rollouts.returns[~np.isfinite(rollouts.returns)]
    if len(bad):
        raise ValueError(f"task {task_identity(spec.task, spec.task_name)!r} gave non-finite rewards: {len(bad)} of "
                         f"{len(rollouts.returns)} {phase} episodes returned {bad[0]}; rewards must be finite numbers")
    return rollouts


def _check_expert(expert: Expert, view) -> None:
    """Refuses an expert whose actions or observations do not fit the task."""
    discrete = isinstance(view.space, DiscreteActions)
    expected = () if discrete else (view.act_size,)
    if tuple(expert.action_shape) != expected:
        kind = f"discrete (one index of {view.act_size} actions)" if discrete else f"continuous of shape {expected}"
        raise ValueError(f"{type(expert).__name__} gives actions of shape {tuple(expert.action_shape)}, but the task's "
                         f"actions are {kind}; load the expert for this task (experts.load(domain, env=env))")
    missing = sorted(set(expert.observation_shapes) - set(view.expert_keys))
    if missing:
        raise ValueError(f"{type(expert).__name__} reads observation keys {missing} that the task does not show the "
                         f"expert (it shows {list(view.expert_keys)})")


def run(
    task: str | EnvFactory,
    expert: Expert,
    rule: DecisionRule,
    config: DaggerConfig = DaggerConfig(),
    seed: int = 0,
    out: str | Path | None = None,
    progress: bool = False,
    task_name: str = "",
) -> list[dict]:
    """Runs DAgger with `rule` on `task`.

    Args:
      task: a registered name such as ``"dubins_room/exit"``, or a task factory ``(random=seed) -> env``.
      expert: the labeller (`dropdagger.experts.load`).
      rule: who acts (`dropdagger.rules`).
      config: epochs, episodes, the novice's settings.
      seed: every random draw of the run derives from it.
      out: a folder to checkpoint into after every epoch (and resume from).
      progress: show a progress bar.
      task_name: names a task factory in the run's identity (needed for lambdas).

    Returns:
      One row per DAgger epoch: the run's rule, tau, p, dropout and seed, and the epoch's
      metrics (safety_return, learning_return, novice_fraction, crashes, ...).
    """
    spec = RunSpec(task, expert, rule, config, seed, Path(out) if out is not None else None, task_name=task_name)
    return spec.rows(run_group([spec], progress=progress)[0])


def load_run(out: str | Path) -> dict:
    """A run's checkpoint: ``records``, the trained ``novice``, ``epoch``, the dataset
    (``observations``, ``labels``) and its rule's learned state (``rule``: `DecisionRule.state_dict`,
    empty for a rule without learned parts) as of its last finished epoch.

    Raises:
      FileNotFoundError: where `out` holds no checkpoint.
      runs.RunFolderError: for a damaged checkpoint or config.json.
    """
    out = Path(out)
    config = out / "config.json"
    if not (out / "checkpoint.pt").exists() or not config.exists():
        raise FileNotFoundError(f"no checkpoint at {out / 'checkpoint.pt'}; pass the folder a run wrote (`out=`)")
    state = RunFolder.written(out).load()
    novice = novice_from_state(state["novice"])
    return {"records": list(state["records"]), "novice": novice, "epoch": int(state["epoch"]),
            "observations": state["obs"].numpy(), "labels": state["labels"].numpy(), "rule": dict(state.get("rule") or {})}

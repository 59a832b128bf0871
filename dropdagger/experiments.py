"""Experiment presets (the paper's figures), sweeps over seeds, and the tidy results table.

A preset is a TOML file (`dropdagger/presets/fig3.toml` ... `fig6.toml`): the task, its
parameters, the DAgger and novice settings, and the list of rule settings to compare.
`reproduce` resolves presets into runs, runs them (in this process, in local worker
processes, or on a Dask cluster) in groups that share a task so their novices train in one
batched step, and writes ``DIR/results.csv`` with one row per (figure, rule setting, seed,
epoch). Runs live in ``DIR/runs/<task>/<setting>-<hash>/seed<k>`` keyed by their full
configuration, so figures that share a setting (fig5 and fig6 share DropoutDAgger at
tau=0.3, p=0.6, d=0.05) share the run, a finished run is not recomputed, and results of
different configurations are never mixed.
"""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
import hashlib
import json
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from dropdagger.dagger import DaggerConfig, RunSpec, run_group
from dropdagger.novice import NoviceConfig
from dropdagger.rules import make_rule
from dropdagger.tables import read_csv, write_csv

PRESET_DIR = Path(__file__).resolve().parent / "presets"
FIGURES = ("fig3", "fig4", "fig5", "fig6")
COLUMNS = ("figure", "rule", "tau", "p", "dropout", "seed", "epoch", "safety_return", "learning_return",
           "novice_fraction", "crashes", "dataset_size")


def preset_names() -> list[str]:
    """The presets shipped with the package: the paper's figures, then the experiments beyond."""
    return list(FIGURES) + sorted(p.stem for p in PRESET_DIR.glob("*.toml") if p.stem not in FIGURES)


def load_preset(name_or_path: str) -> dict:
    """A preset by name (fig3..fig6, or an experiment beyond the paper) or path to a TOML file."""
    path = Path(name_or_path)
    if name_or_path in preset_names():
        path = PRESET_DIR / f"{name_or_path}.toml"
    elif path.suffix != ".toml" or not path.exists():
        raise ValueError(
            f"unknown figure {name_or_path!r}; valid: {preset_names()}, 'all' (the paper's figures), "
            "'beyond' (the rest), or a preset .toml file"
        )
    with path.open("rb") as f:
        try:
            return tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"preset {path} is not valid TOML: {err}") from err


PRESET_KEYS = {"figure", "title", "task", "panels"}  # a preset's plain top-level settings


def apply_overrides(preset: dict, overrides: Sequence[str]) -> dict:
    """Applies ``section.key=value`` settings (values parsed as TOML) to a copy of `preset`."""
    preset = copy.deepcopy(preset)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"--set expects key=value, got {item!r}")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        node = preset
        parts = key.split(".")
        if len(parts) == 1 and key not in PRESET_KEYS:
            raise ValueError(f"--set {key}: unknown setting; top-level settings: {sorted(PRESET_KEYS)}, "
                             "or section.key for a section")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ValueError(f"--set {key}: no section {part!r}; sections: {sorted(k for k, v in preset.items() if isinstance(v, dict))}")
            node = node[part]
        node[parts[-1]] = value
    return preset


@dataclasses.dataclass(frozen=True)
class RunEntry:
    """One rule setting of a figure, fully resolved (plain data, sent to workers)."""

    figure: str
    task: str
    task_kwargs: dict
    rule: str
    rule_params: dict
    config: dict
    seed: int

    def config_hash(self) -> str:
        ident = {"task": self.task, "task_kwargs": self.task_kwargs, "rule": self.rule,
                 "rule_params": self.rule_params, "config": self.config}
        return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:10]

    def dropout_label(self) -> float | str:
        """The novice's dropout rate, or "concrete" where it is learned."""
        return NoviceConfig.from_dict(self.config["novice"]).rate_label

    def setting(self) -> str:
        params = "_".join(f"{k}{v}" for k, v in sorted(self.rule_params.items()))
        d = self.dropout_label()
        return f"{self.rule}{'_' + params if params else ''}_{'concrete' if d == 'concrete' else f'd{d}'}"

    def directory(self, out: Path) -> Path:
        return Path(out) / "runs" / self.task.replace("/", "-") / f"{self.setting()}-{self.config_hash()}" / f"seed{self.seed}"


def valid_seed(seed: object) -> bool:
    """Whether `seed` can seed a run: an integer in [0, 2**63) (the loop derives every stream from it)."""
    return isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed < 2**63


def shrink(preset: dict) -> dict:
    """A copy of `preset` with its [quick] section applied (smoke-sized runs)."""
    preset = copy.deepcopy(preset)
    q = dict(preset.pop("quick", {}))
    if "train_epochs" in q:
        preset.setdefault("novice", {})["train_epochs"] = q.pop("train_epochs")
    preset.setdefault("dagger", {}).update(q)
    return preset


def resolve(preset: dict, seeds: Iterable[int], quick: bool = False) -> list[RunEntry]:
    """Expands a preset into validated runs (bad names or values raise before any work)."""
    from dropdagger.dagger import env_factory

    figure = preset.get("figure", "custom")
    if "task" not in preset:
        raise ValueError(f"preset {figure!r} names no task; give task = \"DOMAIN/TASK\" (e.g. \"dubins_room/exit\")")
    task = preset["task"]
    task_kwargs = dict(preset.get("task_kwargs", {}))
    env_factory(task, task_kwargs)  # refuses unknown tasks or bad task parameters now
    if quick:
        preset = shrink(preset)
    dagger = dict(preset.get("dagger", {}))
    novice = dict(preset.get("novice", {}))
    dagger_fields = {f.name for f in dataclasses.fields(DaggerConfig)} - {"novice", "task_kwargs"}
    novice_fields = {f.name for f in dataclasses.fields(NoviceConfig)}
    for section, settings, valid in (("dagger", dagger, dagger_fields), ("novice", novice, novice_fields)):
        unknown = sorted(set(settings) - valid)
        if unknown:
            raise ValueError(f"unknown [{section}] settings {unknown}; valid: {sorted(valid)}")
    seeds = list(seeds)
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct, got {seeds}")
    entries = []
    for run in preset.get("runs", []):
        run = dict(run)
        if "rule" not in run:
            raise ValueError(f"every [[runs]] entry needs a rule; got {run}")
        rule = run.pop("rule")
        # Novice settings may differ per run (fig6's dropout rate, Concrete Dropout).
        nov = {**novice, **{k: run.pop(k) for k in list(run) if k in novice_fields}}
        params = make_rule(rule, **run).params()  # validates; unset hyperparameters take their defaults
        config = DaggerConfig(novice=NoviceConfig.from_dict(nov), task_kwargs=task_kwargs, **dagger)
        for seed in seeds:
            if not valid_seed(seed):
                raise ValueError(f"seeds must be integers in [0, 2**63), got {seed!r}")
            entries.append(RunEntry(figure, task, task_kwargs, rule, params, config.to_dict(), seed))
    if not entries:
        raise ValueError(f"preset {figure!r} lists no [[runs]]")
    return entries


def _expert_for(task: str, task_kwargs: Mapping):
    from dropdagger import experts
    from dropdagger.dagger import env_factory

    env = env_factory(task, task_kwargs)(0)
    return experts.load(task.split("/")[0], env=env)


def run_unit(entries: Sequence[RunEntry], out: str, threads: int = 1,
             progress: bool = False) -> list[tuple[RunEntry, list[dict]]]:
    """Runs entries that share a task as one group (a worker's unit of work)."""
    import torch

    torch.set_num_threads(threads)
    expert = _expert_for(entries[0].task, entries[0].task_kwargs)
    specs = [
        RunSpec(e.task, expert, make_rule(e.rule, **e.rule_params), DaggerConfig.from_dict(e.config), e.seed,
                e.directory(Path(out)), label=e.setting())
        for e in entries
    ]
    tic = time.perf_counter()
    records = run_group(specs, progress=progress)
    seconds = time.perf_counter() - tic
    return [(e, [{**r, "unit_seconds": seconds} for r in rec]) for e, rec in zip(entries, records)]


def plan_units(entries: Sequence[RunEntry], workers: int) -> list[list[RunEntry]]:
    """Groups distinct runs by (task, task parameters, seed), largest first.

    A group's novices train in one batched step, so groups stay whole unless a group holds
    more than a worker's share of all runs: then it is halved, so that `workers` processes
    finish together rather than one waiting on the biggest group.
    """
    unique: dict[Path, RunEntry] = {}
    for e in entries:
        unique.setdefault(e.directory(Path(".")), e)
    groups: dict[tuple, list[RunEntry]] = {}
    for e in unique.values():
        groups.setdefault((e.task, json.dumps(e.task_kwargs, sort_keys=True), e.seed), []).append(e)
    units = sorted(groups.values(), key=len, reverse=True)
    share = -(-len(unique) // workers)
    while workers > 1 and len(units[0]) > 1 and (len(units[0]) > share or len(units) < workers):
        big = units.pop(0)
        half = (len(big) + 1) // 2
        units += [big[:half], big[half:]]
        units.sort(key=len, reverse=True)
    return units


def executor_for(workers: int, scheduler: str | None) -> tuple[concurrent.futures.Executor | None, Callable[[], None]]:
    """Local processes (`workers` > 1), a Dask cluster (`scheduler` address), or None (serial),
    with the function that releases it."""
    if scheduler:
        try:
            from distributed import Client
        except ImportError as err:  # pragma: no cover
            raise ValueError("--scheduler needs dask.distributed: pip install 'dropdagger[sweep]'") from err
        client = Client(scheduler)
        return client.get_executor(), client.close
    if workers > 1:
        import multiprocessing

        pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        return pool, pool.shutdown
    return None, lambda: None


def execute(
    entries: Sequence[RunEntry],
    out: Path,
    workers: int = 1,
    scheduler: str | None = None,
    executor: concurrent.futures.Executor | None = None,
    progress: bool = True,
) -> dict[Path, list[dict]]:
    """Runs every distinct entry; returns records by run directory."""
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    units = plan_units(entries, workers if executor is None else max(workers, 2))
    release: Callable[[], None] = lambda: None  # noqa: E731
    if executor is None:
        executor, release = executor_for(workers, scheduler)
    results: dict[Path, list[dict]] = {}
    from tqdm.auto import tqdm

    bar = tqdm(total=len(units), disable=not progress, desc="run groups")
    try:
        if executor is None:  # serial: the groups' own bars (epochs, episodes) show under this one
            outputs = []
            for unit in units:
                outputs.append(run_unit(unit, str(out), progress=progress))
                bar.update(1)
        else:
            futures = [executor.submit(run_unit, unit, str(out)) for unit in units]
            outputs = []
            for future in concurrent.futures.as_completed(futures):
                outputs.append(future.result())
                bar.update(1)
    finally:
        bar.close()
        release()
    for output in outputs:
        for entry, records in output:
            results[entry.directory(Path("."))] = records
    return results


def result_rows(entries: Sequence[RunEntry], results: Mapping[Path, list[dict]]) -> list[dict]:
    """The tidy table: one row per (figure, rule setting, seed, epoch)."""
    rows = []
    for e in entries:
        for record in results[e.directory(Path("."))]:
            rows.append({
                "figure": e.figure,
                "rule": e.rule,
                "tau": e.rule_params.get("tau", ""),
                "p": e.rule_params.get("p", ""),
                "dropout": e.dropout_label(),
                "seed": e.seed,
                **{k: v for k, v in record.items() if k not in ("unit_seconds",)},
                "setting": e.setting(),
                "task": e.task,
            })
    return rows


def results_table(out: str | Path) -> Path:
    """DIR/results.csv as `reproduce` wrote it; in a directory of `dropdagger run` outputs, it
    is (re)gathered from their per-run tables (one line per run setting, `figure` the task)."""
    out = Path(out)
    table = out / "results.csv"
    if table.exists() and (out / "reproduce.json").exists():
        return table
    rows = []
    for path in sorted(out.glob("runs/*/*/seed*/results.csv")):
        task = path.parent.parent.parent.name
        rows += [{"figure": task, **row} for row in read_table(path)]
    if not rows:
        raise ValueError(f"{table} does not exist and {out} holds no runs; run `dropdagger reproduce ... --out "
                         f"{out}` or `dropdagger run ... --out {out}` first")
    return write_table(rows, out)


def write_table(rows: Sequence[dict], out: Path) -> Path:
    """Writes DIR/results.csv (and results.parquet when pandas and pyarrow are installed)."""
    out.mkdir(parents=True, exist_ok=True)
    path = write_csv(out / "results.csv", rows, COLUMNS)
    try:
        import pandas as pd

        table = pd.read_csv(path, dtype={"tau": str, "p": str, "dropout": str}, keep_default_na=False)
        table.to_parquet(out / "results.parquet")
    except ImportError:
        pass
    return path


read_table = read_csv  # rows of a results table, numbers as floats


def reproduce(
    figures: Sequence[str],
    seeds: Sequence[int],
    out: str | Path,
    quick: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    overrides: Sequence[str] = (),
    progress: bool = True,
    plot: bool = True,
    executor: concurrent.futures.Executor | None = None,
) -> Path:
    """Runs the named figures' presets; writes DIR/results.csv and the figures; returns the table."""
    out = Path(out)
    groups = {"all": list(FIGURES), "beyond": [n for n in preset_names() if n not in FIGURES]}
    names = [name for figure in figures for name in groups.get(figure, [figure])]
    # --set applies after --quick's shrinking, so an explicit setting wins.
    presets = [apply_overrides(shrink(load_preset(name)) if quick else load_preset(name), overrides) for name in names]
    entries = [e for preset in presets for e in resolve(preset, list(seeds))]
    tic = time.perf_counter()
    results = execute(entries, out, workers, scheduler, executor=executor, progress=progress)
    rows = result_rows(entries, results)
    table = write_table(rows, out)
    (out / "reproduce.json").write_text(json.dumps({
        "figures": names, "seeds": list(seeds), "quick": quick, "overrides": list(overrides),
        "workers": workers, "wall_seconds": round(time.perf_counter() - tic, 1),
    }, indent=2) + "\n")
    if plot:
        from dropdagger.plotting import plot_results

        plot_results(table, out / "figures", presets={p.get("figure", "custom"): p for p in presets})
    return table

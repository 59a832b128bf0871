"""Experiment presets: TOML files (the paper's figures and the experiments beyond it) that
resolve into fully specified, validated runs.

A preset names the task and its parameters, the DAgger, novice and expert settings, and the
list of rule settings to compare; its [quick] section shrinks it to a smoke test. Settings a
preset leaves out take the defaults of `DaggerConfig` and `NoviceConfig`; `dropdagger run`
builds a one-run preset (`single_run`) and goes through the same `resolve`.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import json
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from dropdagger.loop.config import DaggerConfig
from dropdagger.loop.identity import name_form
from dropdagger.novice.config import NoviceConfig
from dropdagger.rules import make_rule
from dropdagger.util import checks
from dropdagger.util.names import FIGURES, PRESET_DIR, preset_names, unknown_figure  # noqa: F401 - presets' own names

if TYPE_CHECKING:  # reading presets and their tables needs neither torch nor the loop
    from dropdagger.experts.base import Expert
    from dropdagger.loop.dagger import RunSpec

PANELS = ("safety", "learning", "novice_fraction", "dropout_rate", "tradeoff", "crashes", "learning_crashes",
          "dataset_size", "combined_steps", "expert_queries", "expert_return", "time_rollout", "time_label",
          "time_train", "time_eval", "expert_share", "interventions", "intervention_length")
"""The panels a preset's figure can draw: safety and learning returns, the trade-off's safety
against learning, or any per-epoch column a run records (`dropdagger.results.plotting` draws them)."""
SECTIONS = {"task_kwargs", "dagger", "novice", "expert", "quick"}
PLAIN = {"figure", "title", "task", "panels"}
QUICK = {"epochs": 3, "episodes": 5, "eval_episodes": 5, "train_epochs": 5}
"""The [quick] size of a preset that names none (and of `dropdagger run --quick`)."""
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")
"""A figure's name: it names files (FIG_tradeoff.png, a temporary .FIG_fans.png.*.tmp), which a
file system holds to 255 bytes."""


def load_preset(name_or_path: str | Path) -> dict:
    """A preset by name (fig3..fig6, or an experiment beyond the paper) or path to a TOML file.

    Raises:
      ValueError: for an unknown name, a missing file, or invalid TOML (naming the file).
    """
    name = str(name_or_path)
    path = PRESET_DIR / f"{name}.toml" if name in preset_names() else Path(name)
    if path.suffix != ".toml" or not path.is_file():
        raise unknown_figure(name)
    with path.open("rb") as f:
        try:
            preset = tomllib.load(f)
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"preset {path} is not valid TOML: {err}") from err
        except RecursionError as err:
            raise ValueError(f"preset {path} nests too deeply to be a preset") from err
    try:
        check_preset(preset)
    except ValueError as err:
        raise ValueError(f"preset {path}: {err}") from err
    return preset


def parse_value(raw: str) -> object:
    """A command-line value read as TOML (numbers, booleans, lists, strings); else the text."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw
    except RecursionError as err:
        raise ValueError(f"the value {raw[:40]!r}... nests too deeply") from err


def parse_assignments(items: Iterable[str], option: str) -> list[tuple[str, object]]:
    """``key=value`` strings as (key, parsed value) pairs.

    Raises:
      ValueError: for an item without "=", naming the option.
    """
    pairs = []
    for item in items or ():
        key, sep, raw = str(item).partition("=")
        if not sep or not key:
            raise ValueError(f"{option} expects key=value, got {item!r}")
        pairs.append((key.strip(), parse_value(raw)))
    return pairs


def apply_overrides(preset: Mapping, overrides: Sequence[str]) -> dict:
    """Applies ``section.key=value`` settings to a copy of `preset` (``runs`` entries can't be set);
    ``section.key=`` (nothing after "=") removes the key, so the library's default applies."""
    preset = copy.deepcopy(dict(preset))
    items = [str(item) for item in overrides or ()]
    for item, (key, value) in zip(items, parse_assignments(items, "--set")):
        parts = key.split(".")
        if len(parts) == 1:
            if key not in PLAIN:
                raise ValueError(f"--set {key}: unknown setting; top-level settings: {sorted(PLAIN)}, or section.key "
                                 f"for a section of {sorted(SECTIONS)}")
            preset[key] = value
            continue
        if len(parts) != 2 or parts[0] not in SECTIONS:
            raise ValueError(f"--set {key}: no section {parts[0]!r}; sections: {sorted(SECTIONS)}")
        if item.endswith("="):  # nothing after "=": back to the library's default
            preset.get(parts[0], {}).pop(parts[1], None)
        else:
            preset.setdefault(parts[0], {})[parts[1]] = value
    return preset


def shrink(preset: Mapping) -> dict:
    """A copy of `preset` with its [quick] section (or `QUICK`) applied: smoke-sized runs."""
    preset = copy.deepcopy(dict(preset))
    quick = dict(preset.pop("quick", QUICK))
    if "train_epochs" in quick:
        preset.setdefault("novice", {})["train_epochs"] = quick.pop("train_epochs")
    preset.setdefault("dagger", {}).update(quick)
    preset["quick_size"] = True
    return preset


def sized(preset: Mapping, quick: bool = False, overrides: Sequence[str] = (),
          settings: Mapping[str, Mapping] | None = None) -> dict:
    """A copy of `preset` at the size a run uses: its [quick] section applied if `quick`, then the
    explicit settings (``section.key=value`` overrides, then {section: {key: value}} tables),
    which win over `quick`. The one place that order is decided (`run` and `reproduce` call it)."""
    preset = apply_overrides(shrink(preset) if quick else preset, overrides)
    for section, values in (settings or {}).items():
        preset.setdefault(section, {}).update(values)
    return preset


def single_run(task: str, rule: str, rule_params: Mapping, dagger: Mapping = (), novice: Mapping = (),
               task_kwargs: Mapping = (), expert: Mapping = ()) -> dict:
    """The one-run preset `dropdagger run` resolves: only the settings given, the rest default."""
    return {"figure": "run", "task": task, "task_kwargs": dict(task_kwargs), "dagger": dict(dagger),
            "novice": dict(novice), "expert": dict(expert), "runs": [{"rule": rule, **dict(rule_params)}]}


def setting_hash(setting: Mapping) -> str:
    """A short stable hash of a setting (SHA-256 of its JSON with sorted keys, 16 hex digits)."""
    return hashlib.sha256(json.dumps(setting, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class RunEntry:
    """One rule setting of a figure, fully resolved: its settings checked and built once
    (plain data and frozen config objects, sent to workers as they are)."""

    figure: str
    task: str
    task_kwargs: dict
    rule: str
    rule_params: dict
    """The rule's hyperparameters as names record them (`identity.name_form`)."""
    settings: DaggerConfig
    """The run's DAgger and novice settings, the one object the run is built with."""
    seed: int
    expert: dict = dataclasses.field(default_factory=dict)
    """The expert's settings (`experts.load` options), e.g. the Dubins expert's replan_distance."""

    @functools.cached_property
    def config(self) -> dict:
        """The settings as plain data, as names record them (`identity.name_form`)."""
        return name_form({"config": self.settings.to_dict()})["config"]

    def setting_identity(self) -> dict:
        """What the setting's seeds share, known before any expert is built."""
        ident = {"task": self.task, "task_kwargs": self.task_kwargs, "rule": self.rule,
                 "rule_params": self.rule_params, "config": self.config}
        if self.expert:
            ident["expert"] = self.expert
        return ident

    @functools.cached_property
    def run_hash(self) -> str:
        """The run's one hash, of its setting: it names the folder and the setting's table lines,
        and config.json records it (docs: Architecture)."""
        return setting_hash(self.setting_identity())

    def config_hash(self) -> str:
        """The hash's first 10 characters, as folder and table names carry it."""
        return self.run_hash[:10]

    def spec(self, expert: Expert, out: Path | None = None) -> RunSpec:
        """The run built (its rule, configs and `expert`), checkpointing under `out` if given."""
        from dropdagger.loop.dagger import RunSpec  # the loop (torch) only where a run is built

        return RunSpec(self.task, expert, make_rule(self.rule, **self.rule_params), self.settings, self.seed,
                       self.directory(out) if out is not None else None, label=self.setting(),
                       run_hash=self.run_hash)

    def dropout_label(self) -> float | str:
        """The novice's dropout rate, or "concrete" where it is learned."""
        return self.settings.novice.rate_label

    def setting(self) -> str:
        """The rule setting's readable name (rule, hyperparameters, dropout rate), usable in paths."""
        params = "_".join(f"{k}{v}" for k, v in sorted(self.rule_params.items()))
        d = self.dropout_label()
        return _path_name(f"{self.rule}{'_' + params if params else ''}_{'concrete' if d == 'concrete' else f'd{d}'}")

    def key(self) -> str:
        """The setting with its configuration's hash: what tells lines apart in tables."""
        return f"{self.setting()}-{self.config_hash()}"

    def directory(self, out: Path) -> Path:
        return Path(out) / "runs" / _path_name(self.task) / self.key() / f"seed{self.seed}"


def _path_name(name: str) -> str:
    """`name` with every character but letters, digits, '_', '.' and '-' made '-' (a folder name)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "-", name)


def valid_seed(seed: object) -> bool:
    """Whether `seed` can seed a run: an integer in [0, 2**63) (the loop derives every stream from it)."""
    return checks.is_integer(seed) and 0 <= seed < 2**63


def _table(preset: Mapping, section: str) -> dict:
    """A copy of a section (`check_preset` has checked that it is a table)."""
    return dict(preset.get(section, {}))


def shipped_figure(figure: str) -> dict:
    """The shipped preset that draws `figure`: the preset of that name, or the [[figures]] entry
    of a shipped preset file that names it (the gates' figures); {} where none does."""
    if figure in preset_names():
        return load_preset(figure)
    for name in preset_names():
        preset = load_preset(name)
        for entry in figures_of(preset) if "figures" in preset else ():
            if entry.get("figure") == figure:
                return entry
    return {}


def figures_of(preset: Mapping) -> list[dict]:
    """The figures a preset file holds: itself, or where it lists [[figures]] (one task each),
    each figure with the file's shared settings under its own: sections merged key by key, its
    [[runs]] after the shared ones, its own name, title and task.

    Raises:
      ValueError: for [[figures]] that is not a list of tables, or a figure that is not a valid preset.
    """
    if "figures" not in preset:
        return [dict(preset)]
    figures = preset["figures"]
    if not isinstance(figures, list) or not figures or not all(isinstance(f, Mapping) for f in figures):
        raise ValueError(f"figures must be a non-empty list of [[figures]] tables, got {figures!r}")
    shared = {k: v for k, v in preset.items() if k != "figures"}
    out = []
    for number, figure in enumerate(figures, start=1):
        merged = copy.deepcopy(shared)
        for key, value in figure.items():
            if key in SECTIONS and isinstance(value, Mapping) and isinstance(merged.get(key, {}), Mapping):
                merged[key] = {**merged.get(key, {}), **value}
            elif key == "runs" and isinstance(value, list):
                merged["runs"] = [*merged.get("runs", []), *copy.deepcopy(value)]
            else:
                merged[key] = copy.deepcopy(value)
        try:
            check_preset(merged)
        except ValueError as err:
            raise ValueError(f"[[figures]] entry {number}: {err}") from err
        out.append(merged)
    return out


def check_preset(preset: Mapping) -> None:
    """Refuses a preset with unknown keys or malformed values, naming them."""
    if not isinstance(preset, Mapping):
        raise ValueError(f"a preset must be a table, got {preset!r}")
    if "figures" in preset:
        figures_of(preset)
        return
    unknown = sorted(set(preset) - PLAIN - SECTIONS - {"runs", "quick_size"})
    if unknown:
        raise ValueError(f"unknown preset settings {unknown}; valid: {sorted(PLAIN | SECTIONS | {'runs'})}")
    for section in sorted(SECTIONS & set(preset)):
        if not isinstance(preset[section], Mapping):
            raise ValueError(f"[{section}] must be a table of settings, got {preset[section]!r}")
    figure = preset.get("figure", "custom")
    if not isinstance(figure, str) or not NAME.match(figure):
        raise ValueError(f"figure must be a plain name of at most 100 letters, digits, '_', '.', '-', got {figure!r}: "
                         "it names the figure's files under --out")
    if "task" not in preset:
        raise ValueError(f"preset {figure!r} names no task; give task = \"DOMAIN/TASK\" (e.g. \"dubins_room/exit\")")
    if not isinstance(preset["task"], str):
        raise ValueError(f"task must be a \"DOMAIN/TASK\" name, got {preset['task']!r}")
    panels = preset.get("panels", [])
    if not isinstance(panels, list) or not all(isinstance(p, str) for p in panels):
        raise ValueError(f"panels must be a list of panel names, got {panels!r}")
    unknown = [p for p in panels if p not in PANELS]
    if unknown:
        raise ValueError(f"panels: unknown panel names {unknown}; valid: {list(PANELS)}")
    runs = preset.get("runs", [])
    if not isinstance(runs, list) or not all(isinstance(r, Mapping) for r in runs):
        raise ValueError(f"runs must be a list of [[runs]] tables, got {runs!r}")
    if not runs:
        raise ValueError(f"preset {figure!r} lists no [[runs]]")
    for run in runs:
        if "rule" not in run:
            raise ValueError(f"every [[runs]] entry needs a rule; got {dict(run)}")


def resolve(preset: Mapping, seeds: Iterable[int], quick: bool = False) -> list[RunEntry]:
    """Expands a preset into validated runs (bad names or values raise before any work)."""
    from dropdagger.loop.environments import env_factory

    check_preset(preset)
    preset = sized(preset, quick)
    figure, task = preset.get("figure", "custom"), preset["task"]
    task_kwargs = _table(preset, "task_kwargs")
    env_factory(task, task_kwargs)  # refuses unknown tasks or bad task parameters now
    dagger, novice, expert = _table(preset, "dagger"), _table(preset, "novice"), _table(preset, "expert")
    novice_fields = {f.name for f in dataclasses.fields(NoviceConfig)}
    seeds = list(seeds)
    if not seeds:
        raise ValueError("give at least one seed")
    for seed in seeds:
        if not valid_seed(seed):
            raise ValueError(f"seeds must be integers in [0, 2**63), got {seed!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct, got {seeds}")
    entries = []
    for run in preset["runs"]:
        run = dict(run)
        rule = run.pop("rule")
        # Novice settings may differ per run (fig6's dropout rate, Concrete Dropout).
        nov = {**novice, **{k: run.pop(k) for k in list(run) if k in novice_fields}}
        params = make_rule(rule, **run).params()  # validates; unset hyperparameters take their defaults
        config = DaggerConfig.from_dict({**dagger, "novice": nov, "task_kwargs": task_kwargs})
        params = name_form({"rule": rule, "rule_params": params})["rule_params"]  # as names record them
        for seed in seeds:
            entries.append(RunEntry(figure, task, task_kwargs, rule, params, config, seed, expert))
    _refuse_repeats(figure, entries[::len(seeds)])
    return entries


def _refuse_repeats(figure: str, settings: Sequence[RunEntry]) -> None:
    """Refuses a preset whose [[runs]] entries resolve to one setting twice (its rows would
    be two copies of one line), naming the entries, before any work."""
    first: dict[str, int] = {}
    for number, entry in enumerate(settings, start=1):
        if entry.key() in first:
            raise ValueError(f"preset {figure!r}: [[runs]] entries {first[entry.key()]} and {number} are the same run "
                             f"({entry.key()}, the unset hyperparameters at their defaults); remove one")
        first[entry.key()] = number


__all__ = ["FIGURES", "PRESET_DIR", "QUICK", "RunEntry", "apply_overrides", "check_preset", "figures_of", "load_preset", "shipped_figure",
           "parse_assignments", "parse_value", "preset_names", "resolve", "setting_hash", "shrink", "single_run",
           "sized", "valid_seed"]

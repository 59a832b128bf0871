"""A results table's lines and their curves, and the paper's published curves, without
matplotlib: what the claim checks, the report, the single-seed statistics and the trade-off read
(`dropdagger.results.plotting` draws them)."""

from __future__ import annotations

import dataclasses
import json
import re
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dropdagger.util.tables import line_of

PAPER_CURVES = Path(__file__).resolve().parent.parent / "data" / "paper_curves.json"
NAMES = {
    "dropout_dagger": "DropoutDAgger",
    "vanilla_dagger": "VanillaDAgger",
    "safe_dagger_star": "SafeDAgger*",
    "behavior_cloning": "BehaviorCloning",
    "expert_labels_only": "ExpertLabelsOnly",
    "ensemble_dagger": "EnsembleDAgger",
    "safe_dagger": "SafeDAgger",
    "hg_dagger": "HG-DAgger",
    "lazy_dagger": "LazyDAgger",
    "thrifty_dagger": "ThriftyDAgger",
}

def paper_curves() -> dict:
    """The published curves, by figure and curve key (see scripts/extract_paper_curves.py)."""
    return json.loads(PAPER_CURVES.read_text())["figures"]


def _fmt(value: object) -> str:
    return f"{float(value):g}" if value not in ("", None) else ""


def rate_label(row: Mapping) -> str:
    """A row's dropout rate as labels show it: d (e.g. "0.05"), or "concrete" where learned."""
    return "concrete" if row["dropout"] == "concrete" else _fmt(row["dropout"])


def curve_key(row: Mapping, per_setting: bool = False) -> tuple[str, str, str]:
    """A line's (rule, label, key of the paper's curve): by rule, or by (tau, p, d) setting."""
    rule, tau, p = row["rule"], _fmt(row.get("tau")), _fmt(row.get("p"))
    d = rate_label(row)
    if per_setting and (tau or p):  # a rule without tau and p (BehaviorCloning, VanillaDAgger) keeps its name
        return rule, f"tau={tau}, p={p}, d={d}", f"{rule} tau={tau} p={p} d={d}"
    return rule, NAMES.get(rule, rule), rule


def by_setting(rows: Sequence[Mapping]) -> bool:
    """Whether lines are told apart by (tau, p, d) rather than by rule: where a rule appears
    with several settings, or in the paper's Figure 6."""
    settings: dict[str, set] = defaultdict(set)
    for row in rows:
        settings[row["rule"]].add((row.get("tau"), row.get("p"), row["dropout"]))
    return any(row.get("figure") == "fig6" for row in rows) or any(len(v) > 1 for v in settings.values())


def _knobs(row: Mapping) -> tuple[str, list[tuple[str, str]], dict]:
    """A line's rule by name, the (knob, value) pairs its setting's name gives
    (`presets.RunEntry.setting`) and the rule's defaults; no pairs for a rule not registered here."""
    from dropdagger.rules import rule_class

    rule = str(row["rule"])
    name = NAMES.get(rule, rule)
    setting = str(row.get("setting", "")).rpartition("-")[0]
    try:
        fields = {f.name: f.default for f in dataclasses.fields(rule_class(rule)) if not f.name.startswith("_")}
    except ValueError:
        return name, [], {}
    if not fields or not setting.startswith(rule):
        return name, [], fields
    knobs = "|".join(sorted(map(re.escape, fields), key=len, reverse=True))
    return name, re.findall(rf"_({knobs})(.+?)(?=_(?:{knobs})|_d[0-9.]+$|_concrete$|$)", setting[len(rule):]), fields


def short_label(row: Mapping, shown: frozenset[str] = frozenset()) -> str:
    """A line's rule by name with the knobs its setting sets away from the rule's defaults, and
    those in `shown` whatever their value, e.g. "HG-DAgger clearance=10.0 tau=1.0"."""
    name, pairs, fields = _knobs(row)
    return " ".join([name, *(f"{k}={v}" for k, v in pairs if str(fields[k]) != v or k in shown)])


def _varying(rows: Sequence[Mapping]) -> dict[str, frozenset[str]]:
    """Per rule, the knobs whose values differ between its lines (one row per line)."""
    values: dict[str, dict[str, set]] = defaultdict(lambda: defaultdict(set))
    for row in rows:
        for knob, value in _knobs(row)[1]:
            values[row["rule"]][knob].add(value)
    return {rule: frozenset(k for k, v in knobs.items() if len(v) > 1) for rule, knobs in values.items()}


def lines(rows: Sequence[Mapping]) -> dict[str, tuple[str, str, str]]:
    """line -> (rule, label, key of the paper's curve), labels made unique: lines that would
    share a label (settings that differ only in a hyperparameter the label does not show, or
    runs of two configurations) get what tells them apart appended (`_apart`)."""
    per_setting = by_setting(rows)
    first: dict[str, Mapping] = {}  # each line's first row: what names it
    for row in rows:
        first.setdefault(line_of(row), row)
    # Lines of several rules told apart by setting (every gate side by side): each named by its rule
    # and the knobs it sets, since "tau=1, p=, d=0.05" would not say whose line it is.
    settings: dict[str, set] = defaultdict(set)
    for row in first.values():
        settings[row["rule"]].add(str(row.get("setting", "")).rpartition("-")[0])
    mixed = (len({r["rule"] for r in first.values() if _fmt(r.get("tau")) or _fmt(r.get("p"))}) > 1
             and (per_setting or any(len(v) > 1 for v in settings.values())))
    varying = _varying(list(first.values())) if mixed else {}
    out: dict[str, tuple[str, str, str]] = {}
    for line, row in first.items():
        rule, label, key = curve_key(row, per_setting)
        out[line] = (rule, short_label(row, varying.get(rule, frozenset())) if mixed else label, key)
    sharing: dict[str, list[str]] = defaultdict(list)
    for line, (_, label, _) in out.items():
        sharing[label].append(line)
    return {line: (rule, label if len(sharing[label]) == 1 else f"{label} [{_apart(line, sharing[label])}]", key)
            for line, (rule, label, key) in out.items()}


def _apart(line: str, sharing: Sequence[str]) -> str:
    """What tells `line` from the others of its label: the configuration's hash where they share
    the setting (``<setting>-<hash>``: two configurations of one rule setting), else the whole line."""
    setting, dash, code = line.rpartition("-")
    if dash and setting and all(other.rpartition("-")[0] == setting for other in sharing):
        return f"config {code}"
    return line


def _metric(row: Mapping, metric: str) -> float | None:
    if metric == "dropout_rate":  # Concrete Dropout's learned rate, mean over layers
        rates = [float(v) for k, v in row.items() if k.startswith("dropout_rate_") and v not in ("", None)]
        return float(np.mean(rates)) if rates else None
    return float(row[metric])


def expert_ceiling(rows: Sequence[Mapping]) -> tuple[np.ndarray, np.ndarray] | None:
    """The expert's return per epoch, mean over seeds, where every line reaching an epoch of a
    seed measured it on the same starts (one value per seed and epoch: lines of several
    configurations in one folder share it); None where they differ or a row lacks it."""
    values: dict[tuple, set[float]] = defaultdict(set)
    for row in rows:
        if row.get("expert_return") in ("", None):
            return None
        values[(row["seed"], row["epoch"])].add(float(row["expert_return"]))
    if any(len(v) > 1 for v in values.values()):
        return None
    by_epoch: dict[float, list[float]] = defaultdict(list)
    for (_, epoch), value in values.items():
        by_epoch[float(epoch)].append(value.pop())
    epochs = np.array(sorted(by_epoch))
    return epochs, np.array([np.mean(by_epoch[e]) for e in epochs])


def aggregate(rows: Sequence[Mapping], metric: str) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """line -> (epochs, mean over seeds, std over seeds, number of seeds)."""
    by_line: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        value = _metric(row, metric)
        if value is not None:
            by_line[line_of(row)][float(row["epoch"])].append(value)
    out = {}
    for line, per_epoch in by_line.items():
        epochs = np.array(sorted(per_epoch))
        values = [per_epoch[e] for e in epochs]
        counts = {len(v) for v in values}
        if len(counts) > 1:
            short = [int(e) for e, v in zip(epochs, values) if len(v) < max(counts)]
            raise ValueError(f"line {line}: epochs {short} have fewer seeds than the others ({metric}); a row is "
                             "missing from the table (an unfinished or damaged run), so its means would mix seeds")
        out[line] = (epochs, np.array([np.mean(v) for v in values]), np.array([np.std(v) for v in values]),
                     min(len(v) for v in values))
    return out

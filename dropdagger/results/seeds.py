"""Single seeds against the paper's single run.

The paper shows one run per curve, while the report and the claim checks compare means over
seeds. This module asks how typical that one run is of our single runs: for every published
point (figure, line, panel, epoch) its percentile among our seeds' values there, and for every
claim check (`dropdagger.results.claims`) the share of seeds on whose curves alone it holds.

`dropdagger report DIR --per-seed` prints both as Markdown; `dropdagger.results.fans` draws the seeds.
Lines are keyed as the claim checks key them (by rule; Figure 6 by its tau/p/d setting), so a
line's seeds meet the published curve of the same key.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Mapping, Sequence

import numpy as np

from dropdagger.results import claims
from dropdagger.results.curves import by_setting, curve_key, paper_curves

METRICS = ("safety", "learning")
"""The panels with published curves: safety (combined system) and learning (novice alone)."""


@dataclasses.dataclass(frozen=True)
class Fan:
    """One line's single seeds: `values[metric]` has one row per seed, one column per epoch."""

    figure: str
    key: str
    rule: str
    label: str
    seeds: tuple[int, ...]
    epochs: tuple[int, ...]
    values: Mapping[str, np.ndarray]


@dataclasses.dataclass(frozen=True)
class Point:
    """Where one published value falls among our seeds' values at the same epoch."""

    figure: str
    label: str
    metric: str
    epoch: int
    published: float
    percentile: float
    seeds: int


@dataclasses.dataclass(frozen=True)
class Share:
    """On how many single seeds one claim check holds (`evaluated`: seeds it could be read on)."""

    figure: str
    id: str
    held: int
    evaluated: int

    @property
    def share(self) -> float | None:
        return self.held / self.evaluated if self.evaluated else None


def _per_setting(figure: str, fig_rows: Sequence[Mapping]) -> bool:
    """The paper's figures as the claim checks read them; other figures as the plots do."""
    return figure == "fig6" if figure in paper_curves() else by_setting(fig_rows)


def _cells(rows: Sequence[Mapping]) -> dict[tuple[str, str], dict]:
    """(figure, key) -> {"rule", "label", "cells": seed -> epoch -> row}; a repeated cell is an error."""
    out: dict[tuple[str, str], dict] = {}
    settings = {f: _per_setting(f, [r for r in rows if r["figure"] == f]) for f in {r["figure"] for r in rows}}
    for row in rows:
        rule, label, key = curve_key(row, settings[row["figure"]])
        line = out.setdefault((row["figure"], key), {"rule": rule, "label": label, "cells": defaultdict(dict)})
        seed, epoch = int(row["seed"]), int(row["epoch"])
        if epoch in line["cells"][seed]:
            raise ValueError(f"{row['figure']}, line {label!r}: seed {seed} has two rows at epoch {epoch} (two "
                             "configurations of one line, or a table written twice); keep one per seed and epoch")
        line["cells"][seed][epoch] = row
    return out


def fans(rows: Sequence[Mapping]) -> dict[str, dict[str, Fan]]:
    """figure -> line key -> its single seeds' curves, in the table's order of lines.

    Raises:
      ValueError: where a line's seeds have different epochs (an unfinished or damaged run)
        or a seed has two rows at one epoch.
    """
    out: dict[str, dict[str, Fan]] = defaultdict(dict)
    for (figure, key), line in _cells(rows).items():
        seeds = sorted(line["cells"])
        epochs = {seed: tuple(sorted(line["cells"][seed])) for seed in seeds}
        if len(set(epochs.values())) > 1:
            counts = {seed: len(e) for seed, e in epochs.items()}
            raise ValueError(f"{figure}, line {line['label']!r}: its seeds have different epochs (epochs per seed: "
                             f"{counts}); a run is unfinished or a row is missing")
        common = epochs[seeds[0]]
        values = {m: np.array([[float(line["cells"][s][e][f"{m}_return"]) for e in common] for s in seeds])
                  for m in METRICS}
        out[figure][key] = Fan(figure, key, line["rule"], line["label"], tuple(seeds), common, values)
    return dict(out)


def percentile(value: float, samples: Sequence[float]) -> float:
    """Where `value` falls among `samples`, in percent: 0 below all, 100 above all, a tie counting
    half (so a published value equal to every seed's, e.g. a safety of 1.0, sits at 50)."""
    samples = np.asarray(samples, dtype=float)
    if samples.size < 2:
        raise ValueError(f"percentiles need at least 2 seeds, got {samples.size}")
    return float(100.0 * (np.sum(samples < value) + 0.5 * np.sum(samples == value)) / samples.size)


def published_points(rows: Sequence[Mapping]) -> list[Point]:
    """Every published point that the table has seeds for, with its percentile among them.

    Raises:
      ValueError: where a line with a published curve has fewer than 2 seeds (named).
    """
    published = paper_curves()
    points = []
    for figure, lines in fans(rows).items():
        for key, fan in lines.items():
            curves = published.get(figure, {}).get(key, {})
            if curves and len(fan.seeds) < 2:
                raise ValueError(f"percentiles need at least 2 seeds: {figure}, line {fan.label!r} has "
                                 f"{len(fan.seeds)} (seed {fan.seeds[0]})")
            for metric in METRICS:
                curve = curves.get(metric, [])
                for column, epoch in enumerate(fan.epochs):
                    if epoch < len(curve):
                        values = fan.values[metric][:, column]
                        points.append(Point(figure, fan.label, metric, epoch, float(curve[epoch]),
                                            percentile(curve[epoch], values), len(fan.seeds)))
    return points


def claim_shares(rows: Sequence[Mapping]) -> dict[tuple[str, str], Share]:
    """(figure, check id) -> on how many seeds the check holds, each seed's curves read alone
    (as the paper's evidence is one run). A seed's lines share its start states and novice
    seeds, so one seed's curves are one draw of the whole figure."""
    held: dict[tuple[str, str], list[bool]] = defaultdict(list)
    for seed in sorted({int(r["seed"]) for r in rows}):
        for check in claims.evaluate(claims.means_of([r for r in rows if int(r["seed"]) == seed])):
            if check.holds is not None:
                held[(check.figure, check.id)].append(check.holds)
    return {k: Share(k[0], k[1], sum(v), len(v)) for k, v in held.items()}


PANELS = {"safety": "safety (combined system)", "learning": "learning (novice alone)"}


def _percentile_table(figure: str, metric: str, points: Sequence[Point]) -> list[str]:
    """One figure and panel: a row per line, a column per epoch, and how many points fall
    outside all seeds beside how many would if the published run were one more seed like ours."""
    epochs = sorted({p.epoch for p in points})
    by_line: dict[str, dict[int, Point]] = defaultdict(dict)
    for p in points:
        by_line[p.label][p.epoch] = p
    out = [f"#### {figure}, {PANELS[metric]}\n",
           "| line | seeds | " + " | ".join(f"epoch {e}" for e in epochs) + " | outside all seeds |",
           "|---|---|" + "---|" * (len(epochs) + 1)]
    for label, per_epoch in by_line.items():
        cells = [f"{per_epoch[e].percentile:.0f}" if e in per_epoch else "-" for e in epochs]
        outside = sum(p.percentile in (0.0, 100.0) for p in per_epoch.values())
        seeds = "/".join(str(n) for n in sorted({p.seeds for p in per_epoch.values()}))
        out.append(f"| {label} | {seeds} | " + " | ".join(cells) + f" | {outside} of {len(per_epoch)} |")
    outside = sum(p.percentile in (0.0, 100.0) for p in points)
    expected = sum(2 / (p.seeds + 1) for p in points)
    out.append(f"\n{outside} of {len(points)} published points lie outside all of our seeds; were the published "
               f"run one more seed like ours, about {expected:.1f} would (chance 2 / (seeds + 1) per point).\n")
    return out


def percentiles_markdown(points: Sequence[Point]) -> str:
    """The published points' percentiles among our seeds, a table per figure and panel."""
    groups: dict[tuple[str, str], list[Point]] = defaultdict(list)
    for p in points:
        groups[(p.figure, p.metric)].append(p)
    parts = ["Percentile of each published point among our single seeds at the same epoch: 0 = below every "
             "seed, 100 = above every seed, 50 = in the middle (a tie counts half).\n"]
    for figure, metric in sorted(groups, key=lambda g: (g[0], METRICS.index(g[1]))):
        parts += _percentile_table(figure, metric, groups[(figure, metric)])
    return "\n".join(parts)


def _share_cell(share: Share | None) -> str:
    return "-" if share is None else f"{share.held} of {share.evaluated} ({share.share:.2f})"


def _add_column(table: str, header: str, cells: Sequence[str]) -> str:
    """`table` (Markdown, a header, a rule, then one row per cell) with one more column."""
    lines = table.split("\n")
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = range(start + 2, start + 2 + len(cells))
    if len(lines) < rows.stop or not all(lines[i].startswith("|") for i in rows):
        raise RuntimeError(f"the claims table has not one row per check ({len(cells)} checks):\n{table}")
    lines[start] += f" {header} |"
    lines[start + 1] += "---|"
    for i, cell in zip(rows, cells):
        lines[i] += f" {cell} |"
    return "\n".join(lines)


def claims_markdown(rows: Sequence[Mapping]) -> str:
    """The claims table of `dropdagger report --claims` with a column more: on how many single
    seeds each check holds (empty where the rows hold none of the paper's figures)."""
    checks = claims.evaluate(claims.means_of(rows))
    if not checks:
        return ""
    shares = claim_shares(rows)
    table = claims.markdown(checks, claims.evaluate(claims.published_means()))
    table = _add_column(table, "single seeds holding", [_share_cell(shares.get((c.figure, c.id))) for c in checks])
    split = [f"{c.figure} {c.id}" for c in checks
             if c.holds is not None and (s := shares.get((c.figure, c.id))) and (s.share > 0.5) != c.holds]
    verdict = ("On every check the verdict on the mean is that of more than half the single seeds."
               if not split else "Checks whose verdict on the mean is not that of more than half the single seeds: "
               + ", ".join(split) + ".")
    return ("Each claim checked on the mean over seeds (holds), on the paper's published curves, and on each "
            "seed's curves alone (single seeds holding: the paper's evidence is one run).\n\n" + table
            + f"\n{verdict}")


def markdown(rows: Sequence[Mapping], claims_only: bool = False) -> str:
    """`dropdagger report --per-seed`: the published points' percentiles among our seeds and the
    claims' shares of seeds (with `claims_only`, the claims table alone).

    Raises:
      ValueError: for an empty table, or a line with a published curve and fewer than 2 seeds.
    """
    if not rows:
        raise ValueError("the results table holds no rows")
    checked = claims_markdown(rows) or "none of the paper's figures in the table"
    if claims_only:
        return checked
    points = published_points(rows)
    text = percentiles_markdown(points) if points else "No line of the table has a published curve."
    return "\n".join(["### Published points among our single seeds\n", text,
                      "### The paper's claims on single seeds\n", checked, ""])

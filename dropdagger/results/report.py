"""Numbers behind the reproduction report: per figure and setting, measured beside published.

`dropdagger report DIR` prints Markdown tables from ``DIR/results.csv``: for every line of
every figure, the mean over seeds (and its spread) of the safety return averaged over DAgger
epochs, the worst epoch's safety, the learning return averaged over epochs (the area under
the learning curve, divided by the number of epochs) and at the last epoch, the novice's
share of actions, and the same quantities of the paper's published curve where it has one.
Where a figure runs DropoutDAgger over a tau/p grid at several dropout rates, a second table
says how much the grid moves the results at each rate (the sensitivity Concrete Dropout is
meant to remove), and where rates are learned, a third gives them per DAgger epoch. Last, the
paper's claims that the table's figures allow, checked (`dropdagger.results.claims`).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dropdagger.results import claims
from dropdagger.results.curves import line_of, lines, paper_curves, rate_label
from dropdagger.util.tables import check_results, read_results


def summarise(rows: Sequence[Mapping]) -> dict[str, list[dict]]:
    """figure -> one summary dict per line (rule setting), in the figure's legend order."""
    out: dict[str, list[dict]] = {}
    published = paper_curves()
    for figure in sorted({r["figure"] for r in rows}):
        fig_rows = [r for r in rows if r["figure"] == figure]
        info = lines(fig_rows)
        by_line: dict[str, dict[float, list[Mapping]]] = defaultdict(lambda: defaultdict(list))
        for row in fig_rows:
            by_line[line_of(row)][row["seed"]].append(row)
        summaries = []
        for line, seeds in by_line.items():
            _, label, key = info[line]
            epochs = {len(seed_rows) for seed_rows in seeds.values()}
            if len(epochs) > 1:
                raise ValueError(f"{figure}, line {line}: its seeds have {sorted(epochs)} epochs; a row is missing "
                                 "from the table (an unfinished or damaged run), so its means would mix epochs")
            per_seed = []
            for seed_rows in seeds.values():
                seed_rows = sorted(seed_rows, key=lambda r: r["epoch"])
                safety = np.array([float(r["safety_return"]) for r in seed_rows])
                learning = np.array([float(r["learning_return"]) for r in seed_rows])
                share = np.array([float(r["novice_fraction"]) for r in seed_rows])
                crashes = sum(float(r.get("crashes") or 0) for r in seed_rows)
                per_seed.append((safety.mean(), safety.min(), learning.mean(), learning[-1], share.mean(), crashes,
                                 len(seed_rows), *burden_of(seed_rows)))
            stats = np.array(per_seed)
            paper = published.get(figure, {}).get(key, {})
            gaps = {}
            for metric in ("safety", "learning"):
                by_epoch = defaultdict(list)
                for seed_rows in seeds.values():
                    for r in seed_rows:
                        by_epoch[int(r["epoch"])].append(float(r[f"{metric}_return"]))
                curve = paper.get(metric, [])
                common = [e for e in by_epoch if e < len(curve)]
                gaps[metric] = float(np.mean([abs(np.mean(by_epoch[e]) - curve[e]) for e in common])) if common else None
            summaries.append({
                "line": label,
                "seeds": len(per_seed),
                "epochs": int(stats[:, 6].min()),
                "safety_mean": stats[:, 0].mean(), "safety_mean_sd": stats[:, 0].std(),
                "safety_worst": stats[:, 1].mean(),
                "learning_mean": stats[:, 2].mean(), "learning_mean_sd": stats[:, 2].std(),
                "learning_last": stats[:, 3].mean(), "learning_last_sd": stats[:, 3].std(),
                "novice_share": stats[:, 4].mean(),
                "crashes": stats[:, 5].mean(),
                **{name: (stats[:, 7 + i].mean(), stats[:, 7 + i].std()) if np.isfinite(stats[:, 7 + i]).all() else None
                   for i, name in enumerate(BURDEN)},
                "paper_safety_mean": float(np.mean(paper["safety"])) if "safety" in paper else None,
                "paper_safety_worst": float(np.min(paper["safety"])) if "safety" in paper else None,
                "paper_learning_mean": float(np.mean(paper["learning"])) if "learning" in paper else None,
                "paper_learning_last": float(paper["learning"][-1]) if "learning" in paper else None,
                "gap_safety": gaps["safety"], "gap_learning": gaps["learning"],
            })
        out[figure] = summaries
    return out


BURDEN = ("expert_share", "interventions", "intervention_length")
"""The expert's burden, as runs record it from the gates on (tables written before lack it)."""


def burden_of(rows: Sequence[Mapping]) -> tuple[float, ...]:
    """A seed's burden over its epochs: the expert's share and interventions per episode, means
    over epochs; an intervention's length, mean over its interventions (epochs weighted by their
    count; 0 where there were none); NaN where its rows do not record it."""
    if not all(r.get(name, "") != "" for r in rows for name in BURDEN):
        return (float("nan"),) * len(BURDEN)
    share, count, length = (np.array([float(r[name]) for r in rows]) for name in BURDEN)
    return float(share.mean()), float(count.mean()), float((count * length).sum() / count.sum()) if count.sum() else 0.0


def sensitivity(rows: Sequence[Mapping]) -> dict[str, list[dict]]:
    """figure -> per dropout rate, the spread across DropoutDAgger's (tau, p) settings of the
    per-setting means (over seeds) of learning, safety and the novice's share."""
    out = {}
    for figure in sorted({r["figure"] for r in rows}):
        per: dict[str, dict[tuple, dict[str, list[float]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
        for r in rows:
            if r["figure"] == figure and r["rule"] == "dropout_dagger":
                cell = per[rate_label(r)][(r["tau"], r["p"])]
                cell["learning"].append(float(r["learning_return"]))
                cell["safety"].append(float(r["safety_return"]))
                cell["share"].append(float(r["novice_fraction"]))
        if len(per) < 2 or any(len(settings) < 2 for settings in per.values()):
            continue
        lines = []
        for rate in sorted(per, key=lambda d: (d == "concrete", d)):
            means = {m: np.array([np.mean(c[m]) for c in per[rate].values()]) for m in ("learning", "safety", "share")}
            lines.append({"dropout": rate, "settings": len(per[rate]),
                          **{f"{m}_{f.__name__}": float(f(v)) for m, v in means.items() for f in (np.min, np.max)},
                          "learning_sd": float(means["learning"].std())})
        out[figure] = lines
    return out


def learned_rates(rows: Sequence[Mapping]) -> dict[str, dict[int, dict[int, float]]]:
    """figure -> layer -> epoch -> mean learned dropout rate over Concrete Dropout runs and seeds."""
    acc: dict[str, dict[int, dict[int, list[float]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        if r["dropout"] != "concrete":
            continue
        for key, value in r.items():
            if key.startswith("dropout_rate_") and value not in ("", None):
                acc[r["figure"]][int(key.rsplit("_", 1)[1])][int(r["epoch"])].append(float(value))
    return {f: {layer: {e: float(np.mean(v)) for e, v in sorted(eps.items())} for layer, eps in sorted(layers.items())}
            for f, layers in acc.items()}


def _cell(value: float | None, sd: float | None = None, digits: int = 2) -> str:
    if value is None:
        return "-"
    text = f"{value:.{digits}f}"
    return f"{text} ± {sd:.{digits}f}" if sd is not None and sd > 0 else text


def _grid_table(figure: str, grid: Sequence[Mapping], digits: int) -> list[str]:
    """The tau/p sensitivity table's lines, per dropout rate."""
    parts = [f"Sensitivity to tau and p ({figure}): per dropout rate, the range over the tau/p settings "
             "of each setting's mean over epochs and seeds.\n",
             "| dropout | settings | learning: min - max | learning: sd over settings | "
             "safety: min - max | novice's share: min - max |", "|---|---|---|---|---|---|"]
    for g in grid:
        parts.append(f"| {g['dropout']} | {g['settings']} | {g['learning_min']:.{digits}f} - "
                     f"{g['learning_max']:.{digits}f} | {g['learning_sd']:.{digits}f} | "
                     f"{g['safety_min']:.{digits}f} - {g['safety_max']:.{digits}f} | "
                     f"{g['share_min']:.2f} - {g['share_max']:.2f} |")
    return parts + [""]


def _rates_table(figure: str, rates: Mapping[str, Mapping[int, float]]) -> list[str]:
    """The learned dropout rates' table lines, a row per layer and a column per epoch."""
    epochs = sorted({e for per_epoch in rates.values() for e in per_epoch})
    parts = [f"Learned dropout rates ({figure}): mean over Concrete Dropout runs and seeds, "
             "layer 0 being the input layer.\n",
             "| layer | " + " | ".join(f"epoch {e}" for e in epochs) + " |", "|---|" + "---|" * len(epochs)]
    for layer, per_epoch in rates.items():
        parts.append(f"| {layer} | " + " | ".join(f"{per_epoch[e]:.3f}" if e in per_epoch else "-"
                                                for e in epochs) + " |")
    return parts + [""]


def markdown(results: str | Path | Sequence[Mapping]) -> str:
    """The report's tables as Markdown, from a results table (a path, or its rows)."""
    rows = read_results(Path(results)) if isinstance(results, (str, Path)) else check_results(results)
    if not rows:
        raise ValueError("the results table holds no rows")
    summaries = summarise(rows)
    grids, all_rates = sensitivity(rows), learned_rates(rows)
    parts = []
    for figure, lines in summaries.items():
        scale = max(abs(s["safety_mean"]) for s in lines)
        digits = 0 if scale > 20 else 2
        burden = all(s["expert_share"] is not None for s in lines)
        parts.append(f"### {figure}\n")
        parts.append("| line | safety, mean over epochs | worst epoch | paper (mean / worst) | learning, mean over "
                     "epochs | last epoch | paper (mean / last) | novice's share | crashes per run |"
                     + (" expert's share | interventions per episode | intervention length (steps) |" if burden else ""))
        parts.append("|---|---|---|---|---|---|---|---|---|" + "---|" * (3 * burden))
        for s in lines:
            paper_safety = ("-" if s["paper_safety_mean"] is None else
                            f"{_cell(s['paper_safety_mean'], digits=digits)} / {_cell(s['paper_safety_worst'], digits=digits)}")
            paper_learning = ("-" if s["paper_learning_mean"] is None else
                              f"{_cell(s['paper_learning_mean'], digits=digits)} / {_cell(s['paper_learning_last'], digits=digits)}")
            parts.append(
                f"| {s['line']} | {_cell(s['safety_mean'], s['safety_mean_sd'], digits)} | "
                f"{_cell(s['safety_worst'], digits=digits)} | {paper_safety} | "
                f"{_cell(s['learning_mean'], s['learning_mean_sd'], digits)} | "
                f"{_cell(s['learning_last'], s['learning_last_sd'], digits)} | {paper_learning} | "
                f"{s['novice_share']:.2f} | {s['crashes']:.1f} |"
                + ("".join(f" {_cell(*s[name])} |" for name in BURDEN) if burden else "")
            )
        seeds = sorted({s["seeds"] for s in lines})
        epochs = sorted({s["epochs"] for s in lines})
        parts.append(f"\n{'/'.join(map(str, seeds))} seed{'s' if seeds != [1] else ''}, "
                     f"{'/'.join(map(str, epochs))} DAgger epochs; ± is the standard deviation over seeds.")
        gap = {m: [s[f"gap_{m}"] for s in lines if s[f"gap_{m}"] is not None] for m in ("safety", "learning")}
        if gap["safety"] or gap["learning"]:
            parts.append("Distance to the published curves, |measured mean - published| averaged over lines and "
                         "epochs: " + ", ".join(f"{m} {np.mean(v):.{digits}f}" for m, v in gap.items() if v) + ".")
        parts.append("")
        if figure in grids:
            parts += _grid_table(figure, grids[figure], digits)
        if all_rates.get(figure):
            parts += _rates_table(figure, all_rates[figure])
    checked = checks_markdown(rows)
    if checked:
        parts += ["### The paper's claims\n", checked, ""]
    return "\n".join(parts)


def checks_markdown(rows: Sequence[Mapping]) -> str:
    """The paper's claims that the rows' figures allow, checked beside the published curves
    (empty where the rows hold none of the paper's figures)."""
    checks = claims.evaluate(claims.means_of(rows))
    if not checks:
        return ""
    return ("Each claim as a check with the margins of the specification (ties do not count), on the measured "
            "curves and on the paper's own published ones.\n\n"
            + claims.markdown(checks, claims.evaluate(claims.published_means())))

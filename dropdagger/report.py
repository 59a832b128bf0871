"""Numbers behind the reproduction report: per figure and setting, measured beside published.

`dropdagger report DIR` prints Markdown tables from ``DIR/results.csv``: for every line of
every figure, the mean over seeds (and its spread) of the safety return averaged over DAgger
epochs, the worst epoch's safety, the learning return averaged over epochs (the area under
the learning curve, divided by the number of epochs) and at the last epoch, the novice's
share of actions, and the same quantities of the paper's published curve where it has one.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dropdagger.experiments import read_table
from dropdagger.plotting import by_setting, curve_key, paper_curves


def summarise(rows: Sequence[Mapping]) -> dict[str, list[dict]]:
    """figure -> one summary dict per line (rule setting), in the figure's legend order."""
    out: dict[str, list[dict]] = {}
    published = paper_curves()
    for figure in sorted({r["figure"] for r in rows}):
        fig_rows = [r for r in rows if r["figure"] == figure]
        setting_lines = by_setting(fig_rows)
        lines: dict[str, dict[float, list[Mapping]]] = defaultdict(lambda: defaultdict(list))
        keys = {}
        for row in fig_rows:
            _, label, key = curve_key(row, setting_lines)
            lines[label][row["seed"]].append(row)
            keys[label] = key
        summaries = []
        for label, seeds in lines.items():
            per_seed = []
            for seed_rows in seeds.values():
                seed_rows = sorted(seed_rows, key=lambda r: r["epoch"])
                safety = np.array([float(r["safety_return"]) for r in seed_rows])
                learning = np.array([float(r["learning_return"]) for r in seed_rows])
                share = np.array([float(r["novice_fraction"]) for r in seed_rows])
                crashes = sum(float(r["crashes"]) for r in seed_rows)
                per_seed.append((safety.mean(), safety.min(), learning.mean(), learning[-1], share.mean(), crashes,
                                 len(seed_rows)))
            stats = np.array(per_seed)
            paper = published.get(figure, {}).get(keys[label], {})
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
                "paper_safety_mean": float(np.mean(paper["safety"])) if "safety" in paper else None,
                "paper_safety_worst": float(np.min(paper["safety"])) if "safety" in paper else None,
                "paper_learning_mean": float(np.mean(paper["learning"])) if "learning" in paper else None,
                "paper_learning_last": float(paper["learning"][-1]) if "learning" in paper else None,
            })
        out[figure] = summaries
    return out


def _cell(value: float | None, sd: float | None = None, digits: int = 2) -> str:
    if value is None:
        return "-"
    text = f"{value:.{digits}f}"
    return f"{text} ± {sd:.{digits}f}" if sd is not None and sd > 0 else text


def markdown(table: str | Path) -> str:
    """The report's tables as Markdown."""
    summaries = summarise(read_table(Path(table)))
    parts = []
    for figure, lines in summaries.items():
        scale = max(abs(s["safety_mean"]) for s in lines)
        digits = 0 if scale > 20 else 2
        parts.append(f"### {figure}\n")
        parts.append("| line | safety, mean over epochs | worst epoch | paper (mean / worst) | learning, mean over "
                     "epochs | last epoch | paper (mean / last) | novice's share | crashes per run |")
        parts.append("|---|---|---|---|---|---|---|---|---|")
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
            )
        seeds = sorted({s["seeds"] for s in lines})
        epochs = sorted({s["epochs"] for s in lines})
        parts.append(f"\n{'/'.join(map(str, seeds))} seeds, {'/'.join(map(str, epochs))} DAgger epochs; "
                     "± is the standard deviation over seeds.\n")
    return "\n".join(parts)

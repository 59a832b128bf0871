"""Every gate on one picture per task: safety against learning, with what each costs the expert.

`plot_burden(rows, out)` draws, per figure of a results table that records the expert's burden,
one marker per line (rule setting) at its safety and learning (means over epochs, then seeds,
as `dropdagger report` gives them), with the seeds' spread as error bars, the marker's area
growing with the expert's share of the steps; a second panel puts the same lines' expert share
against their interventions per episode. `dropdagger plot DIR --burden` draws them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from dropdagger.util.files import atomic_savefig
from dropdagger.results.report import summarise


def plot_burden(rows: Sequence[Mapping], out: str | Path) -> list[Path]:
    """Writes FIGURE_burden.png (and .pdf) for every figure whose rows record the burden; returns the PNGs.

    Raises:
      ValueError: where no figure of the rows records the expert's burden (tables written
        before the columns existed).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from dropdagger.results.plotting import finish_page, page_axes

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for figure, lines in summarise(rows).items():
        if any(line["expert_share"] is None for line in lines):
            continue
        fig, (left, right), _ = page_axes(2)
        colors, handles = plt.get_cmap("tab20").colors, []
        for i, line in enumerate(lines):
            color, share = colors[i % len(colors)], line["expert_share"][0]
            left.errorbar(line["safety_mean"], line["learning_mean"], xerr=line["safety_mean_sd"],
                          yerr=line["learning_mean_sd"], fmt="none", ecolor=color, alpha=0.5)
            left.scatter(line["safety_mean"], line["learning_mean"], s=30 + 400 * share, color=color,
                         edgecolor="black", zorder=3)
            handles.append(Line2D([], [], marker="o", linestyle="", color=color, markeredgecolor="black",
                                  markersize=8, label=line["line"]))
            right.errorbar(line["interventions"][0], share, xerr=line["interventions"][1],
                           yerr=line["expert_share"][1], fmt="o", color=color)
        left.set(title="Safety against learning", xlabel="safety: combined system's return",
                 ylabel="learning: novice alone's return")
        right.set(title="The expert's burden", xlabel="interventions per episode",
                  ylabel="the expert's share of the steps", ylim=(-0.03, 1.03))
        seeds = "/".join(map(str, sorted({line["seeds"] for line in lines})))
        finish_page(fig, [left, right], None, handles, [h.get_label() for h in handles],
                    f"{figure}: every gate, and what it costs the expert",
                    f"Left: a marker's area grows with the expert's share of the steps. Means over epochs, then "
                    f"over {seeds} seed(s); bars: the standard deviation over seeds.")
        path = out / f"{figure}_burden.png"
        atomic_savefig(fig, path, dpi=120)
        atomic_savefig(fig, path.with_suffix(".pdf"))
        plt.close(fig)
        written.append(path)
    if not written:
        raise ValueError("no figure of the table records the expert's burden (expert_share, interventions, "
                         "intervention_length): tables written before those columns have none to draw")
    return written

"""Fan figures: each line's single seeds drawn faintly, their 10-90% band, and the paper's one
published run on top, so a reader sees whether the published run looks like one of ours.

`dropdagger plot DIR --fans` writes ``FIG_fans.png`` per figure; the numbers behind the
picture are `dropdagger report DIR --per-seed` (`dropdagger.results.seeds`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from dropdagger.util.files import atomic_savefig
from dropdagger.results.plotting import DEFAULT_PANELS, PANEL_TITLES, figure_title, finish_page, page_axes, paper_curves
from dropdagger.results.styles import line_styles
from dropdagger.results.seeds import METRICS, Fan, fans

BAND = (10, 90)
"""The band's percentiles over seeds at each epoch."""


def _draw_line(ax: plt.Axes, fan: Fan, metric: str, style: Mapping, published: Sequence[float] | None,
               figure_published: bool = True) -> None:
    """One line on one panel: its seeds thin and faint, the band, the published run bold (a line
    without one says so where the figure has others)."""
    epochs = np.asarray(fan.epochs)
    values = fan.values[metric]
    for seed_curve in values:
        ax.plot(epochs, seed_curve, color=style["color"], lw=0.7, alpha=0.35, zorder=1)
    if len(values) > 1:
        low, high = np.percentile(values, BAND, axis=0)
        ax.fill_between(epochs, low, high, color=style["color"], alpha=0.15, lw=0, zorder=0)
    if published:
        shown = list(published)[: int(epochs.max()) + 1]
        ax.plot(range(len(shown)), shown, color=style["color"], linestyle=style["linestyle"], lw=2.0,
                marker=style["marker"], ms=4, mec="black", mew=0.5, zorder=4, label=fan.label)
    else:
        label = f"{fan.label} (no published run)" if figure_published else fan.label
        ax.plot([], [], color=style["color"], lw=2.0, marker=style["marker"], label=label)


def _legend(ax: plt.Axes, published: bool) -> tuple[list, list[str]]:
    """The lines, then what faint, band and (where the figure has published runs) bold mean."""
    handles, labels = ax.get_legend_handles_labels()
    handles += [plt.Line2D([], [], color="grey", lw=0.7, alpha=0.6),
                plt.Rectangle((0, 0), 1, 1, color="grey", alpha=0.25, lw=0)]
    labels += ["one of our seeds (faint)", f"{BAND[0]}-{BAND[1]}% of our seeds (band)"]
    if published:
        handles.append(plt.Line2D([], [], color="grey", lw=2.0, marker="o", mec="black", mew=0.5))
        labels.append("published run (bold)")
    return handles, labels


def fan_figure(rows: Sequence[Mapping], figure: str, title: str = "") -> plt.Figure:
    """One figure's safety and learning panels (those its published curves have) as fans, in
    the colours and markers of the figure's curves (`styles.line_styles`)."""
    lines = fans(rows)[figure]
    panels = [p for p in DEFAULT_PANELS.get(figure, METRICS) if p in METRICS]
    published = paper_curves().get(figure, {})
    curves, info, by_line = line_styles(rows)
    styles: dict[str, dict] = {}  # by the fans' key (the paper's curve's), as the curve panels draw its line
    for line in curves:
        styles.setdefault(info[line][2], by_line[line])
    order = [key for key in styles if key in lines]
    fig, axes, spare = page_axes(len(panels))
    for ax, panel in zip(axes, panels):
        for key in order:
            _draw_line(ax, lines[key], panel, styles[key], published.get(key, {}).get(panel), bool(published))
        heading, ylabel = PANEL_TITLES[panel]
        ax.set(title=heading, xlabel="DAgger epoch", ylabel=ylabel)
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    handles, labels = _legend(axes[0], bool(published))
    seeds = max(len(fan.seeds) for fan in lines.values())
    finish_page(fig, axes, spare, handles, labels, f"{figure_title(figure, title)}: {seeds} single seed"
                f"{'s' if seeds != 1 else ''}" + (" and the published run" if published else ""))
    return fig


def plot_fans(rows: Sequence[Mapping], out: str | Path) -> list[Path]:
    """Writes ``out/FIG_fans.png`` for every figure of the rows; returns the paths."""
    from dropdagger.presets import shipped_figure

    if not rows:
        raise ValueError("the results table holds no rows")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for figure in sorted({r["figure"] for r in rows}):
        title = shipped_figure(figure).get("title", "")
        fig = fan_figure([r for r in rows if r["figure"] == figure], figure, title)
        atomic_savefig(fig, out / f"{figure}_fans.png", dpi=130)
        plt.close(fig)
        written.append(out / f"{figure}_fans.png")
    return written

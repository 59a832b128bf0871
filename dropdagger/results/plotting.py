"""Figures in the paper's layout from a results table, with the published curves beside them.

Each figure has a safety panel (combined system) and a learning panel (novice alone) against
the DAgger epoch, one line per rule setting (mean over seeds, band: +-1 standard deviation
over seeds), the paper's curve for the same setting drawn faint and dashed, and a panel of
the share of steps on which the novice acted.
"""

from __future__ import annotations

import textwrap
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

import matplotlib.container
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

# Re-exported: the curves' arithmetic lives in dropdagger.results.curves (no matplotlib), drawn here.
from dropdagger.results.curves import (NAMES, PAPER_CURVES, aggregate, by_setting, curve_key, expert_ceiling,  # noqa: F401
                               line_of, lines, paper_curves, rate_label)
from dropdagger.util.files import atomic_savefig
from dropdagger.results.styles import COLORS, line_styles  # noqa: F401 - re-exported: the one style of each line
from dropdagger.util.tables import check_results, read_results

PANEL_TITLES = {
    "safety": ("Safety: the combined system", "avg. total return (combined system)"),
    "learning": ("Learning: the novice alone", "avg. total return (novice alone)"),
    "novice_fraction": ("Novice's share of actions", "fraction of steps"),
    "dropout_rate": ("Learned dropout rate", "Concrete Dropout rate (mean over layers)"),
    "expert_share": ("The expert's share of the steps", "fraction of steps"),
    "interventions": ("The expert's interventions", "hand-overs per episode"),
}
DEFAULT_PANELS = {"fig6": ("learning", "novice_fraction")}
READING = ("Safety: the return of the combined system, in which the rule picks at each step whether the expert or "
           "the novice acts (labels always come from the expert). Learning: the return of the novice driving alone.")
"""The one-line key to the panels written under every figure, for readers who have not read the paper."""
EXPERT_LABEL = "expert, same starts"


def reading(paper: bool, expert: bool) -> str:
    """`READING`, with the keys to the dotted published runs and the expert's dashed line where
    the figure draws them (and only there)."""
    keys = "; ".join((["dotted: the paper's published run"] if paper else [])
                     + (["dashed grey: the expert"] if expert else []))
    return READING + (f" {keys[0].upper()}{keys[1:]}." if keys else "")


def figure_title(figure: str, title: str = "", quick: bool = False) -> str:
    """A figure's heading: the paper's figure number and the preset's title, and the size."""
    name = f"Figure {figure[3:]}" if figure in ("fig3", "fig4", "fig5", "fig6") else figure
    return f"{name}: {title}" + (" (quick size)" if quick else "") if title else name + (" (quick size)" if quick else "")


def _legend_entries(axes: Sequence, paper_marks: Mapping[str, str]) -> tuple[list, list[str]]:
    """The figure legend's handles and labels: every panel's, each label once (a trade-off
    panel's points carry their lines' labels), and one dotted entry per published dropout rate."""
    handles, labels = [], []
    for ax in axes:  # entries only some panels have (the expert's ceiling, the trade-off region)
        for handle, label in zip(*ax.get_legend_handles_labels()):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    first = sorted(range(len(handles)), key=lambda i: not isinstance(handles[i], matplotlib.container.Container))
    handles, labels = [handles[i] for i in first], [labels[i] for i in first]  # a trade-off panel's points first
    labels = [label.replace(" [", "\n[", 1) for label in labels]  # what tells a line apart, on a line of its own
    for marker, rate in paper_marks.items():
        handles.append(plt.Line2D([], [], color="grey", lw=1.0, alpha=0.6, linestyle=":", marker=marker or None,
                                  mfc="none", ms=3))
        labels.append(f"paper, d={rate} (dotted)" if marker else "paper (published, dotted)")
    return handles, labels


def _style_panel(ax: plt.Axes, panel: str, last_epoch: float) -> None:
    """A curve panel's title, labels, grid and limits."""
    heading, ylabel = PANEL_TITLES.get(panel, (panel, panel))
    ax.set_title(heading)
    ax.set_xlabel("DAgger epoch")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_xlim(-0.3, last_epoch + 0.3)
    if panel == "novice_fraction":
        ax.set_ylim(-0.03, 1.03)


def seed_list(seeds: Sequence[float]) -> str:
    """Seeds as a title names them: "0, 1, 2", and a run of more than three as "0-19"."""
    seeds = sorted(seeds)
    if len(seeds) > 3 and seeds == list(np.arange(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]:g}-{seeds[-1]:g}"
    return ", ".join(f"{s:g}" for s in seeds)


PAGE_WIDTH, PANEL_HEIGHT = 8.0, 3.1
"""Inches: two panels to a row, so that at the figures' 130 dpi (1040 px) a page showing the
picture 900 px wide keeps its 10-point labels legible, and no figure is wider than 2.5:1."""


def panel_height(n: int) -> float:
    """A panel row's height in inches: a panel alone is drawn larger (its own figure)."""
    return PANEL_HEIGHT if n > 1 else 4.2


def page_axes(n: int) -> tuple[plt.Figure, list[plt.Axes], plt.Axes | None]:
    """A figure of `n` panels, two to a row (one alone for n = 1), and the grid's spare cell
    (three panels: the fourth cell, which then holds the legend) or None."""
    cols = 1 if n == 1 else 2
    rows = -(-n // cols)
    fig = plt.figure(figsize=(PAGE_WIDTH if cols == 2 else 5.6, rows * panel_height(n) + 1.5))
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n)]
    spare = fig.add_subplot(rows, cols, n + 1) if rows * cols > n else None
    if spare is not None:
        spare.axis("off")
    return fig, axes, spare


def finish_page(fig: plt.Figure, axes: Sequence[plt.Axes], spare: plt.Axes | None, handles: Sequence,
                labels: Sequence[str], title: str, footer: str = "") -> None:
    """Lays a figure out for a page: the title on top, the legend in the spare cell or under
    the panels (as many columns as fit), the footer's key at the bottom, the figure's height fitted to
    what they measure, so nothing overlaps and tight_layout has room."""
    width = fig.get_figwidth()
    fig.suptitle(textwrap.fill(title, max(40, int(width * 72 / (11 * 0.6)))), fontsize=10.5)
    note = fig.text(0.01, 0.005, textwrap.fill(footer, int(width * 72 / (8 * 0.57))), fontsize=8, color="0.25",
                    ha="left", va="bottom") if footer else None
    if spare is not None:
        legend = spare.legend(handles, labels, loc="center", fontsize=8.5, frameon=False)
    else:
        longest = max((len(part) for label in labels for part in label.split("\n")), default=10)
        ncol = max(1, min(len(labels), int(width // (0.9 + 0.068 * longest))))
        legend = fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8.5, frameon=False)
    renderer = fig.canvas.get_renderer()
    inches = lambda artist: artist.get_window_extent(renderer).height / fig.dpi  # noqa: E731
    top = 0.0  # tight_layout keeps the suptitle clear itself
    below = (inches(note) + 0.08 if note is not None else 0.05)
    bottom = below + (inches(legend) + 0.05 if spare is None else 0.0)
    panel_rows = len({ax.get_subplotspec().rowspan.start for ax in axes})
    height = panel_rows * panel_height(len(axes)) + top + bottom
    fig.set_figheight(height)
    if spare is None:
        legend.set_bbox_to_anchor((0.5, below / height), transform=fig.transFigure)
    fig.tight_layout(rect=(0, bottom / height, 1, 1 - top / height), h_pad=1.2, w_pad=1.0)


def plot_figure(rows: Sequence[Mapping], figure: str, panels: Sequence[str] | None = None, title: str = "",
                show_paper: bool = True, quick: bool = False) -> plt.Figure:
    """One figure of the paper from its rows of the results table, laid out for a page (`page_axes`)."""
    panels = tuple(panels or DEFAULT_PANELS.get(figure, ("safety", "learning", "novice_fraction")))
    published = paper_curves().get(figure, {}) if show_paper else {}
    fig, axes, spare = page_axes(len(panels))
    order, info, styles = line_styles(rows)
    per_setting = by_setting(rows)
    last_epoch = max(float(r["epoch"]) for r in rows)
    step = min(0.08, 0.3 / max(1, len(order) - 1))  # lines side by side, within 0.3 of an epoch
    offsets = {line: step * (i - (len(order) - 1) / 2) for i, line in enumerate(order)}
    seeds = 0
    paper_marks: dict[str, str] = {}
    for ax, panel in zip(axes, panels):
        if panel == "tradeoff":  # safety against learning, where the trade-off holds (dropdagger.results.tradeoff)
            from dropdagger.results.tradeoff import plot_frontier

            plot_frontier(rows, figure, ax, title="Safety against learning", legend=False)
            continue
        seeds = max(seeds, _draw_panel(ax, panel, rows, order, info, styles, published, paper_marks, per_setting,
                                       last_epoch, offsets))
    handles, labels = _legend_entries(axes, paper_marks)
    held = sorted({float(r["seed"]) for r in rows})  # which seeds, not only how many
    spread = ", band +-1 sd" if seeds else ", bars +-1 standard error"  # curves' bands, or the trade-off's bars alone
    seeds = seeds or len(held)  # a figure of the trade-off panel alone: every seed its points average
    suffix = f" - mean of {seeds} seed{'s' if seeds != 1 else ''} ({seed_list(held)})" + (spread if seeds > 1 else "")
    expert = any(line.get_label() == EXPERT_LABEL for ax in axes for line in ax.get_lines())
    finish_page(fig, axes, spare, handles, labels, figure_title(figure, title, quick) + suffix,
                reading(bool(paper_marks), expert))
    return fig


def _draw_panel(ax: plt.Axes, panel: str, rows: Sequence[Mapping], order: Sequence[str], info: Mapping,
                styles: Mapping[str, dict], published: Mapping, paper_marks: dict[str, str], per_setting: bool,
                last_epoch: float, offsets: Mapping[str, float]) -> int:
    """One curve panel: each line's mean over seeds with its band, the published curve dotted
    beside it (recorded in `paper_marks`), the expert's ceiling; returns the most seeds a line has."""
    metric = {"safety": "safety_return", "learning": "learning_return"}.get(panel, panel)
    stats = aggregate(rows, metric)
    seeds = 0
    for line in order:
        if line not in stats:  # e.g. no learned rate for a fixed-rate novice
            continue
        rule, label, key = info[line]
        style = styles[line]
        epochs, mean, std, n = stats[line]
        seeds = max(seeds, n)
        ax.plot(epochs + offsets[line], mean, label=label, lw=1.6, ms=4, zorder=3 if rule == "dropout_dagger" else 2,
                **style)
        if n > 1:
            ax.fill_between(epochs, mean - std, mean + std, color=style["color"], alpha=0.12, lw=0)
        paper = published.get(key, {}).get(panel)
        if paper:
            shown = paper[: int(last_epoch) + 1]
            ax.plot(range(len(shown)), shown, color=style["color"], lw=1.0, alpha=0.5, linestyle=":",
                    marker=style["marker"] if per_setting else None, ms=3, mfc="none")
            paper_marks[style["marker"] if per_setting else ""] = label.rsplit("d=", 1)[-1] if per_setting else ""
    ceiling = expert_ceiling(rows) if panel == "learning" else None
    if ceiling is not None:
        ax.plot(*ceiling, color="0.4", lw=1.0, ls="--", zorder=1, label=EXPERT_LABEL)
    _note_coinciding(ax, stats, order, info)
    _style_panel(ax, panel, last_epoch)
    return seeds


def coinciding(stats: Mapping[str, tuple], order: Sequence[str]) -> list[list[str]]:
    """Groups of two or more lines whose means are equal at every epoch (drawn on top of each other)."""
    groups: list[list[str]] = []
    for line in (line for line in order if line in stats):
        epochs, mean = stats[line][0], stats[line][1]
        for group in groups:
            other = stats[group[0]]
            if np.array_equal(other[0], epochs) and np.allclose(other[1], mean, rtol=0, atol=1e-9):
                group.append(line)
                break
        else:
            groups.append([line])
    return [group for group in groups if len(group) > 1]


def _note_coinciding(ax: plt.Axes, stats: Mapping[str, tuple], order: Sequence[str],
                     info: Mapping[str, tuple[str, str, str]]) -> None:
    """Names, inside the panel, the lines that lie on top of each other (so none looks missing)."""
    notes = [" = ".join(info[line][1] for line in group) for group in coinciding(stats, order)]
    if notes:  # wrapped to the panel's width (about 0.5 em a character at 7 points)
        chars = max(30, int(ax.get_position().width * ax.figure.get_figwidth() * 72 / 3.6))
        text = "\n".join(textwrap.fill(note, chars, break_long_words=False) for note in notes)
        ax.text(0.02, 0.02, "on top of each other:\n" + text, transform=ax.transAxes, fontsize=7,
                color="0.2", va="bottom", ha="left", bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})


def plot_results(results: str | Path | Sequence[Mapping], out: str | Path,
                 presets: Mapping[str, Mapping] | None = None, quick: Collection[str] = ()) -> list[Path]:
    """Draws every figure of a results table (a path, or its rows) as PNG and PDF under `out`
    (`quick`: figures run at the quick size, titled so); returns the PNG paths."""
    from dropdagger.presets import shipped_figure

    rows = read_results(Path(results)) if isinstance(results, (str, Path)) else check_results(results)
    if not rows:
        raise ValueError(f"{results if isinstance(results, (str, Path)) else 'the table'} holds no results")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"figure folder {out} is a file; choose a folder (--out)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create figure folder {out}: {err.strerror or err}; choose another (--out)") from err
    written = []
    for figure in sorted({r["figure"] for r in rows}):
        preset = (presets or {}).get(figure)
        if preset is None:
            preset = shipped_figure(figure)
        fig = plot_figure([r for r in rows if r["figure"] == figure], figure, preset.get("panels"), preset.get("title", ""),
                          quick=bool(preset.get("quick_size")) or figure in quick)
        for ext in ("png", "pdf"):
            atomic_savefig(fig, out / f"{figure}.{ext}", dpi=130)
        plt.close(fig)
        written.append(out / f"{figure}.png")
    return written

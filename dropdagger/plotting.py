"""Figures in the paper's layout from a results table, with the published curves beside them.

Each figure has a safety panel (combined system) and a learning panel (novice alone) against
the DAgger epoch, one line per rule setting (mean over seeds, band: +-1 standard deviation
over seeds), the paper's curve for the same setting drawn faint and dashed, and a panel of
the share of steps on which the novice acted.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

PAPER_CURVES = Path(__file__).resolve().parent / "data" / "paper_curves.json"
NAMES = {
    "dropout_dagger": "DropoutDAgger",
    "vanilla_dagger": "VanillaDAgger",
    "safe_dagger_star": "SafeDAgger*",
    "behavior_cloning": "BehaviorCloning",
    "expert_labels_only": "ExpertLabelsOnly",
    "ensemble_dagger": "EnsembleDAgger",
    "safe_dagger": "SafeDAgger",
}
COLORS = dict(zip(NAMES, plt.get_cmap("tab10").colors))
PANEL_TITLES = {
    "safety": ("Safety performance", "avg. total return (combined system)"),
    "learning": ("Learning performance", "avg. total return (novice alone)"),
    "novice_fraction": ("Novice's share of actions", "fraction of steps"),
    "dropout_rate": ("Learned dropout rate", "Concrete Dropout rate (mean over layers)"),
}
DEFAULT_PANELS = {"fig6": ("learning", "novice_fraction")}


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
    if per_setting:
        return rule, f"tau={tau}, p={p}, d={d}", f"{rule} tau={tau} p={p} d={d}"
    return rule, NAMES.get(rule, rule), rule


def by_setting(rows: Sequence[Mapping]) -> bool:
    """Whether lines are told apart by (tau, p, d) rather than by rule: where a rule appears
    with several settings, or in the paper's Figure 6."""
    settings: dict[str, set] = defaultdict(set)
    for row in rows:
        settings[row["rule"]].add((row.get("tau"), row.get("p"), row["dropout"]))
    return any(row.get("figure") == "fig6" for row in rows) or any(len(v) > 1 for v in settings.values())


def _styles(labels: Sequence[str], rules: Mapping[str, str], per_setting: bool) -> dict[str, dict]:
    """Colour by rule, or by (tau, p) with the line style telling d (solid, dashed, dash-dot)."""
    colors = plt.get_cmap("tab10").colors
    if not per_setting:
        return {lab: {"color": COLORS.get(rules[lab], colors[i % 10]), "linestyle": "-"} for i, lab in enumerate(labels)}
    heads = sorted({lab.rsplit(",", 1)[0] for lab in labels})
    rates = sorted({lab.rsplit("d=", 1)[1] for lab in labels}, key=lambda d: (d == "concrete", d))
    dashes = ["-", "--", "-.", (0, (1, 1))]
    return {lab: {"color": colors[heads.index(lab.rsplit(",", 1)[0]) % 10],
                  "linestyle": dashes[rates.index(lab.rsplit("d=", 1)[1]) % len(dashes)]} for lab in labels}


def _metric(row: Mapping, metric: str) -> float | None:
    if metric == "dropout_rate":  # Concrete Dropout's learned rate, mean over layers
        rates = [float(v) for k, v in row.items() if k.startswith("dropout_rate_") and v not in ("", None)]
        return float(np.mean(rates)) if rates else None
    return float(row[metric])


def aggregate(rows: Sequence[Mapping], metric: str, per_setting: bool = False
              ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """label -> (epochs, mean over seeds, std over seeds, number of seeds)."""
    by_line: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        _, label, _ = curve_key(row, per_setting)
        value = _metric(row, metric)
        if value is not None:
            by_line[label][float(row["epoch"])].append(value)
    out = {}
    for label, per_epoch in by_line.items():
        epochs = np.array(sorted(per_epoch))
        values = [per_epoch[e] for e in epochs]
        out[label] = (epochs, np.array([np.mean(v) for v in values]), np.array([np.std(v) for v in values]),
                      min(len(v) for v in values))
    return out


def plot_figure(rows: Sequence[Mapping], figure: str, panels: Sequence[str] | None = None, title: str = "",
                show_paper: bool = True) -> plt.Figure:
    """One figure of the paper from its rows of the results table."""
    panels = tuple(panels or DEFAULT_PANELS.get(figure, ("safety", "learning", "novice_fraction")))
    published = paper_curves().get(figure, {}) if show_paper else {}
    legend_width = 2.4
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels) + legend_width, 3.8), squeeze=False)
    setting_lines = by_setting(rows)
    lines = {}
    for row in rows:
        rule, label, key = curve_key(row, setting_lines)
        lines.setdefault(label, (rule, key))
    order = sorted(lines, key=lambda lab: (list(NAMES).index(lines[lab][0]) if lines[lab][0] in NAMES else 99, lab))
    styles = _styles(order, {lab: lines[lab][0] for lab in order}, setting_lines)
    seeds = 0
    for ax, panel in zip(axes[0], panels):
        metric = {"safety": "safety_return", "learning": "learning_return"}.get(panel, panel)
        stats = aggregate(rows, metric, setting_lines)
        for label in order:
            if label not in stats:  # e.g. no learned rate for a fixed-rate novice
                continue
            rule, key = lines[label]
            style = styles[label]
            epochs, mean, std, n = stats[label]
            seeds = max(seeds, n)
            ax.plot(epochs, mean, label=label, lw=1.8, zorder=3 if rule == "dropout_dagger" else 2, **style)
            if n > 1:
                ax.fill_between(epochs, mean - std, mean + std, color=style["color"], alpha=0.15, lw=0)
            paper = published.get(key, {}).get(panel)
            if paper:
                ax.plot(range(len(paper)), paper, color=style["color"], lw=1.0, alpha=0.45, linestyle=":")
        heading, ylabel = PANEL_TITLES.get(panel, (panel, panel))
        ax.set_title(heading)
        ax.set_xlabel("DAgger epoch")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        if panel == "novice_fraction":
            ax.set_ylim(-0.03, 1.03)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if published:
        handles.append(plt.Line2D([], [], color="grey", lw=1.0, alpha=0.6, linestyle=":"))
        labels.append("paper (published)")
    right = 1 - legend_width / fig.get_figwidth()
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(right, 0.5), fontsize=8, frameon=False)
    suffix = f" - mean of {seeds} seed{'s' if seeds != 1 else ''}" + (", band +-1 sd" if seeds > 1 else "")
    fig.suptitle(f"{figure}: {title}{suffix}" if title else f"{figure}{suffix}", fontsize=11)
    fig.tight_layout(rect=(0, 0, right, 1))
    return fig


def plot_results(table: str | Path, out: str | Path, presets: Mapping[str, Mapping] | None = None) -> list[Path]:
    """Draws every figure in a results table as PNG and PDF under `out`; returns the PNG paths."""
    from dropdagger.experiments import read_table

    rows = read_table(Path(table))
    if not rows:
        raise ValueError(f"{table} holds no results")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for figure in sorted({r["figure"] for r in rows}):
        preset = (presets or {}).get(figure)
        if preset is None:
            from dropdagger.experiments import load_preset, preset_names

            preset = load_preset(figure) if figure in preset_names() else {}
        fig = plot_figure([r for r in rows if r["figure"] == figure], figure, preset.get("panels"), preset.get("title", ""))
        for ext in ("png", "pdf"):
            fig.savefig(out / f"{figure}.{ext}", dpi=130)
        plt.close(fig)
        written.append(out / f"{figure}.png")
    return written

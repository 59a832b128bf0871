"""The trade-off DropoutDAgger exists for, tested on a results table.

DropoutDAgger's case is that its combined system stays as safe as BehaviorCloning's (the
expert always drives) while its novice learns more, where VanillaDAgger pays for its novice's
learning with safety. On the runs of one figure, for every DropoutDAgger setting beside a
BehaviorCloning and a VanillaDAgger run on the same seeds, three conditions against a margin
(0.1 of the Dubins room's return, 5% of the expert's return on HalfCheetah):

1. DropoutDAgger's safety >= BehaviorCloning's - margin;
2. DropoutDAgger's learning >= BehaviorCloning's + margin;
3. VanillaDAgger's safety <= BehaviorCloning's - margin.

Safety is the combined system's return, mean over all epochs; learning the novice alone's,
mean over epochs >= 1 (epoch 0's novice has seen only the expert's first data); both means
over the seeds the three lines share. A condition holds only as stated: a tie within the margin
is not a win. `dropdagger report DIR --tradeoff` prints the verdicts; `plot_frontier` draws
every setting's safety against its learning beside the region where all three hold.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dropdagger.util.files import atomic_savefig

MARGINS = {"dubins": 0.1, "half_cheetah": 0.05}
"""The margin: in returns on the Dubins room; a fraction of the expert's return on HalfCheetah."""
BASELINE, RISKY, RULE = "behavior_cloning", "vanilla_dagger", "dropout_dagger"


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The three conditions for one DropoutDAgger setting of one figure, on its shared seeds."""

    figure: str
    setting: str
    label: str
    seeds: tuple[int, ...]
    margin: float
    safety: Mapping[str, float]  # by line: "behavior_cloning", "vanilla_dagger", "dropout_dagger"
    learning: Mapping[str, float]
    drives: float  # DropoutDAgger's novice's share of the combined system's steps, mean over epochs
    held: tuple[bool, bool, bool]
    seeds_holding: int  # seeds on whose own means all three hold

    @property
    def holds(self) -> bool:
        return all(self.held)

    def exchange(self, line: str) -> float:
        """Learning gained over BehaviorCloning per unit of safety lost against it, for `line`
        (DropoutDAgger's or VanillaDAgger's); inf where it gains without losing safety, nan where
        it loses none and gains none. A rule that hands over where it matters gains more learning
        per safety lost than a coin flip does."""
        lost = self.safety[BASELINE] - self.safety[line]
        gained = self.learning[line] - self.learning[BASELINE]
        if lost <= 0:
            return float("inf") if gained > 0 else float("nan")
        return gained / lost


def margin_of(rows: Sequence[Mapping]) -> float:
    """The figure's margin: 5% of the mean expert return on HalfCheetah, 0.1 elsewhere."""
    if str(rows[0].get("task", "")).startswith("half_cheetah"):
        expert = [float(r["expert_return"]) for r in rows if r.get("expert_return") not in (None, "")]
        if not expert:
            raise ValueError("HalfCheetah rows without expert_return: the margin is 5% of the expert's return")
        return MARGINS["half_cheetah"] * float(np.mean(expert))
    return MARGINS["dubins"]


def _per_seed(rows: Sequence[Mapping]) -> dict[int, tuple[float, float, float]]:
    """seed -> (safety, learning, novice share) of one line's rows."""
    out = {}
    for seed in sorted({int(float(r["seed"])) for r in rows}):
        mine = [r for r in rows if int(float(r["seed"])) == seed]
        out[seed] = (float(np.mean([float(r["safety_return"]) for r in mine])),
                     float(np.mean([float(r["learning_return"]) for r in mine if float(r["epoch"]) >= 1])),
                     float(np.mean([float(r["novice_fraction"]) for r in mine])))
    return out


def _conditions(safety: Mapping[str, float], learning: Mapping[str, float], margin: float) -> tuple[bool, bool, bool]:
    return (safety[RULE] >= safety[BASELINE] - margin, learning[RULE] >= learning[BASELINE] + margin,
            safety[RISKY] <= safety[BASELINE] - margin)


def _setting(row: Mapping) -> str:
    """The line a DropoutDAgger row belongs to: its setting name, else its tau, p and d."""
    return str(row.get("setting") or f"{row['rule']} tau{row.get('tau')} p{row.get('p')} d{row.get('dropout')}")


def _label(row: Mapping) -> str:
    parts = [f"{name} {row[name]}" for name in ("tau", "p") if row.get(name) not in (None, "")]
    per_dimension = "_normmax_" in str(row.get("setting", ""))  # the ball read per dimension (norm = "max")
    return ("DropoutDAgger " + ", ".join(parts) + (" per dimension" if per_dimension else "")
            + (f", d {row['dropout']}" if row.get("dropout") not in (None, "") else ""))


def verdicts(rows: Sequence[Mapping]) -> list[Verdict]:
    """Every DropoutDAgger setting's verdict, per figure that also has BehaviorCloning and
    VanillaDAgger runs (one setting each), on the seeds all three share."""
    by_figure: dict[str, list[Mapping]] = defaultdict(list)
    for row in rows:
        by_figure[str(row["figure"])].append(row)
    out = []
    for figure, fig_rows in by_figure.items():
        lines: dict[str, list[Mapping]] = defaultdict(list)
        for row in fig_rows:
            lines[_setting(row) if row["rule"] == RULE else str(row["rule"])].append(row)
        if BASELINE not in lines or RISKY not in lines:
            continue
        margin = margin_of(fig_rows)
        base, risky = _per_seed(lines[BASELINE]), _per_seed(lines[RISKY])
        for setting, setting_rows in sorted(lines.items()):
            if setting_rows[0]["rule"] != RULE:
                continue
            mine = _per_seed(setting_rows)
            seeds = tuple(sorted(set(mine) & set(base) & set(risky)))
            if not seeds:
                continue
            per = {s: ({BASELINE: base[s][0], RISKY: risky[s][0], RULE: mine[s][0]},
                       {BASELINE: base[s][1], RISKY: risky[s][1], RULE: mine[s][1]}) for s in seeds}
            safety = {k: float(np.mean([per[s][0][k] for s in seeds])) for k in (BASELINE, RISKY, RULE)}
            learning = {k: float(np.mean([per[s][1][k] for s in seeds])) for k in (BASELINE, RISKY, RULE)}
            out.append(Verdict(figure, setting, _label(setting_rows[0]), seeds, margin, safety, learning,
                               float(np.mean([mine[s][2] for s in seeds])), _conditions(safety, learning, margin),
                               sum(all(_conditions(*per[s], margin)) for s in seeds)))
    return out


def _ratio(value: float) -> str:
    return "-" if np.isnan(value) else "inf" if value == float("inf") else f"{value:.2f}"


def markdown(rows: Sequence[Mapping]) -> str:
    """The verdicts as a Markdown table, a row per DropoutDAgger setting."""
    found = verdicts(rows)
    if not found:
        return ("No figure of this table has BehaviorCloning, VanillaDAgger and DropoutDAgger runs on shared "
                "seeds: nothing to test.")
    lines = ["| figure | setting | seeds | margin | safety: BC / DropoutDAgger / VanillaDAgger | "
             "learning: BC / DropoutDAgger / VanillaDAgger | (1) as safe | (2) learns more | (3) VanillaDAgger "
             "less safe | all three | seeds holding all three | novice drives | learning per safety lost: "
             "DropoutDAgger / VanillaDAgger |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for v in found:
        digits = 2 if v.margin < 1 else 1
        cell = lambda m: " / ".join(f"{m[k]:.{digits}f}" for k in (BASELINE, RULE, RISKY))  # noqa: E731
        yes = ["yes" if h else "no" for h in v.held]
        lines.append(f"| {v.figure} | {v.label} | {len(v.seeds)} | {v.margin:.{digits}f} | {cell(v.safety)} | "
                     f"{cell(v.learning)} | {' | '.join(yes)} | {'**yes**' if v.holds else 'no'} | "
                     f"{v.seeds_holding}/{len(v.seeds)} | {v.drives:.2f} | "
                     f"{_ratio(v.exchange(RULE))} / {_ratio(v.exchange(RISKY))} |")
    lines.append("\nSafety: the combined system's return, mean over epochs; learning: the novice alone, mean over "
                 "epochs >= 1; both the mean over the seeds the three lines share. The trade-off holds where (1) "
                 "DropoutDAgger's safety >= BehaviorCloning's - margin, (2) its learning >= BehaviorCloning's + "
                 "margin and (3) VanillaDAgger's safety <= BehaviorCloning's - margin. Seeds holding all three: the "
                 "same test on each seed's own means. Novice drives: DropoutDAgger's novice's share of the combined "
                 "system's steps. Learning per safety lost: (learning - BehaviorCloning's) / (BehaviorCloning's "
                 "safety - safety); inf where it gains without losing safety, - where it neither loses nor gains.")
    return "\n".join(lines)


DENSE = 7
"""More DropoutDAgger settings than this (a grid) share one colour and go unlabelled: the
tables name them, and distinct colours would run out."""


def plot_frontier(rows: Sequence[Mapping], figure: str, ax: object = None, title: str = "",
                  legend: bool = True) -> object:
    """Safety (x) against learning (y) of one figure's lines, means over shared seeds with
    +-1 standard error bars: BehaviorCloning, VanillaDAgger, each DropoutDAgger setting (the
    ones where the trade-off holds filled), and the region where all three conditions hold.
    Each point has its line's colour, marker and label in the figure's curve panels
    (`styles.line_styles`)."""
    import matplotlib.container
    import matplotlib.pyplot as plt

    from dropdagger.util.tables import line_of

    found = [v for v in verdicts(rows) if v.figure == figure]
    if not found:
        raise ValueError(f"figure {figure!r} has no DropoutDAgger setting beside BehaviorCloning and VanillaDAgger")
    ax = ax if ax is not None else plt.subplots(figsize=(5.6, 4.4))[1]
    fig_rows = [r for r in rows if str(r["figure"]) == figure]
    seeds = sorted(set.intersection(*(set(v.seeds) for v in found)))
    margin = found[0].margin
    styles, labels = _point_styles(fig_rows, len(found) > DENSE)

    def point(line_rows: Sequence[Mapping], filled: bool) -> tuple:
        per = _per_seed([r for r in line_rows if int(float(r["seed"])) in seeds])
        s, l_ = np.array([v[0] for v in per.values()]), np.array([v[1] for v in per.values()])
        err = lambda x: x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else 0.0  # noqa: E731
        line = line_of(line_rows[0])
        color, marker = styles[line]["color"], styles[line]["marker"]
        shown = labels[line] not in ax.get_legend_handles_labels()[1]
        ax.errorbar(s.mean(), l_.mean(), xerr=err(s), yerr=err(l_), fmt=marker, color=color, ms=7,
                    mfc=color if filled else "white", capsize=2, label=labels[line] if shown else None,
                    zorder=3 if line_rows[0]["rule"] == RULE else 4)  # the baselines' points over a grid's
        return s.mean(), l_.mean()

    # the region is drawn from BehaviorCloning's point: the seeds every setting shares
    bc_safety, bc_learning = point([r for r in fig_rows if r["rule"] == BASELINE], True)
    point([r for r in fig_rows if r["rule"] == RISKY], True)
    for v in sorted(found, key=lambda v: not v.holds):
        point([r for r in fig_rows if r["rule"] == RULE and _setting(r) == v.setting], v.holds)
    for filled, text in ((True, "DropoutDAgger filled: the trade-off holds"), (False, "DropoutDAgger hollow: it does not")):
        if any(v.holds == filled for v in found):
            ax.plot([], [], "o", color="0.45", mfc="0.45" if filled else "white", ms=6, label=text)
    (left, right), top = ax.get_xlim(), ax.get_ylim()[1]
    ax.fill_between([bc_safety - margin, max(right, bc_safety + margin)], bc_learning + margin,
                    max(top, bc_learning + 2 * margin), color="#b9e4c9", alpha=0.8, zorder=0, lw=0,
                    label="trade-off region")
    ax.axvline(bc_safety - margin, color="0.5", lw=0.8, ls="--", zorder=1, label="BehaviorCloning's safety - margin")
    ax.set_xlim(left, max(right, bc_safety + margin))
    ax.set_xlabel("safety (combined system, mean over epochs)")
    ax.set_ylabel("learning (novice alone, epochs >= 1)")
    ax.set_title(title or f"{figure}: {len(seeds)} seed{'s' if len(seeds) != 1 else ''}, margin {margin:.3g}")
    ax.grid(alpha=0.3)
    if legend:  # the points first (errorbars are listed after lines and patches)
        handles, names = ax.get_legend_handles_labels()
        first = sorted(range(len(handles)), key=lambda i: not isinstance(handles[i], matplotlib.container.Container))
        ax.legend([handles[i] for i in first], [names[i] for i in first], fontsize=7.5, loc="best")
    return ax


def _point_styles(rows: Sequence[Mapping], dense: bool) -> tuple[dict[str, dict], dict[str, str]]:
    """Each line's style and label as the figure's curve panels draw it; with `dense`, every
    DropoutDAgger setting in DropoutDAgger's colour and marker under one label."""
    from dropdagger.results.curves import NAMES
    from dropdagger.results.styles import COLORS, line_styles  # matplotlib, which reading a verdict does not need

    _, info, styles = line_styles(rows)
    labels = {line: info[line][1] for line in info}
    if dense:
        rule_marker = "o"  # DropoutDAgger's marker among the named rules (styles._styles)
        for line, (rule, _, _) in info.items():
            if rule == RULE:
                styles[line] = {**styles[line], "color": COLORS[RULE], "marker": rule_marker}
                labels[line] = f"{NAMES[RULE]} (one point per setting)"
    return styles, labels


def plot_frontiers(rows: Sequence[Mapping], out: str | Path) -> list[Path]:
    """`plot_frontier` of every figure with a verdict, as out/FIG_tradeoff.png; the paths."""
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for figure in dict.fromkeys(v.figure for v in verdicts(rows)):
        ax = plot_frontier(rows, figure)
        ax.figure.tight_layout()
        path = out / f"{figure}_tradeoff.png"
        atomic_savefig(ax.figure, path, dpi=120)
        plt.close(ax.figure)
        paths.append(path)
    if not paths:
        raise ValueError("no figure has BehaviorCloning, VanillaDAgger and DropoutDAgger runs on shared seeds")
    return paths


__all__ = ["MARGINS", "Verdict", "margin_of", "markdown", "plot_frontier", "plot_frontiers", "verdicts"]

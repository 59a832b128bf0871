"""The paper's claims as checks with margins (docs: Specification, "How a claim counts as
holding"), evaluated on a results table or on the paper's own published curves.

Each check reads the per-epoch means over seeds of one figure's lines. Ties do not count:
where a claim says one line is at least another, it must be strictly above it.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from dropdagger.results.curves import curve_key, paper_curves

Means = dict[str, dict[str, dict[str, np.ndarray]]]  # figure -> line key -> metric -> per-epoch means

DD, VAN, SDS, BC, ELO = "dropout_dagger", "vanilla_dagger", "safe_dagger_star", "behavior_cloning", "expert_labels_only"


@dataclasses.dataclass(frozen=True)
class Check:
    """One check's outcome: None where the table lacks what it needs."""

    id: str
    figure: str
    claim: str
    holds: bool | None
    measured: str


def means_of(rows: Sequence[Mapping]) -> Means:
    """Per figure, line (rule; for Figure 6 the tau/p/d setting) and metric, the mean over
    seeds at each epoch."""
    acc: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list))))
    for row in rows:
        figure = row["figure"]
        key = curve_key(row, per_setting=figure == "fig6")[2]
        for metric in ("safety", "learning"):
            acc[figure][key][metric][int(row["epoch"])].append(float(row[f"{metric}_return"]))
    out: Means = {}
    for figure, per_line in acc.items():
        out[figure] = {}
        for key, per_metric in per_line.items():
            out[figure][key] = {m: np.array([np.mean(v[e]) for e in sorted(v)]) for m, v in per_metric.items()}
    return out


def published_means() -> Means:
    """The paper's published curves in the same form."""
    return {figure: {key: {m: np.asarray(c, dtype=float) for m, c in curves.items()}
                     for key, curves in lines.items()}
            for figure, lines in paper_curves().items()}


def _halfcheetah(fig: str, m: Mapping[str, Mapping[str, np.ndarray]]) -> list[tuple[str, str, Callable]]:
    def s(rule: str) -> np.ndarray:
        return m[rule]["safety"]

    def lr(rule: str) -> np.ndarray:
        return m[rule]["learning"]

    def expert() -> float:
        return float(s(BC).mean())

    def dd_safe():
        ratio = float(np.min(s(DD) / s(BC)))
        return ratio >= 0.97, f"worst epoch DropoutDAgger / BehaviorCloning = {ratio:.3f} (need >= 0.97)"

    def vanilla():
        ratio = float(s(VAN).min() / expert())
        return ratio <= 0.9, f"VanillaDAgger's worst epoch = {ratio:.3f} x BehaviorCloning's mean (need <= 0.9)"

    def safedagger():
        ratio = float(s(SDS).min() / expert())
        return ratio <= 0.95, f"SafeDAgger*'s worst epoch = {ratio:.3f} x BehaviorCloning's mean (need <= 0.95)"

    def as_fast():
        best = max(lr(VAN).mean(), lr(SDS).mean())
        ratio = float(lr(DD).mean() / best)
        return ratio >= 0.9, f"DropoutDAgger's mean learning = {ratio:.3f} x the better of Vanilla, SafeDAgger* (need >= 0.9)"

    def bc_slowest():
        gap = float(np.mean(lr(DD)[1:6] - lr(BC)[1:6]) / expert())
        return gap >= 0.05, f"DropoutDAgger - BehaviorCloning over epochs 1-5 = {gap:.3f} x the expert (need >= 0.05)"

    def starts_low():
        worst = max(float(lr(rule)[0]) for rule in (DD, VAN, SDS, BC, ELO))
        ratio = worst / expert()
        return ratio <= 0.6, f"highest epoch-0 learning = {ratio:.3f} x the expert (need <= 0.6)"

    return [
        ("dropout_as_safe", "DropoutDAgger is as safe as BehaviorCloning at every epoch", dd_safe),
        ("vanilla_loses_safety", "VanillaDAgger loses safety", vanilla),
        ("safedagger_loses_safety", "SafeDAgger* loses safety", safedagger),
        ("dropout_learns_as_fast", "DropoutDAgger learns about as fast as the other DAgger variants", as_fast),
        ("bc_learns_slowest", "BehaviorCloning learns slowest", bc_slowest),
        ("novice_starts_low", "the novice starts far below the expert (something to learn)", starts_low),
    ]


def _dubins(m: Mapping[str, Mapping[str, np.ndarray]]) -> list[tuple[str, str, Callable]]:
    def s(rule: str) -> np.ndarray:
        return m[rule]["safety"]

    def lr(rule: str) -> np.ndarray:
        return m[rule]["learning"]

    def dd_safe():
        margin = float(np.min(s(DD) - 0.98 * s(BC)))
        return margin >= 0, f"worst epoch DropoutDAgger - 0.98 x BehaviorCloning = {margin:+.3f} (need >= 0)"

    def vanilla():
        worst = float(s(VAN).min())
        return worst <= 0.9, f"VanillaDAgger's worst epoch = {worst:.2f} (need <= 0.9)"

    def best():
        dd, other = float(lr(DD).mean()), max(float(lr(VAN).mean()), float(lr(SDS).mean()))
        return dd > other, f"DropoutDAgger {dd:.2f} vs the better of Vanilla, SafeDAgger* {other:.2f} (need above)"

    def bc_slowest():
        others = min(float(lr(rule).mean()) for rule in (DD, VAN, SDS, ELO))
        gap = others - float(lr(BC).mean())
        return gap >= 0.1, f"next-lowest mean learning - BehaviorCloning's = {gap:+.2f} (need >= 0.1)"

    def learns():
        last = float(lr(DD)[-1])
        return last >= 0.5, f"DropoutDAgger's last-epoch learning = {last:.2f} (need >= 0.5)"

    return [
        ("dropout_as_safe", "DropoutDAgger is as safe as BehaviorCloning at every epoch", dd_safe),
        ("vanilla_loses_safety", "VanillaDAgger loses safety", vanilla),
        ("dropout_learns_best", "DropoutDAgger learns best", best),
        ("bc_learns_slowest", "BehaviorCloning learns slowest", bc_slowest),
        ("novice_learns", "the novice learns (DropoutDAgger's last epoch)", learns),
    ]


def _spread(m: Mapping[str, Mapping[str, np.ndarray]], rate: str) -> float:
    values = [c["learning"].mean() for key, c in m.items() if key.endswith(f"d={rate}")]
    if len(values) < 2:
        raise KeyError(rate)
    return float(max(values) - min(values))


def evaluate(means: Means) -> list[Check]:
    """Every check whose figures are in `means` (a figure's missing lines give holds=None)."""
    out: list[Check] = []

    def add(figure: str, cid: str, claim: str, fn: Callable) -> None:
        try:
            holds, measured = fn()
            out.append(Check(cid, figure, claim, bool(holds), measured))
        except (KeyError, IndexError, ValueError, ZeroDivisionError):
            out.append(Check(cid, figure, claim, None, "not in the table"))

    for fig in ("fig3", "fig4"):
        if fig in means:
            for cid, claim, fn in _halfcheetah(fig, means[fig]):
                add(fig, cid, claim, fn)
    if "fig3" in means and "fig4" in means:
        def noise():
            clean, noisy = float(means["fig3"][DD]["learning"][-1]), float(means["fig4"][DD]["learning"][-1])
            return noisy < clean, f"DropoutDAgger's last-epoch learning {clean:.0f} clean vs {noisy:.0f} noisy"

        add("fig4", "noise_lowers_learning", "observation noise lowers DropoutDAgger's final learning", noise)
    if "fig5" in means:
        for cid, claim, fn in _dubins(means["fig5"]):
            add("fig5", cid, claim, fn)
    if "fig6" in means:
        def sensitivity():
            wide, narrow = _spread(means["fig6"], "0.05"), _spread(means["fig6"], "0.1")
            return narrow <= wide - 0.1, f"learning spread over tau/p: {wide:.2f} at d=0.05, {narrow:.2f} at d=0.1"

        add("fig6", "d01_less_sensitive", "d = 0.1 makes learning less sensitive to tau and p", sensitivity)
    return out


def markdown(checks: Sequence[Check], paper: Sequence[Check] | None = None) -> str:
    """The checks as a Markdown table (beside the paper's own, if given)."""
    own = {(c.figure, c.id): c for c in paper or ()}
    mark = {True: "**holds**", False: "fails", None: "-"}
    lines = ["| figure | claim | measured | holds | paper's curves |", "|---|---|---|---|---|"]
    for c in checks:
        p = own.get((c.figure, c.id))
        lines.append(f"| {c.figure} | {c.claim} | {c.measured} | {mark[c.holds]} | "
                     f"{mark[p.holds] if p else '-'} |")
    held = sum(c.holds is True for c in checks)
    lines.append(f"\n{held} of {sum(c.holds is not None for c in checks)} checks hold.")
    return "\n".join(lines)

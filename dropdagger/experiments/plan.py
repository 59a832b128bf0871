"""Which runs share a process, and in what order: runs of one task, task parameters and expert
form a group (their episodes share one pool of environments, their novices train in one call)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from dropdagger.presets import RunEntry


def _group_key(e: RunEntry) -> tuple:
    return e.task, json.dumps(e.task_kwargs, sort_keys=True), json.dumps(e.expert, sort_keys=True)


def plan_units(entries: Sequence[RunEntry], workers: int) -> list[list[RunEntry]]:
    """Groups distinct runs by task, task parameters and expert, largest first.

    A group's runs step their episodes and train their novices together, so groups stay
    whole unless a group holds more than a worker's share of all runs: then it is halved,
    so that `workers` processes finish together rather than one waiting on the biggest group.
    Halves take every other run, so each gets a like mix of rules and seeds (runs of one rule
    cost alike; runs of different rules do not).
    """
    unique: dict[Path, RunEntry] = {}
    for e in entries:
        unique.setdefault(e.directory(Path(".")), e)
    groups: dict[tuple, list[RunEntry]] = {}
    for e in unique.values():
        groups.setdefault(_group_key(e), []).append(e)
    units = sorted(groups.values(), key=len, reverse=True)
    share = -(-len(unique) // workers)
    while workers > 1 and len(units[0]) > 1 and (len(units[0]) > share or len(units) < workers):
        big = units.pop(0)
        units += [big[0::2], big[1::2]]
        units.sort(key=len, reverse=True)
    return units


def distinct_figures(presets: Sequence[Mapping]) -> list[Mapping]:
    """The presets with each figure once: a figure named twice (``fig5 fig5``, or ``all fig5``)
    is one figure, not its rows twice.

    Raises:
      ValueError: for two different presets that give one figure name (their rows would mix).
    """
    chosen: dict[str, Mapping] = {}
    for preset in presets:
        figure = preset.get("figure", "custom")
        if figure in chosen and chosen[figure] != preset:
            raise ValueError(f"two different presets are both named figure {figure!r}; give each its own "
                             "`figure = ...` name (it names the figure's rows and files)")
        chosen.setdefault(figure, preset)
    return list(chosen.values())

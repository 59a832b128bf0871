"""Running presets: groups of runs in this process, local worker processes or a Dask cluster,
and the tidy results table.

`reproduce` resolves presets (`dropdagger.presets`) into runs, runs them in groups that share
a task (every rule and seed of a task in one group, so their novices train in one call and
their episodes share one pool of environments), and writes ``DIR/results.csv`` with one row
per (figure, rule setting, seed, epoch). Runs live in
``DIR/runs/<task>/<setting>-<hash>/seed<k>``, keyed by their full configuration, so figures
that share a setting share the run, a finished run is not recomputed, and results of
different configurations are never mixed.
"""

from __future__ import annotations

import concurrent.futures
import time
from collections.abc import Sequence, Mapping
from pathlib import Path

from dropdagger.experiments.execute import (SchedulerLost, Stopped, WorkerDied, default_threads, execute,  # noqa: F401
                                            executor_for, expert_for, run_unit)
from dropdagger.experiments.plan import distinct_figures, plan_units  # noqa: F401
from dropdagger.presets import (FIGURES, RunEntry, apply_overrides, check_preset, figures_of,  # noqa: F401
                                load_preset, preset_names, resolve, shrink, sized)
from dropdagger.presets.outputs import (_final_rows, _identity, log_invocation, output_rows, quick_figures,  # noqa: F401
                                        read_table, tidy_rows, write_table)


def reproduce(
    figures: Sequence[str | Mapping],
    seeds: Sequence[int],
    out: str | Path,
    quick: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    overrides: Sequence[str] = (),
    progress: bool = True,
    plot: bool = True,
    executor: concurrent.futures.Executor | None = None,
    threads: int | None = None,
) -> Path:
    """Runs presets and writes DIR/results.csv and the figures; returns the table.

    Args:
      figures: preset names (fig3..fig6, "all", "beyond", a beyond-the-paper preset), paths
        to preset files, or preset dicts.
      seeds: one run per rule setting and seed.
      out: the output folder (runs, table, figures).
      quick: apply each preset's [quick] section (smoke-sized runs).
      workers: local worker processes (ignored with `scheduler` or `executor`).
      scheduler: a Dask scheduler address.
      overrides: ``section.key=value`` settings applied to every preset after `quick`.
      progress: show progress bars.
      plot: draw the figures.
      executor: run groups on this executor instead.
      threads: training threads per process (default: run here, the process's torch setting; in
        worker processes, the cores shared among them).
    """
    groups = {"all": list(FIGURES), "beyond": [n for n in preset_names() if n not in FIGURES]}
    names = [name for figure in figures for name in (groups.get(figure, [figure]) if isinstance(figure, str) else [figure])]
    files = [dict(name) if isinstance(name, Mapping) else load_preset(name) for name in names]
    for preset in files:
        check_preset(preset)  # before shrinking and overrides read its sections
    presets = [figure for preset in files for figure in figures_of(preset)]  # a file of [[figures]]: each one
    presets = distinct_figures([sized(p, quick, overrides) for p in presets])  # an explicit setting wins over quick
    entries = [e for preset in presets for e in resolve(preset, list(seeds))]
    out = Path(out)  # `execute` makes it, once the settings resolve and its own are checked
    tic = time.perf_counter()
    results = execute(entries, out, workers, scheduler, executor=executor, progress=progress, threads=threads)
    table = write_table(tidy_rows(entries, results), out)
    log_invocation(out, {"figures": [p.get("figure", "custom") for p in presets], "seeds": list(seeds), "quick": quick,
                         "overrides": list(overrides), "workers": workers,
                         "wall_seconds": round(time.perf_counter() - tic, 1)})
    if plot:
        from dropdagger.results.plotting import plot_results

        plot_results(table, out / "figures", presets={p.get("figure", "custom"): p for p in presets})
    return table

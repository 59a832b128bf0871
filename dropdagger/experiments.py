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
import concurrent.futures.process
import json
import logging
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from dropdagger import checks
from dropdagger.dagger import identity_columns, run_group
from dropdagger.progress import Board, Sink, reporting_to
from dropdagger.presets import (FIGURES, RunEntry, apply_overrides, check_preset, figures_of,  # noqa: F401
                                load_preset, preset_names, resolve, shrink, sized)
from dropdagger.outputs import (_final_rows, _identity, log_invocation, output_rows, quick_figures,  # noqa: F401
                                 read_table, write_table)
from dropdagger.runs import prepare_folder
from dropdagger.tasks import plugins


class Stopped(RuntimeError):
    """A sweep stopped by what runs it, not by its settings (its finished epochs are kept)."""


class WorkerDied(Stopped):
    """A worker process of `reproduce --workers N` ended abruptly."""


class SchedulerLost(Stopped):
    """The Dask scheduler of `reproduce --scheduler` went away mid-sweep."""


def expert_for(task: str, task_kwargs: Mapping, options: Mapping = ()):
    """The expert of `task` with its parameters and the preset's [expert] settings."""
    from dropdagger import experts
    from dropdagger.environments import TaskFactory, env_factory

    factory = env_factory(task, task_kwargs)
    env = factory.probe() if isinstance(factory, TaskFactory) else factory(random=0)  # the one that validated them
    if "/" in task:
        domain = task.split("/")[0]
    else:  # a "module:factory" task: the expert its task declares, unless [expert] load names one
        domain = None
        if "load" not in options and experts.declared(env) is None:
            raise ValueError(f"task {task!r} declares no expert (ImitationTask.expert): name a loader "
                             "with --expert MODULE:FUNCTION ([expert] load in a preset)")
    try:
        return experts.load(domain, env=env, **dict(options))
    except TypeError as err:  # an unknown [expert] setting
        raise ValueError(f"[expert] settings {dict(options)} do not fit the {task} expert: {err}") from err


def run_unit(entries: Sequence[RunEntry], out: str, threads: int = 1, progress: bool | Sink = False,
             group: int = 0) -> list[tuple[RunEntry, list[dict]]]:
    """Runs entries that share a task and expert as one group (a worker's unit of work).

    `progress`: a sink for the group's bar (`progress.Board.sink`, in this process), True (a
    worker: to the queue its pool was started with, as group `group`) or False (no bar)."""
    from dropdagger.threads import torch_threads

    sink = progress if callable(progress) else _queue_sink(group) if progress else None
    with torch_threads(threads), reporting_to(sink):
        expert = expert_for(entries[0].task, entries[0].task_kwargs, entries[0].expert)
        specs = [e.spec(expert, Path(out)) for e in entries]
        tic = time.perf_counter()
        records = run_group(specs, progress=sink is not None or bool(progress))
        seconds = time.perf_counter() - tic
    return [(e, [{**r, "unit_seconds": seconds} for r in rec]) for e, rec in zip(entries, records)]


_QUEUE: list = []  # in a worker process: the queue its groups' bars report to


def _queue_sink(group: int) -> Sink | None:
    """A worker's sink: its messages, tagged with the group, put on the pool's queue."""
    return (lambda message: _QUEUE[0].put((group, message))) if _QUEUE else None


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


def _die_with_parent(parent: int, queue: object = None) -> None:
    """Worker initialiser: the worker gets SIGTERM when its parent dies (Linux), so a killed
    `reproduce` leaves no orphans racing with a rerun; a parent already gone ends it now.
    Its groups' bars report to `queue` (the parent draws them)."""
    import ctypes
    import signal

    _QUEUE[:] = [queue] if queue is not None else []
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it ends the workers
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent:
        os._exit(1)


def executor_for(workers: int, scheduler: str | None,
                 queue: object = None) -> tuple[concurrent.futures.Executor | None, Callable[[], None]]:
    """Local processes (`workers` > 1, their groups' progress sent to `queue`), a Dask cluster
    (`scheduler` address), or None (serial), with the function that releases it.

    Raises:
      ValueError: where dask.distributed is missing or the scheduler cannot be reached.
    """
    if scheduler:
        try:
            from distributed import Client
        except ImportError as err:  # pragma: no cover
            raise ValueError("--scheduler needs dask.distributed: pip install 'dropdagger[sweep]'") from err
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as err:
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r} ({err}); check the address "
                             "(e.g. tcp://host:8786) and that the scheduler runs") from err
        # The client's own log of a lost connection (tracebacks at ERROR) would follow the one line
        # the command ends with; a lost scheduler is reported as SchedulerLost instead.
        loggers = [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
                   if name == "distributed" or name.startswith("distributed.")]
        levels = [logger.level for logger in loggers]
        for logger in loggers:
            logger.setLevel(logging.CRITICAL)

        def release() -> None:
            try:
                client.close(timeout=10)
            finally:
                for logger, level in zip(loggers, levels):
                    logger.setLevel(level)

        return client.get_executor(), release
    if workers > 1:
        import multiprocessing

        pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                                      initializer=_die_with_parent, initargs=(os.getpid(), queue))
        return pool, pool.shutdown
    return None, lambda: None


def default_threads(workers: int) -> int:
    """Training threads per process: the machine's cores shared among the workers."""
    return max(1, (os.cpu_count() or 1) // max(1, workers))


def _check_devices(entries: Sequence[RunEntry]) -> None:
    """Refuses novices to be trained on CUDA here where torch finds no CUDA device."""
    import torch

    cuda = sorted({e.settings.novice.device for e in entries if e.settings.novice.device != "cpu"})
    if cuda and not torch.cuda.is_available():
        raise ValueError(f"device {cuda[0]!r}: torch finds no CUDA device on this machine (torch.cuda.is_available() "
                         "is False); train on device 'cpu'")


def execute(
    entries: Sequence[RunEntry],
    out: Path,
    workers: int = 1,
    scheduler: str | None = None,
    executor: concurrent.futures.Executor | None = None,
    progress: bool = True,
    threads: int | None = None,
) -> dict[Path, list[dict]]:
    """Runs every distinct entry; returns records by run directory (relative to `out`)."""
    checks.integer("workers", workers, 1, 1024)
    if threads is not None:
        checks.integer("threads", threads, 1, 1024)
    if executor is None and scheduler is None:
        _check_devices(entries)
    out = prepare_folder(Path(out))
    units = plan_units(entries, workers if executor is None else max(workers, 2))
    queue = _progress_queue() if progress and executor is None and scheduler is None and workers > 1 else None
    release: Callable[[], None] = lambda: None  # noqa: E731
    if executor is None:
        executor, release = executor_for(workers, scheduler, queue)
    if not threads:  # in this process: its own torch setting (a notebook's one); workers share the cores
        import torch

        threads = torch.get_num_threads() if executor is None else default_threads(workers)
    board = Board(sum(e.settings.epochs for unit in units for e in unit), len(units), progress)
    try:
        outputs = _run_units(units, out, threads, executor, board, queue)
    finally:
        board.close()
        release()
    return {entry.directory(Path(".")): records for output in outputs for entry, records in output}


def _progress_queue() -> object:
    """The queue worker processes report progress through (spawned like the workers)."""
    import multiprocessing

    return multiprocessing.get_context("spawn").Queue()


def _run_units(units: Sequence[Sequence[RunEntry]], out: Path, threads: int, executor: concurrent.futures.Executor | None,
               board: Board, queue: object) -> list:
    """Every unit's output, run here (each group reporting to `board`) or on `executor` (local
    workers reporting through `queue`, drawn here as they come)."""
    if executor is None:
        return [run_unit(unit, str(out), threads, progress=board.sink(i) if board.enabled else False)
                for i, unit in enumerate(units)]
    futures = [executor.submit(run_unit, unit, str(out), threads, queue is not None, i) for i, unit in enumerate(units)]
    outputs, pending = [], set(futures)
    try:
        while pending:
            done, pending = concurrent.futures.wait(pending, timeout=0.5, return_when=concurrent.futures.FIRST_COMPLETED)
            _drain(queue, board)
            outputs += [future.result() for future in done]
    except concurrent.futures.process.BrokenProcessPool as err:
        raise WorkerDied(f"a worker process died (killed, or out of memory) while running {out}; every finished "
                         "DAgger epoch is kept: rerun the same command to resume exactly") from err
    except ValueError as err:
        if isinstance(executor, concurrent.futures.ProcessPoolExecutor):  # local workers share this path
            raise
        hint = " (a plugin must be importable where the workers run: install it there, or start them from the " \
               "folder that holds it)" if isinstance(err, plugins.NotImportable) else ""
        raise ValueError(f"on a Dask worker: {err}{hint}") from err
    except concurrent.futures.CancelledError as err:  # a Dask executor's futures, when its scheduler is gone
        raise SchedulerLost(f"lost the Dask scheduler while running {out} (its work was cancelled); every finished "
                            "DAgger epoch is kept: start the scheduler and workers again and rerun the same command "
                            "to resume") from err
    except KeyboardInterrupt:  # local workers ignore Ctrl-C (so print nothing): end them; saved epochs are atomic
        for process in list((getattr(executor, "_processes", None) or {}).values()):
            process.terminate()
        raise
    return outputs


def _drain(queue: object, board: Board) -> None:
    """Applies the progress messages the workers have sent so far."""
    import queue as queues

    while queue is not None:
        try:
            group, message = queue.get_nowait()
        except queues.Empty:
            return
        board.receive(group, message)


def tidy_rows(entries: Sequence[RunEntry], results: Mapping[Path, list[dict]]) -> list[dict]:
    """The tidy table's rows of finished runs (`execute`'s results): one per (figure, rule
    setting, seed, epoch). `output_rows` reads them back from a folder."""
    rows = []
    for e in entries:
        ident = identity_columns(e.rule, e.rule_params, e.settings.novice, e.seed)
        for record in results[e.directory(Path("."))]:
            rows.append({"figure": e.figure, **ident, **{k: v for k, v in record.items() if k != "unit_seconds"},
                         "setting": e.key(), "task": e.task})
    return rows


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
        from dropdagger.plotting import plot_results

        plot_results(table, out / "figures", presets={p.get("figure", "custom"): p for p in presets})
    return table

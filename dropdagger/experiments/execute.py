"""Running groups of runs: in this process, in local worker processes or on a Dask cluster,
with what a user is told when a worker, the scheduler or Ctrl-C stops them (finished epochs kept)."""

from __future__ import annotations

import concurrent.futures
import concurrent.futures.process
import contextlib
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

from dropdagger.experiments.plan import plan_units
from dropdagger.loop.dagger import run_group
from dropdagger.loop.runs import prepare_folder
from dropdagger.presets import RunEntry
from dropdagger.tasks import plugins
from dropdagger.util import checks
from dropdagger.util.progress import Board, Sink, reporting_to


class Stopped(RuntimeError):
    """A sweep stopped by what runs it, not by its settings (its finished epochs are kept)."""


class WorkerDied(Stopped):
    """A worker process of `reproduce --workers N` ended abruptly."""


class SchedulerLost(Stopped):
    """The Dask scheduler of `reproduce --scheduler` went away mid-sweep."""


def expert_for(task: str, task_kwargs: Mapping, options: Mapping = ()):
    """The expert of `task` with its parameters and the preset's [expert] settings."""
    from dropdagger import experts
    from dropdagger.loop.environments import TaskFactory, env_factory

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
    from dropdagger.util.threads import torch_threads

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


def _die_with_parent(parent: int, queue: object = None) -> None:
    """Worker initialiser: the worker gets SIGTERM when its parent dies (Linux), so a killed
    `reproduce` leaves no orphans racing with a rerun; a parent already gone ends it now.
    Its groups' bars report to `queue` (the parent draws them)."""
    import ctypes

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
        client = _connect(Client, scheduler)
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


CONNECT_SECONDS = 20.0
"""How long a Dask scheduler has to answer, handshake included (the client's own timeout, 10 s,
covers the connection alone: a server of another kind that accepts it never answers)."""


def _connect(client_class: type, scheduler: str) -> object:
    """A Dask client of `scheduler`, or one line saying why there is none.

    Raises:
      ValueError: where the address is wrong, nothing answers, or what answers is no scheduler.
    """
    answer: dict = {}

    def connect() -> None:
        try:
            answer["client"] = client_class(scheduler, timeout="10s")
        except Exception as err:  # noqa: BLE001 - distributed raises many kinds for a bad address
            answer["error"] = err

    thread = threading.Thread(target=connect, name="dask-connect", daemon=True)
    thread.start()
    thread.join(CONNECT_SECONDS)
    advice = "check the address (e.g. tcp://host:8786) and that the scheduler runs"
    if thread.is_alive():
        raise ValueError(f"the Dask scheduler at {scheduler!r} did not answer within {CONNECT_SECONDS:.0f} s "
                         f"(does something else listen there?); {advice}")
    if "error" in answer:
        err = answer["error"]
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r} ({message}); {advice}") from err
    return answer["client"]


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
    with _workers_start_deaf(executor):
        futures = [executor.submit(run_unit, unit, str(out), threads, queue is not None, i)
                   for i, unit in enumerate(units)]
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


@contextlib.contextmanager
def _workers_start_deaf(executor: concurrent.futures.Executor) -> Iterator[None]:
    """While local workers are started (in `submit`): Ctrl-C ignored here, which each worker
    inherits from its first instruction, so one still importing when Ctrl-C comes prints no
    traceback (the parent ends them); the parent's own handling is back once they run."""
    local = isinstance(executor, concurrent.futures.ProcessPoolExecutor)
    if not local or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _drain(queue: object, board: Board) -> None:
    """Applies the progress messages the workers have sent so far."""
    import queue as queues

    while queue is not None:
        try:
            group, message = queue.get_nowait()
        except queues.Empty:
            return
        board.receive(group, message)

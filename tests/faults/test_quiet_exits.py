"""Quiet exits: SIGTERM or Ctrl-C to `reproduce --workers 2`, or a worker killed, ends the command
with the package's one exit line and nothing after it (no multiprocessing or resource-tracker
warning, no traceback), the workers gone with it (resuming after such an end is tested in
tests/test_reliability.py)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPRODUCE = ["reproduce", "fig5", "--quick", "--workers", "2", "--seeds", "0"]
NOISE = ("resource_tracker", "leaked", "Traceback", "Warning")


def _start(out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dropdagger.cli", *REPRODUCE, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _first_epoch(out: Path, process: subprocess.Popen, timeout: float = 240.0) -> None:
    """Waits until a run has saved its first epoch (the workers are busy with the next)."""
    deadline = time.monotonic() + timeout
    while not list(out.glob("runs/*/*/seed0/checkpoint.pt")):
        assert process.poll() is None and time.monotonic() < deadline, "the command ended before any epoch was saved"
        time.sleep(0.2)


def _workers(parent: int) -> list[int]:
    """The worker processes of `parent` (spawned: `multiprocessing.spawn` in their command line)."""
    found = subprocess.run(["pgrep", "-P", str(parent), "-f", "multiprocessing.spawn"], capture_output=True, text=True)
    return [int(pid) for pid in found.stdout.split()]


def _last_line(stderr: str) -> str:
    """The last line a terminal shows (a progress bar's redraws apart)."""
    return [line for line in stderr.replace("\r", "\n").splitlines() if line.strip()][-1]


@pytest.mark.parametrize("how, code, said", [
    (signal.SIGTERM, 143, "dropdagger reproduce: terminated; finished DAgger epochs are kept"),
    (signal.SIGINT, 130, "dropdagger reproduce: interrupted; finished DAgger epochs are kept"),
    ("worker", 2, "dropdagger reproduce: error: a worker process died"),
])
def test_an_ended_command_says_one_line_and_nothing_after(tmp_path: Path, how, code: int, said: str) -> None:
    process = _start(tmp_path)
    try:
        _first_epoch(tmp_path, process)
        if how == "worker":
            os.kill(_workers(process.pid)[0], signal.SIGKILL)
        else:
            os.kill(process.pid, how)
        _, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == code, stderr[-2000:]
    assert _last_line(stderr).startswith(said), stderr[-2000:]
    assert not any(word in stderr for word in NOISE), stderr[-2000:]
    time.sleep(0.5)  # the workers' exits are the parent's; none is left behind
    assert _workers(process.pid) == []


LEAK = ("import multiprocessing, os; lock = multiprocessing.get_context('spawn').Lock(); "
        "os._exit(0)")  # a semaphore its process never released, as a worker ended by a signal leaves


@pytest.mark.parametrize("quiet", [False, True])
def test_the_resource_trackers_warning_is_silenced_for_a_commands_processes(quiet: bool) -> None:
    from dropdagger.cli import TRACKER_QUIET

    env = {**os.environ, "PYTHONWARNINGS": TRACKER_QUIET if quiet else ""}
    result = subprocess.run([sys.executable, "-c", LEAK], capture_output=True, text=True, env=env, timeout=60)
    assert ("leaked semaphore" in result.stderr) is not quiet, result.stderr


def _sigint_handler() -> object:
    return signal.getsignal(signal.SIGINT)


def test_local_workers_start_with_ctrl_c_ignored() -> None:
    """A worker still importing when Ctrl-C comes prints no traceback: it was started ignoring it."""
    import concurrent.futures
    import multiprocessing

    from dropdagger.experiments.execute import _workers_start_deaf

    for deaf in (True, False):
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            with _workers_start_deaf(pool) if deaf else contextlib.nullcontext():
                future = pool.submit(_sigint_handler)
            assert (future.result(timeout=120) == signal.SIG_IGN) is deaf
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler

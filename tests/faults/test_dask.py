"""Dask as a user meets it: a `dask scheduler` and two `dask worker` processes on this machine.
A sweep's table on the cluster equals a local run's row for row (timing columns aside); a worker
killed mid-sweep is replaced and its work redone, with the same table; a scheduler killed
mid-sweep ends the command with one line, and the rerun on a new cluster resumes to the same
table."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from test_signal_storms import _tables  # noqa: E402 - a sibling module (pytest puts this folder on the path)

SWEEP = ["reproduce", "fig5", "--quick", "--seeds", "0", "--set", "dagger.epochs=2", "--quiet"]


def _cli(args: list[str], out: Path, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dropdagger.cli", *args, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


@contextlib.contextmanager
def cluster(folder: Path) -> Iterator[tuple[str, subprocess.Popen, list[subprocess.Popen]]]:
    """A scheduler and two one-thread workers (each under its nanny, which restarts it); yields
    the scheduler's address and the processes. Workers give up 10 s after losing the scheduler."""
    folder.mkdir(parents=True, exist_ok=True)
    info = folder / "scheduler.json"
    info.unlink(missing_ok=True)
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--scheduler-file", str(info),
                                  "--port", "0", "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = []
    try:
        deadline = time.monotonic() + 60
        while not info.exists() or not info.read_text().strip():
            assert time.monotonic() < deadline and scheduler.poll() is None, "the scheduler did not start"
            time.sleep(0.2)
        for _ in range(2):
            workers.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                                             str(info), "--nthreads", "1", "--death-timeout", "10", "--no-dashboard"],
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = json.loads(info.read_text())["address"]
        _wait_for_workers(address, 2)
        yield address, scheduler, workers
    finally:
        for process in (*workers, scheduler):
            process.kill()
            process.wait(timeout=30)


def _wait_for_workers(address: str, count: int) -> None:
    from distributed import Client

    with Client(address, timeout="30s") as client:
        client.wait_for_workers(count, timeout=60)


def _worker_pids(address: str) -> list[int]:
    from distributed import Client

    with Client(address, timeout="30s") as client:
        return list(client.run(os.getpid).values())


def _first_epoch(out: Path, process: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not list(out.glob("runs/*/*/seed0/checkpoint.pt")):
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()[1][-2000:]
        time.sleep(0.2)


@pytest.fixture(scope="module")
def local_table(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("local")
    process = _cli(SWEEP, out)
    _, stderr = process.communicate(timeout=600)
    assert process.returncode == 0, stderr[-2000:]
    return _tables(out)


def test_a_sweep_on_dask_equals_the_local_one_even_when_a_worker_dies(tmp_path: Path, local_table: dict) -> None:
    with cluster(tmp_path / "cluster") as (address, _, _):
        calm = _cli([*SWEEP, "--scheduler", address], tmp_path / "calm")
        _, stderr = calm.communicate(timeout=600)
        assert calm.returncode == 0, stderr[-2000:]
        assert _tables(tmp_path / "calm") == local_table

        hit = _cli([*SWEEP, "--scheduler", address], tmp_path / "hit")
        _first_epoch(tmp_path / "hit", hit)
        os.kill(_worker_pids(address)[0], signal.SIGKILL)  # its nanny starts another; Dask reruns its task
        _, stderr = hit.communicate(timeout=600)
        assert hit.returncode == 0, stderr[-2000:]
        assert _tables(tmp_path / "hit") == local_table


def test_a_lost_scheduler_is_one_line_and_the_rerun_resumes(tmp_path: Path, local_table: dict) -> None:
    out = tmp_path / "sweep"
    with cluster(tmp_path / "first") as (address, scheduler, _):
        process = _cli([*SWEEP, "--scheduler", address], out)
        _first_epoch(out, process)
        scheduler.send_signal(signal.SIGKILL)
        _, stderr = process.communicate(timeout=120)
    assert process.returncode == 2 and "Traceback" not in stderr, stderr[-2000:]
    last = [line for line in stderr.replace("\r", "\n").splitlines() if line.strip()][-1]
    assert last.startswith("dropdagger reproduce: error: lost the Dask scheduler"), last
    with cluster(tmp_path / "second") as (address, _, _):
        rerun = _cli([*SWEEP, "--scheduler", address], out)
        _, stderr = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, stderr[-2000:]
    assert _tables(out) == local_table


RULE = '''
import dataclasses
from typing import ClassVar

from dropdagger import rules


@dataclasses.dataclass
class Never(rules.DecisionRule):
    id: ClassVar[str] = "never"

    def novice_acts(self, q):
        return q.expert_action[:, 0] != q.expert_action[:, 0]
'''


def test_a_plugin_the_workers_cannot_import_is_named_with_where(tmp_path: Path) -> None:
    """The client imports a rule from its folder; the workers, started elsewhere, cannot."""
    here = tmp_path / "course"
    here.mkdir()
    (here / "lab_rules.py").write_text(RULE)
    (here / "never.toml").write_text('figure = "never"\ntask = "dubins_room/exit"\n[[runs]]\nrule = "lab_rules:Never"\n')
    with cluster(tmp_path / "cluster") as (address, _, _):
        process = _cli([*SWEEP[:1], str(here / "never.toml"), *SWEEP[2:], "--scheduler", address], tmp_path / "out",
                       cwd=here)
        _, stderr = process.communicate(timeout=300)
    last = [line for line in stderr.replace("\r", "\n").splitlines() if line.strip()][-1]
    assert process.returncode == 2 and "Traceback" not in stderr, stderr[-2000:]
    assert last.startswith("dropdagger reproduce: error: on a Dask worker: rule 'lab_rules:Never': cannot import "
                           "'lab_rules'") and "importable where the workers run" in last, last


@pytest.mark.parametrize("address, said", [
    ("tcp://127.0.0.1:{port}", "did not answer within 20 s (does something else listen there?)"),
    ("tls://127.0.0.1:{port}", "cannot reach the Dask scheduler at 'tls://"),
])
def test_an_address_where_no_scheduler_answers_is_one_line(tmp_path: Path, address: str, said: str) -> None:
    """Something else listens there (an HTTP server accepts the connection and never answers the
    handshake), or the address asks for TLS without a configuration: one line, no hang."""
    server = subprocess.Popen([sys.executable, "-m", "http.server", "0", "--bind", "127.0.0.1"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        port = server.stdout.readline().split("port ")[1].split()[0]
        tic = time.monotonic()
        process = _cli([*SWEEP, "--scheduler", address.format(port=port)], tmp_path / "out")
        _, stderr = process.communicate(timeout=120)
        assert time.monotonic() - tic < 90
    finally:
        server.kill()
        server.wait(timeout=30)
    lines = stderr.strip().splitlines()
    assert process.returncode == 2 and len(lines) == 1 and said in lines[0], stderr

"""Storms of signals: SIGKILL, SIGTERM and SIGINT at random moments (a fixed seed) to `run` and to
`reproduce --workers 2`, each followed by the next attempt, then a rerun to the end: nothing
already computed is lost or doubled, and the final table equals an uninterrupted run's (timing
columns aside)."""

from __future__ import annotations

import csv
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

RUN = ["run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--quick", "--epochs", "4",
       "--episodes", "3", "--eval-episodes", "2", "--quiet"]
REPRODUCE = ["reproduce", "fig5", "--quick", "--workers", "2", "--seeds", "0", "--set", "dagger.epochs=2", "--quiet"]
SIGNALS = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)
TIMINGS = ("time_", "wall", "unit_seconds")


def _command(args: list[str], out: Path) -> list[str]:
    return [sys.executable, "-m", "dropdagger.cli", *args, "--out", str(out)]


def _rows(path: Path) -> list[dict]:
    with open(path) as handle:
        return [{k: v for k, v in row.items() if not k.startswith(TIMINGS)} for row in csv.DictReader(handle)]


def _tables(out: Path) -> dict[str, list[dict]]:
    """Every run's own table, and the merged one where `reproduce` wrote it."""
    paths = sorted(out.glob("runs/*/*/seed*/results.csv")) + sorted(out.glob("results.csv"))
    return {str(p.relative_to(out)): _rows(p) for p in paths}


def _storm(args: list[str], out: Path, kills: int, seed: int) -> list[tuple[str, float, int]]:
    """Starts the command `kills` times, each time sending a random signal after a random delay;
    returns (signal, delay, exit status) of each attempt."""
    rng = random.Random(seed)
    attempts = []
    for _ in range(kills):
        how, delay = rng.choice(SIGNALS), rng.uniform(1.0, 9.0)
        process = subprocess.Popen(_command(args, out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        if process.poll() is None:
            process.send_signal(how)
        _, stderr = process.communicate(timeout=180)
        assert "Traceback" not in stderr, stderr[-2000:]
        attempts.append((how.name, round(delay, 2), process.returncode))
    return attempts


@pytest.mark.parametrize("args, kills", [(RUN, 5), (REPRODUCE, 4)], ids=["run", "reproduce_workers2"])
def test_a_storm_of_signals_then_a_rerun_gives_the_uninterrupted_table(tmp_path: Path, args: list[str],
                                                                       kills: int) -> None:
    reference = tmp_path / "reference"
    subprocess.run(_command(args, reference), check=True, capture_output=True, timeout=600)
    stormed = tmp_path / "stormed"
    attempts = _storm(args, stormed, kills, seed=len(args))
    assert sum(code != 0 for *_, code in attempts) >= 2, attempts  # the storm hit runs in progress
    final = subprocess.run(_command(args, stormed), capture_output=True, text=True, timeout=600)
    assert final.returncode == 0, (attempts, final.stderr[-2000:])
    assert _tables(stormed) == _tables(reference), attempts

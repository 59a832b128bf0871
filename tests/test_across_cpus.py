"""What carries across CPUs: a committed table computed on one machine, rerun here, agrees in
its statistics (docs/trust.md: the numbers are exact only on the same CPU and libraries)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dropdagger import experiments
from dropdagger.presets import load_preset, resolve
from dropdagger.util.tables import read_results

ROOT = Path(__file__).resolve().parent.parent
TABLE = ROOT / "docs" / "results" / "tradeoff_dubins" / "results.csv"


def _seed_means(rows: list[dict], metric: str, first_epoch: int) -> dict[int, float]:
    """Each seed's mean of `metric` over epochs >= first_epoch."""
    seeds = sorted({int(r["seed"]) for r in rows})
    return {s: float(np.mean([float(r[metric]) for r in rows if int(r["seed"]) == s and int(r["epoch"]) >= first_epoch]))
            for s in seeds}


@pytest.mark.slow  # two full-size runs: minutes
def test_a_seed_rerun_here_lies_within_the_committed_seed_spread(tmp_path: Path) -> None:
    """Seed 0 of the committed 20-seed trade-off table (BehaviorCloning and DropoutDAgger at
    p = 0.99), rerun at its full size on this machine: each rule's safety (mean over epochs) and
    learning (over epochs >= 1) lie within 3 standard deviations of the 20 committed seeds' mean
    (on the CPU that made the table, they are its seed-0 numbers exactly)."""
    committed = read_results(TABLE)
    chosen = [e for e in resolve(load_preset("tradeoff_dubins"), [0])
              if e.rule == "behavior_cloning" or (e.rule == "dropout_dagger" and e.rule_params.get("p") == 0.99)]
    assert len(chosen) == 2
    results = experiments.execute(chosen, tmp_path, progress=False)
    for entry in chosen:
        ours = results[entry.directory(Path("."))]
        theirs = [r for r in committed if r["rule"] == entry.rule
                  and (entry.rule != "dropout_dagger" or float(r["p"]) == 0.99)]
        assert len({int(r["seed"]) for r in theirs}) == 20
        for metric, first in (("safety_return", 0), ("learning_return", 1)):
            spread = np.array(list(_seed_means(theirs, metric, first).values()))
            mine = _seed_means([{**r, "seed": 0} for r in ours], metric, first)[0]
            assert abs(mine - spread.mean()) <= 3 * spread.std(ddof=1) + 1e-9, (entry.rule, metric, mine, spread)

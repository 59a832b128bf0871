"""Wall time of one seed of a reproduction, by task, from the phase times its runs recorded.

A task's runs (one group) run one after another in one process, except training, which is
batched across the group and recorded as each run's share; so the group's time is the sum
of its runs' phase times. Usage: python scripts/wall_time.py results/paper [SEED]
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

from dropdagger.util.tables import read_csv

PHASES = ("time_rollout", "time_label", "time_train", "time_eval")


def main(out: str, seed: int = 1) -> None:
    totals: dict[str, dict[str, float]] = defaultdict(lambda: dict.fromkeys(PHASES, 0.0))
    for path in sorted(Path(out).glob(f"runs/*/*/seed{seed}/results.csv")):
        task = path.parent.parent.parent.name
        for row in read_csv(path):
            for phase in PHASES:
                totals[task][phase] += float(row[phase])
    print(f"| task (seed {seed}) | " + " | ".join(p.removeprefix("time_") for p in PHASES) + " | total (min) |")
    print("|---|" + "---|" * (len(PHASES) + 1))
    for task, phases in totals.items():
        cells = " | ".join(f"{phases[p] / 60:.1f}" for p in PHASES)
        print(f"| {task} | {cells} | {sum(phases.values()) / 60:.1f} |")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1)

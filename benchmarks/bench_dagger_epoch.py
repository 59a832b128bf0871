"""One full DAgger epoch at the paper's settings on each task, split by phase.

    python benchmarks/bench_dagger_epoch.py [--tasks dubins_room/exit half_cheetah/run]

DropoutDAgger (tau 0.3, p 0.6, N 50, d 0.05), 50 combined episodes, 50 novice-alone
episodes, 100 training epochs of minibatch 32, one torch thread. Epoch 0 trains on the 50
episodes just collected; the printed `at epoch 9` line extrapolates the training time to the
last epoch's dataset (10x), since training cost grows linearly with the data.
"""

from __future__ import annotations

import argparse
import time

import torch

from dropdagger import experts, rules
from dropdagger.loop import dagger
from dropdagger.loop.dagger import DaggerConfig, env_factory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tasks", nargs="+", default=["dubins_room/exit", "half_cheetah/run"])
    parser.add_argument("--frame-skip", type=int, default=5, help="half_cheetah's frame_skip (the default)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{'task':20s}{'rollout':>9s}{'label':>8s}{'train':>8s}{'eval':>8s}{'total':>8s}   steps  dataset  s/step(train)")
    for task in args.tasks:
        kwargs = {"frame_skip": args.frame_skip} if task.startswith("half_cheetah") else {}
        expert = experts.load(task.split("/")[0], env=env_factory(task, kwargs)(random=0))
        tic = time.perf_counter()
        (record,) = dagger.run(task, expert, rules.DropoutDAgger(), DaggerConfig(epochs=1, task_kwargs=kwargs), seed=0)
        total = time.perf_counter() - tic
        steps = record["dataset_size"] / 32 * 100
        print(f"{task:20s}{record['time_rollout']:9.1f}{record['time_label']:8.1f}{record['time_train']:8.1f}"
              f"{record['time_eval']:8.1f}{total:8.1f}   {record['combined_steps']:5d}  {record['dataset_size']:7d}"
              f"  {record['time_train'] / steps * 1e6:6.0f} us")


if __name__ == "__main__":
    main()

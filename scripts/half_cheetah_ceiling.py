"""How much return can 100 steps of HalfCheetah give at all? An open-loop upper estimate.

    python scripts/half_cheetah_ceiling.py [--frame-skip 1] [--block 2] [--samples 400]

The cross-entropy method searches open-loop action sequences (piecewise constant over
`block` steps) for the highest total return of one seeded episode of `half_cheetah/run`,
knowing the start state exactly, which no policy does. Its best return estimates the
ceiling that any policy's return on that start can approach. Used by docs/experts.md: with
one 0.01 s physics step per control step (the task's frame_skip=1, a reading of rllab's timing),
the ceiling is near 190, far below the paper's expert's 400.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dropdagger import tasks


def episode_return(env, seed: int, actions: np.ndarray) -> float:
    env.task.random.seed(seed)
    env.reset()
    return float(sum(env.step(a).reward for a in actions))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frame-skip", type=int, default=1)
    parser.add_argument("--block", type=int, default=2, help="steps each searched action is held")
    parser.add_argument("--samples", type=int, default=400)
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0, help="the episode's seed")
    args = parser.parse_args()
    env = tasks.load("half_cheetah", "run", task_kwargs={"random": args.seed, "frame_skip": args.frame_skip})
    blocks, elite = 100 // args.block, max(2, args.samples // 10)
    rng = np.random.default_rng(0)
    mean, std = np.zeros((blocks, 6)), np.full((blocks, 6), 0.8)
    best, tic = -np.inf, time.perf_counter()
    for iteration in range(args.iterations):
        candidates = np.clip(mean + std * rng.normal(size=(args.samples, blocks, 6)), -1, 1)
        returns = np.array([episode_return(env, args.seed, np.repeat(c, args.block, 0)) for c in candidates])
        top = candidates[np.argsort(returns)[-elite:]]
        mean, std = 0.7 * top.mean(0) + 0.3 * mean, 0.7 * top.std(0) + 0.3 * std + 0.02
        best = max(best, returns.max())
        if iteration % 20 == 0 or iteration == args.iterations - 1:
            print(f"iteration {iteration:4d}  best so far {best:7.1f}  ({time.perf_counter() - tic:5.0f} s)", flush=True)
    print(f"open-loop ceiling estimate, frame_skip {args.frame_skip}, seed {args.seed}: {best:.1f}")


if __name__ == "__main__":
    main()

"""`tasks.load_batch` against single environments stepped in a Python loop, and the physics floor.

    python benchmarks/bench_batch.py [--envs 32] [--steps 300] [--repeats 3]

For each task: `--envs` environments stepped `--steps` times with the same random actions,
as one `load_batch` and as that many `load` environments in a loop (dm_control's own reset
after an episode ends, resets included in both), best of `--repeats` interleaved runs; and
the floor a step cannot go under: the room's 100-ray compiled scan plus a pymunk space step,
HalfCheetah's five raw `mujoco.mj_step`. Targets: at least 5x (room) and 3x (HalfCheetah)
the loop's env steps/s, and within 3x of the floor per env step. Times are this process's
CPU time (`time.process_time`; everything here runs on one thread), which other processes on
a shared machine disturb far less than wall-clock time.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from dropdagger import tasks  # noqa: E402


def seconds_per_env_step(step: Callable[[np.ndarray], object], actions: np.ndarray) -> float:
    """Seconds per env step of `step` called once per row of `actions` ((steps, envs, ...))."""
    tic = time.process_time()
    for row in actions:
        step(row)
    return (time.process_time() - tic) / actions.shape[0] / actions.shape[1]


def compare(domain: str, task: str, envs: int, steps: int, repeats: int) -> tuple[float, float]:
    """Best seconds per env step of a batch and of single environments in a loop, interleaved."""
    batch = tasks.load_batch(domain, task, envs, seeds=range(envs))
    singles = [tasks.load(domain, task, task_kwargs={"random": i}) for i in range(envs)]
    spec = batch.action_spec()
    actions = np.random.default_rng(0).uniform(spec.minimum, spec.maximum, (steps, envs, *spec.shape))
    batch.reset()
    for env in singles:
        env.reset()

    def loop(row: np.ndarray) -> None:
        for env, action in zip(singles, row):
            env.step(action)

    best_batch = best_loop = np.inf
    for _ in range(repeats):
        best_batch = min(best_batch, seconds_per_env_step(batch.step, actions))
        best_loop = min(best_loop, seconds_per_env_step(loop, actions))
    return best_batch, best_loop


def per_call(fn: Callable[[], object], calls: int) -> float:
    """Best mean seconds per call of `fn` over 3 runs of `calls` calls."""
    fn()
    best = np.inf
    for _ in range(3):
        tic = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.process_time() - tic) / calls)
    return best


def room_floor(calls: int) -> float:
    """The compiled 100-ray scan plus one pymunk space step, from one room mid-episode."""
    physics = tasks.load("dubins_room", "exit", task_kwargs={"random": 0}).physics
    physics.set_pose(30.0, 40.0, 0.3)
    return per_call(physics.lidar, calls) + per_call(lambda: physics._space.step(0.1), calls)


def cheetah_floor(calls: int) -> float:
    """Five raw `mujoco.mj_step` (one control step at frame_skip 5) with random controls."""
    physics = tasks.load("half_cheetah", "run", task_kwargs={"random": 0}).physics
    model, data = physics.model.ptr, physics.data.ptr
    controls = iter(np.random.default_rng(0).uniform(-1, 1, (4 * calls + 1, 6)))

    def step() -> None:
        data.ctrl[:] = next(controls)
        mujoco.mj_step(model, data, 5)

    return per_call(step, calls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=300, help="batch steps per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = [("dubins_room/exit", 5.0, room_floor, ("dubins_room", "exit")),
            ("half_cheetah/run", 3.0, cheetah_floor, ("half_cheetah", "run")),
            ("half_cheetah/run_noisy", 3.0, cheetah_floor, ("half_cheetah", "run_noisy"))]
    print(f"{args.envs} environments, {args.steps} steps, best of {args.repeats}; CPU us per env step")
    print(f"{'task':<24}{'batch':>9}{'loop':>9}{'floor':>9}{'speed-up':>10}{'target':>8}{'vs floor':>10}"
          f"{'loop/floor':>12}")
    for name, target, floor, (domain, task) in rows:
        batch, loop = compare(domain, task, args.envs, args.steps, args.repeats)
        least = floor(2000)
        print(f"{name:<24}{batch * 1e6:>9.1f}{loop * 1e6:>9.1f}{least * 1e6:>9.1f}{loop / batch:>9.1f}x"
              f"{target:>7.0f}x{batch / least:>9.2f}x{loop / least:>11.1f}x")
    print("targets: speed-up >= target, vs floor <= 3x; loop/floor bounds the speed-up a batch at the floor gets")


if __name__ == "__main__":
    main()

"""Timings of the Dubins room on one core: lidar scan, pymunk step, expert labels, whole env steps.

    python benchmarks/bench_dubins_room.py [--steps 20000]

Target: >= 1500 env steps/s through the dm_env API with the 100-ray lidar, resets included.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from dropdagger import tasks  # noqa: E402
from dropdagger.experts import dubins  # noqa: E402
from dropdagger.experts.dubins import DubinsExpert  # noqa: E402
from dropdagger.tasks.room import Physics, noisy_lidar  # noqa: E402


def per_call(fn: Callable[[], object], seconds: float = 1.0) -> float:
    """Mean seconds per call of `fn`, over repeats filling about `seconds` (best of 3)."""
    fn()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds / 10:
        fn()
        n += 1
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(3 * n):
            fn()
        best = min(best, (time.perf_counter() - start) / (3 * n))
    return best


def env_steps_per_second(n_steps: int, n_rays: int, zero_actions: bool) -> tuple[float, int]:
    """Env steps per second through reset/step, random or zero actions; and episodes run."""
    env = tasks.load("dubins_room", "exit", task_kwargs={"random": 0, "n_rays": n_rays})
    random = np.random.RandomState(0)
    spec = env.action_spec()
    actions = (
        np.zeros((n_steps, 1))
        if zero_actions
        else random.uniform(spec.minimum, spec.maximum, (n_steps, 1))
    )
    episodes, start = 0, time.perf_counter()
    env.reset()
    for action in actions:
        if env.step(action).last():
            episodes += 1
    return n_steps / (time.perf_counter() - start), episodes


def expert_rows(env) -> list[tuple[str, float]]:
    """The expert labelling 50 poses at once (as the loop asks it), with the compiled wall
    check and with its numpy twin; per pose."""
    expert = DubinsExpert.for_task(env)
    random = np.random.default_rng(0)
    poses = np.stack([random.uniform(5, 95, 50), random.uniform(5, 95, 50), random.uniform(-np.pi, np.pi, 50)], -1)
    compiled = per_call(lambda: expert.batch({"pose": poses})) / 50
    saved = dubins._clearance_kernel
    dubins._clearance_kernel = lambda: None
    try:
        in_numpy = per_call(lambda: expert.batch({"pose": poses})) / 50
    finally:
        dubins._clearance_kernel = saved
    return [("expert label per pose, batch of 50, compiled check", compiled),
            ("  the same with the numpy check", in_numpy)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="env steps per throughput run")
    args = parser.parse_args()

    env = tasks.load("dubins_room", "exit", task_kwargs={"random": 0})
    env.reset()
    physics, task = env.physics, env.task
    physics.set_pose(30.0, 40.0, 0.3)
    physics.set_control(np.array([0.0]))
    x, y, heading = physics.pose()
    angles = physics.ray_angles + heading
    ends_x, ends_y = x + 100.0 * np.cos(angles), y + 100.0 * np.sin(angles)
    python = Physics(physics.config)  # the same room running its Python step and scan
    python._kernel = None
    python.set_pose(30.0, 40.0, 0.3)
    python.set_control(np.array([0.0]))
    noise = np.random.RandomState(0)
    rows = [
        ("lidar scan, 100 x cpSpaceSegmentQueryFirst from C", per_call(physics.lidar)),
        ("  the same calls from a Python loop", per_call(lambda: physics.lidar_loop(x, y, ends_x, ends_y))),
        ("  same rays via Space.segment_query_first", per_call(physics.lidar_reference)),
        ("noisy scan, scan and noise in one C call", per_call(lambda: physics.noisy_lidar(10.0, 1.0, noise))),
        ("  noisy_lidar (numpy) on the compiled clean scan",
         per_call(lambda: noisy_lidar(physics.lidar(), 10.0, 1.0, 100.0, noise))),
        ("pymunk space.step alone", per_call(lambda: physics._space.step(0.1))),
        ("Physics.step: arc + pymunk step + sweep, from C",
         per_call(lambda: (physics.set_pose(30.0, 40.0, 0.3), physics.step()))),
        ("  the same chipmunk calls from Python",
         per_call(lambda: (python.set_pose(30.0, 40.0, 0.3), python.step()))),
        ("observation: noisy scan + pose", per_call(lambda: task.get_observation(physics))),
        ("render 240x320", per_call(physics.render)),
        *expert_rows(env),
    ]
    print(f"{'operation':<52} {'time':>12}")
    for name, seconds in rows:
        print(f"{name:<52} {seconds * 1e6:>9.1f} us")
    print()
    print(f"{'env steps/s (dm_env API, resets included)':<52} {'steps/s':>9} {'episodes':>9}")
    for n_rays in (100, 1):
        for zero in (False, True):
            rate, episodes = env_steps_per_second(args.steps, n_rays, zero)
            label = f"{n_rays} rays, {'zero' if zero else 'random'} actions"
            print(f"{label:<52} {rate:>9.0f} {episodes:>9d}")


if __name__ == "__main__":
    main()

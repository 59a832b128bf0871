"""HalfCheetah step cost through the dm_env API, beside dm_control's cheetah and raw MuJoCo.

    python benchmarks/bench_half_cheetah.py [--steps N]

All three at 100-step episodes with resets included and random actions, in one run:
  * tasks.load("half_cheetah", "run") (and run_noisy) at frame_skip=1, one physics step per step as dm_control's;
  * dm_control.suite.load("cheetah", "run") with time_limit = 1 s (100 steps of 0.01 s);
  * raw mujoco.mj_step on the same model (the limit).
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
from dm_control import suite

from dropdagger import tasks
from dropdagger.tasks import half_cheetah


def per_step_dm_env(env, steps: int) -> float:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, 6))
    timestep = env.reset()
    tic = time.perf_counter()
    for action in actions:
        timestep = env.reset() if timestep.last() else env.step(action)
    return (time.perf_counter() - tic) / steps


def per_step_raw(steps: int) -> float:
    model = mujoco.MjModel.from_xml_path(half_cheetah._MODEL_PATH)
    data = mujoco.MjData(model)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 6))
    tic = time.perf_counter()
    for i, action in enumerate(actions):
        if i % 100 == 0:
            mujoco.mj_resetData(model, data)
        data.ctrl[:] = action
        mujoco.mj_step(model, data)
    return (time.perf_counter() - tic) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    ours = min(per_step_dm_env(tasks.load("half_cheetah", "run", task_kwargs={"random": 0, "frame_skip": 1}), args.steps)
               for _ in range(args.repeats))
    noisy = min(per_step_dm_env(tasks.load("half_cheetah", "run_noisy", task_kwargs={"random": 0, "frame_skip": 1}), args.steps)
                for _ in range(args.repeats))
    theirs = min(per_step_dm_env(suite.load("cheetah", "run", task_kwargs={"random": 0, "time_limit": 1.0}),
                                 args.steps) for _ in range(args.repeats))
    raw = min(per_step_raw(args.steps) for _ in range(args.repeats))
    print(f"{'':32s}{'us/step':>10s}{'steps/s':>10s}{'vs dm_control':>15s}{'vs raw':>9s}")
    for name, t in [("half_cheetah/run (dm_env)", ours), ("half_cheetah/run_noisy (dm_env)", noisy),
                    ("dm_control cheetah/run (dm_env)", theirs), ("raw mujoco.mj_step", raw)]:
        print(f"{name:32s}{t * 1e6:10.1f}{1 / t:10.0f}{t / theirs:14.2f}x{t / raw:8.1f}x")
    print("target: half_cheetah/run at most 1.5x dm_control's cheetah/run per step")


if __name__ == "__main__":
    main()

"""How good is the Dubins room expert? Prints success rates, episode lengths, labelling time.

    python benchmarks/evaluate_dubins_expert.py [--episodes 1000] [--hard 500]

1. The task's own start distribution: seeds 0..episodes-1 via `tasks.load`.
2. Harder starts, the states a novice leads to: 3-6 m from a wall with any heading; the same
   facing the wall (within 45 degrees); anywhere at least 3 m from the walls facing away from
   the exit (within 45 degrees). Many wall-facing poses cannot be saved by any control: a
   full-rate turn is the quickest way to stop closing in on a wall (with turning radius R, a
   car heading at angle b to a wall's normal gets R (1 - sin b) closer while turning
   parallel), and once it points away from (or along) every wall within 2R + car_radius,
   it cannot hit them going straight. A pose is counted "doomed" when a full-rate turn in
   neither direction, run in the task's physics, gets it there without touching a wall; the
   script reports that fraction and the expert's success on the other poses.
3. Time to label 1000 poses in one batch, and one pose at a time, for poses uniform in the
   room (about 9% of them must crash, the slowest case) and from the start distribution.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dropdagger import tasks
from dropdagger.experts.dubins import DubinsExpert
from dropdagger.loop.rollout import drive
from dropdagger.tasks import dubins_room
from dropdagger.tasks.dubins_room import RoomConfig

_NEAR = (3.0, 6.0)  # distance band from the wall, metres
_END_MARGIN = 6.0  # keep near-wall poses this far from a wall's ends (no corner effects)


def near_wall_poses(
    config: RoomConfig, n: int, facing: bool, random: np.random.RandomState
) -> np.ndarray:
    """Poses (n, 3) 3-6 m from a wall, its ends at least 6 m away; facing it within 45 deg."""
    walls = np.array(config.walls)
    lengths = np.linalg.norm(walls[:, 1] - walls[:, 0], axis=-1) - 2 * _END_MARGIN
    centre = np.array([config.room_size / 2, config.room_size / 2])
    index = random.choice(len(walls), n, p=lengths / lengths.sum())
    a, b = walls[index, 0], walls[index, 1]
    direction = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=-1)
    normal *= np.sign(np.sum((centre - a) * normal, axis=-1, keepdims=True))  # into the room
    along = _END_MARGIN + random.uniform(0, 1, n) * lengths[index]
    distance = random.uniform(*_NEAR, n)
    points = a + along[:, None] * direction + distance[:, None] * normal
    if facing:
        towards = np.arctan2(-normal[:, 1], -normal[:, 0])
        heading = towards + random.uniform(-np.pi / 4, np.pi / 4, n)
    else:
        heading = random.uniform(-np.pi, np.pi, n)
    return np.column_stack([points, heading])


def doomed(env: object, pose: np.ndarray) -> bool:
    """Whether neither full-rate turn gets the car pointing away from the nearby walls
    before it touches one (see the module docstring); uses and resets `env`'s physics."""
    physics, config = env.physics, env.physics.config
    walls = np.array(config.walls)
    centre = np.full(2, config.room_size / 2)
    a, b = walls[:, 0], walls[:, 1]
    direction = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=-1)
    normal *= np.sign(np.sum((centre - a) * normal, axis=-1, keepdims=True))
    along = np.clip(np.sum((pose[:2] - a) * direction, axis=-1), 0, np.linalg.norm(b - a, axis=-1))
    near = np.linalg.norm(a + along[:, None] * direction - pose[:2], axis=-1)
    normal = normal[near < 2 * config.turning_radius + config.car_radius]
    turn_steps = int(np.ceil(2 * np.pi / (config.max_angular_velocity * config.control_timestep)))
    for sign in (1.0, -1.0):
        physics.set_pose(*pose)
        physics.set_control(np.array([sign * config.max_angular_velocity]))
        for _ in range(turn_steps):
            heading = physics.pose()[2]
            if np.all(normal @ np.array([np.cos(heading), np.sin(heading)]) >= 0):
                return False
            physics.step()
            if physics.crashed():
                break
    return True


def facing_away_poses(config: RoomConfig, n: int, random: np.random.RandomState) -> np.ndarray:
    """Poses (n, 3) >= 3 m from the walls, pointing away from the exit's centre (+-45 deg)."""
    points = random.uniform(_NEAR[0], config.room_size - _NEAR[0], (n, 2))
    away = points - np.array([config.room_size / 2, config.room_size])
    heading = np.arctan2(away[:, 1], away[:, 0]) + random.uniform(-np.pi / 4, np.pi / 4, n)
    return np.column_stack([points, heading])


def _report(name: str, returns: np.ndarray, steps: np.ndarray, seconds: float) -> None:
    print(
        f"{name:<28} n={len(returns):5d}  success {np.mean(returns == 1):7.2%}  "
        f"crash {np.mean(returns == -1):6.2%}  timeout {np.mean(returns == 0):6.2%}  "
        f"steps mean {steps.mean():6.1f} max {steps.max():4d}  ({seconds:.0f} s)"
    )


def _hard_set(name: str, expert: DubinsExpert, envs: list, poses: np.ndarray) -> None:
    start = time.perf_counter()
    returns, steps = drive(expert, envs, poses)
    _report(name, returns, steps, time.perf_counter() - start)
    lost = np.array([doomed(env, pose) for env, pose in zip(envs, poses)])
    print(
        f"{'':<28} doomed (no full-rate turn escapes) {np.mean(lost):6.2%}; success on the "
        f"rest {np.mean(returns[~lost] == 1):7.2%} of {np.sum(~lost)}"
    )
    failed = np.flatnonzero(~lost & (returns != 1))
    if len(failed):
        print(f"{'':<28} savable but lost: {np.round(poses[failed[:5]], 2).tolist()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--episodes", type=int, default=1000, help="starts from the task's distribution"
    )
    parser.add_argument("--hard", type=int, default=500, help="poses per hard set")
    args = parser.parse_args()

    envs = [
        tasks.load("dubins_room", "exit", task_kwargs={"random": s}) for s in range(args.episodes)
    ]
    expert = DubinsExpert.for_task(envs[0])
    limit = round(dubins_room.DEFAULT_TIME_LIMIT / expert.config.control_timestep)
    print(f"time limit: {limit} steps; expert goals (x, y, heading): {expert.goals.tolist()}")
    start = time.perf_counter()
    returns, steps = drive(expert, envs)
    _report("start distribution", returns, steps, time.perf_counter() - start)

    random = np.random.RandomState(0)
    config = expert.config
    hard_envs = envs[: args.hard] + [
        tasks.load("dubins_room", "exit", task_kwargs={"random": s})
        for s in range(len(envs), args.hard)
    ]
    for name, facing in (("near wall (3-6 m)", False), ("near wall, facing it", True)):
        _hard_set(name, expert, hard_envs, near_wall_poses(config, args.hard, facing, random))
    poses = facing_away_poses(config, args.hard, random)
    _hard_set("facing away from the exit", expert, hard_envs, poses)

    low, high = config.start_box
    for name, box in (("uniform in the room", (2.0, config.room_size - 2.0)),
                      ("from the start distribution", (low, high))):
        poses = np.column_stack(
            [random.uniform(*box, (1000, 2)), random.uniform(-np.pi, np.pi, 1000)]
        )
        times = []
        for _ in range(3):
            start = time.perf_counter()
            expert.batch({"pose": poses})
            times.append(time.perf_counter() - start)
        start = time.perf_counter()
        for pose in poses[:200]:
            expert({"pose": pose})
        single = (time.perf_counter() - start) / 200
        print(f"labelling 1000 poses {name}: {min(times) * 1e3:.0f} ms in one batch "
              f"(best of 3); one pose per call: {single * 1e3:.2f} ms")

if __name__ == "__main__":
    main()

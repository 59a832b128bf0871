"""The Dubins car in a walled room with one exit, seen through a noisy lidar (paper Table II).

A dm_control domain whose physics is pymunk, not MuJoCo (`tasks.room.Physics`, a
`control.Physics` subclass), so the room runs through the same `control.Environment`
(reset/step contract, time limit, discounts, specs) as HalfCheetah.

Observation keys:
  * ``lidar`` - the novice's view: `n_rays` ranges, ray 0 straight ahead, counter-clockwise,
    equally spaced over 360 degrees, cast from the car's centre up to `lidar_range` (no hit,
    e.g. through the exit: `lidar_range`). Noisy: x_hat = clip(z1 + (1 + z2) x, 0, L) with
    z1 ~ N(0, sigma_1^2) and z2 ~ N(0, sigma_2^2) (sigma_i are standard deviations),
    independent per ray and step (`noise_draw="scan"`: one pair per step, shared by the rays).
  * ``pose`` - the expert's view: exact (x, y, heading), heading in [-pi, pi).

Reward: +1 when the car's centre leaves through the exit, -1 when its disc overlaps a wall
(a crash wins over an exit in the same step), 0 otherwise. Both end the episode (discount 0);
the time limit truncates it (discount 1). Start: position uniform in the inner 60% square
(60 m x 60 m by default), heading uniform in [-pi, pi). Actions outside
[-max_angular_velocity, max_angular_velocity] are clipped; malformed ones raise `ValueError`.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import ClassVar

import numpy as np
from dm_control.rl import control
from dm_control.utils import containers
from dm_env import specs

from . import checks
from .actions import validate_action
from .base import Environment, ImitationTask, control_steps, environment_settings
from .lidar_noise import NOISE_DRAWS
from .room import Physics, RoomConfig, arc_step, noisy_lidar, wrap_angle

# Lidar noise: Table II gives sigma_1 = 10 m and sigma_2 = 10 m/m; sigma_2 = 10 sends about
# nine in ten readings to 0 or L, and the package's default is the value closest to the
# paper's published curves (docs: the reproduction report, "The sigma_2 question").
SIGMA_1 = 10.0
SIGMA_2 = 1.0
TABLE_II_SIGMA_2 = 10.0
# The Dubins expert's longest episode is 11.5 s (115 steps) over 10 000 starts of the start
# distribution, 12.8 s from 900 hard states (benchmarks/evaluate_dubins_expert.py): 30 s
# leaves more than twice that.
DEFAULT_TIME_LIMIT = 30.0

SUITE = containers.TaggedTasks()

__all__ = ["DubinsExit", "DubinsExitDiscrete", "Physics", "RoomConfig", "SIGMA_1", "SIGMA_2", "SUITE",
           "arc_step", "exit", "exit_discrete", "noisy_lidar", "wrap_angle"]


class DubinsExit(ImitationTask):
    """Drive out of the room through the exit without touching a wall."""

    expert: ClassVar[str | None] = "dubins_room"

    def __init__(self, sigma_1: float = SIGMA_1, sigma_2: float = SIGMA_2, random: object = None,
                 action_values: np.ndarray | None = None, noise_draw: str = "ray") -> None:
        for name, value in (("sigma_1", sigma_1), ("sigma_2", sigma_2)):
            checks.real(name, value, lambda v: v >= 0, "a finite number >= 0")
        if noise_draw not in NOISE_DRAWS:
            raise ValueError(f"noise_draw must be one of {list(NOISE_DRAWS)}, got {noise_draw!r}")
        self.noise_draw = noise_draw
        super().__init__(expert_keys=("pose",), novice_keys=("lidar",), action_values=action_values,
                         random=random)
        self.sigma_1, self.sigma_2 = float(sigma_1), float(sigma_2)
        self._spec = None
        # The lidar noise has its own stream, reseeded at every episode start: observations
        # drawn before a reset (dm_control's observation_spec draws one) leave episodes alone.
        self.noise_random = np.random.RandomState(0)

    def initialize_episode(self, physics: Physics) -> None:
        low, high = physics.config.start_box
        x, y = self.random.uniform(low, high, 2)
        physics.set_pose(x, y, self.random.uniform(-np.pi, np.pi))
        # Reseeded in place: the state of a fresh RandomState of that seed, without the fresh
        # one's OS entropy and seed hashing, which cost more than half of a reset.
        self.noise_random.seed(self.random.randint(2**31 - 1))
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        limit = physics.config.max_angular_velocity
        return specs.BoundedArray(
            (1,), np.float64, np.full(1, -limit), np.full(1, limit), name="angular_velocity"
        )

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        cfg = physics.config
        return collections.OrderedDict(
            lidar=specs.BoundedArray((cfg.n_rays,), np.float64, minimum=np.zeros(cfg.n_rays),
                                     maximum=np.full(cfg.n_rays, cfg.lidar_range), name="lidar"),
            pose=specs.Array((3,), np.float64, name="pose"),
        )

    def before_step(self, action: object, physics: Physics) -> None:
        if type(action) is np.ndarray and action.dtype.kind == "f" and action.shape == (1,):
            # A policy's float array: `validate_action`'s check, and set_control clips it to the
            # spec's bounds (+-max_angular_velocity) as validate_action would, at a fifth of the cost.
            if not math.isfinite(action[0]):
                raise ValueError(f"action must be finite, got {action.astype(np.float64).tolist()}")
            physics.set_control(action)
            return
        if self._spec is None:  # built once: a spec costs more than the check
            self._spec = self.action_spec(physics)
        physics.set_control(validate_action(action, self._spec))

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        lidar = physics.noisy_lidar(self.sigma_1, self.sigma_2, self.noise_random, self.noise_draw)
        return collections.OrderedDict(lidar=lidar, pose=physics.pose())

    def get_reward(self, physics: Physics) -> float:
        if physics.crashed():
            return -1.0
        return 1.0 if physics.exited() else 0.0

    def get_termination(self, physics: Physics) -> float | None:
        return 0.0 if physics.crashed() or physics.exited() else None

    def crashed(self, physics: Physics) -> bool:
        return physics.crashed()


class DubinsExitDiscrete(DubinsExit):
    """The same room with `levels` angular velocities, evenly spaced over
    [-max_angular_velocity, max_angular_velocity]; the action is the level's index.

    An index that is not an integer in [0, levels) raises `ValueError` (indices are not
    clipped: a nearest category is not a meaningful correction).
    """

    expert: ClassVar[str | None] = "dubins_room_discrete"

    def __init__(self, levels: int = 3, max_angular_velocity: float = RoomConfig.max_angular_velocity,
                 **kwargs: object) -> None:
        self.levels = checks.integer("levels", levels, 2)
        super().__init__(action_values=np.linspace(-1.0, 1.0, self.levels) * float(max_angular_velocity), **kwargs)

    def action_spec(self, physics: Physics) -> specs.DiscreteArray:
        return specs.DiscreteArray(self.levels, dtype=np.int64, name="angular_velocity_level")

    def before_step(self, action: object, physics: Physics) -> None:
        array = np.asarray(action)
        if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
            raise ValueError(f"action must be finite, got {array.tolist()}")
        integral = array.dtype.kind in "iu" or (
            array.dtype.kind == "f" and array.shape == () and np.isfinite(array) and float(array).is_integer()
        )
        if array.shape != () or not integral:
            raise ValueError(
                f"action must be one integer index in [0, {self.levels}), got {action!r} "
                f"(shape {array.shape}, dtype {array.dtype})"
            )
        index = int(array)
        if not 0 <= index < self.levels:
            raise ValueError(f"action must be an index in [0, {self.levels}), got {index}")
        physics.set_control(np.array([self.action_values[index]]))


ROOM_PARAMETERS = tuple(f.name for f in dataclasses.fields(RoomConfig))


def _environment(task: DubinsExit, room: dict, time_limit: float, environment_kwargs: dict | None) -> control.Environment:
    """The environment of `task` in a room of parameters `room`, ending after `time_limit` seconds."""
    config = RoomConfig(**room)
    steps = control_steps(time_limit, config.control_timestep)
    environment_kwargs = environment_settings(environment_kwargs, "the room's control step is the task parameter "
                                              "control_timestep (one physics step per control step)")
    # Half a step short of the limit, so dm_control's step_count >= time_limit / dt test
    # ends after exactly `steps` steps whatever the float rounding of the division.
    limit = (steps - 0.5) * config.control_timestep
    return Environment(Physics(config), task, time_limit=limit, **environment_kwargs)


@SUITE.add("paper")
def exit(  # noqa: A001 - the task's name in the registry
    room_size: float = RoomConfig.room_size,
    exit_width: float = RoomConfig.exit_width,
    n_rays: int = RoomConfig.n_rays,
    lidar_range: float = RoomConfig.lidar_range,
    sigma_1: float = SIGMA_1,
    sigma_2: float = SIGMA_2,
    noise_draw: str = "ray",
    speed: float = RoomConfig.speed,
    control_timestep: float = RoomConfig.control_timestep,
    max_angular_velocity: float = RoomConfig.max_angular_velocity,
    car_radius: float = RoomConfig.car_radius,
    time_limit: float = DEFAULT_TIME_LIMIT,
    random: object = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """Returns the room task: leave through the exit, steering from a noisy lidar (Figures 5, 6).

    The room, car and lidar parameters default to Table II's; `sigma_2` defaults to
    `SIGMA_2` (Table II's 10 is `TABLE_II_SIGMA_2`). The episode lasts at most
    round(time_limit / control_timestep) steps; `time_limit` must be a whole number of
    control steps. `noise_draw`: "ray" (fresh noise per ray) or "scan" (one draw per scan).
    """
    room = dict(room_size=room_size, exit_width=exit_width, n_rays=n_rays, lidar_range=lidar_range, speed=speed,
                control_timestep=control_timestep, max_angular_velocity=max_angular_velocity, car_radius=car_radius)
    return _environment(DubinsExit(sigma_1, sigma_2, random, noise_draw=noise_draw), room, time_limit,
                        environment_kwargs)


@SUITE.add("beyond")
def exit_discrete(levels: int = 3, **kwargs: object) -> control.Environment:
    """Returns `exit` with `levels` discrete angular velocities (default 3: -1, 0, +1 rad/s).

    Takes every parameter of `exit` as a keyword.

    Raises:
      ValueError: for a parameter `exit` does not have, or a bad value.
    """
    valid = set(ROOM_PARAMETERS) | {"sigma_1", "sigma_2", "noise_draw", "time_limit", "random", "environment_kwargs"}
    unknown = sorted(set(kwargs) - valid)
    if unknown:
        raise ValueError(f"unknown parameters {unknown} for dubins_room/exit_discrete; valid: {sorted(valid | {'levels'})}")
    room = {k: kwargs[k] for k in ROOM_PARAMETERS if k in kwargs}
    task = DubinsExitDiscrete(levels, room.get("max_angular_velocity", RoomConfig.max_angular_velocity),
                              sigma_1=kwargs.get("sigma_1", SIGMA_1), sigma_2=kwargs.get("sigma_2", SIGMA_2),
                              random=kwargs.get("random"), noise_draw=kwargs.get("noise_draw", "ray"))
    return _environment(task, room, kwargs.get("time_limit", DEFAULT_TIME_LIMIT), kwargs.get("environment_kwargs"))

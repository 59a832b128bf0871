"""The Dubins car in a walled room with one exit, seen through a noisy lidar (paper Table II).

A dm_control domain whose physics is pymunk, not MuJoCo: a `control.Physics` subclass, so the
room runs through the same `control.Environment` (reset/step contract, time limit, discounts,
specs) as HalfCheetah.

Geometry: the room is [0, room_size]^2, walls are zero-thickness pymunk segments on its
boundary, with one gap of `exit_width` centred in the top wall (y = room_size). The car is a
disc of `car_radius` driving at a fixed `speed`; the action is its angular velocity.

Observation keys:
  * ``lidar`` - the novice's view: `n_rays` ranges, ray 0 straight ahead, counter-clockwise,
    equally spaced over 360 degrees, cast from the car's centre up to `lidar_range` (no hit,
    e.g. through the exit: `lidar_range`). Noisy: x_hat = clip(z1 + (1 + z2) x, 0, L) with
    z1 ~ N(0, sigma_1), z2 ~ N(0, sigma_2), independent per ray and step.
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
import inspect
import math

import numpy as np
import pymunk
from pymunk._chipmunk import ffi as _ffi
from pymunk._chipmunk import lib as _cp
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs
from PIL import Image, ImageDraw

from tasks.actions import validate_action

# Lidar noise, Table II's values. sigma_2 = 10 m/m sends about half of the readings to 0 or L
# and looks like a typo for 0.1, but it is the setting whose curves match the paper's (with
# 0.1 the novice of behaviour cloning leaves the room from the first epoch, the paper's
# crashes): see docs/reproduction.md, which reports both.
SIGMA_1 = 10.0
SIGMA_2 = 10.0
# The Dubins expert's longest episode is 11.5 s (115 steps) over 10 000 starts of the start
# distribution and 12.8 s from 900 hard states near walls or facing away from the exit
# (benchmarks/evaluate_dubins_expert.py): 30 s leaves more than twice that.
DEFAULT_TIME_LIMIT = 30.0
START_FRACTION = 0.6  # the start square's side, as a fraction of the room's
# Arcs are swept for collisions as chords whose sagitta is at most this many metres.
SWEEP_TOLERANCE = 1e-4

_WALL_CATEGORY = 0b01
_CAR_CATEGORY = 0b10
_WALLS_ONLY = pymunk.ShapeFilter(mask=_WALL_CATEGORY)

SUITE = containers.TaggedTasks()


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float, np.number)) and np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class RoomConfig:
    """Room, car and lidar parameters, checked once; the expert reads the same object."""

    room_size: float = 100.0
    exit_width: float = 20.0
    n_rays: int = 100
    lidar_range: float = 100.0
    speed: float = 10.0
    control_timestep: float = 0.1
    max_angular_velocity: float = 1.0
    car_radius: float = 1.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            if field.name != "n_rays":
                value = _positive(field.name, getattr(self, field.name))
                object.__setattr__(self, field.name, value)
        rays = self.n_rays
        if isinstance(rays, bool) or not isinstance(rays, (int, np.integer)) or rays < 1:
            raise ValueError(f"n_rays must be an integer >= 1, got {rays!r}")
        object.__setattr__(self, "n_rays", int(self.n_rays))
        margin = (1.0 - START_FRACTION) / 2 * self.room_size
        if self.car_radius >= margin:
            raise ValueError(
                f"car_radius must be < {margin} (the start square's distance to the walls), "
                f"got {self.car_radius!r}"
            )
        low, high = 2 * self.car_radius, self.room_size - 2 * self.car_radius
        if not low < self.exit_width < high:
            raise ValueError(
                f"exit_width must be in ({low}, {high}): wider than the car and leaving wall "
                f"on both sides of the gap, got {self.exit_width!r}"
            )

    @property
    def exit_span(self) -> tuple[float, float]:
        """The gap's x range in the top wall."""
        half = self.exit_width / 2
        return self.room_size / 2 - half, self.room_size / 2 + half

    @property
    def walls(self) -> tuple[tuple[tuple[float, float], tuple[float, float]], ...]:
        """Wall segments as ((x0, y0), (x1, y1)): bottom, right, left, top left, top right."""
        size, (gap_low, gap_high) = self.room_size, self.exit_span
        return (
            ((0.0, 0.0), (size, 0.0)),
            ((size, 0.0), (size, size)),
            ((0.0, 0.0), (0.0, size)),
            ((0.0, size), (gap_low, size)),
            ((gap_high, size), (size, size)),
        )

    @property
    def turning_radius(self) -> float:
        """Minimum turning radius, speed / max_angular_velocity."""
        return self.speed / self.max_angular_velocity

    @property
    def start_box(self) -> tuple[float, float]:
        """Range of the start positions' x and y."""
        margin = (1.0 - START_FRACTION) / 2 * self.room_size
        return margin, self.room_size - margin


def arc_step(pose: np.ndarray, omega: float, speed: float, dt: float) -> np.ndarray:
    """Exact Dubins kinematics over `dt` at constant angular velocity `omega`.

    The car moves along the chord of its arc: length speed*dt*sinc(omega*dt/2), direction the
    mean heading. One formula for arcs and straights, no cancellation at small omega.
    """
    x, y, heading = pose
    dx, dy = _chord(heading, omega, speed, dt)
    return np.array([x + dx, y + dy, _wrap(heading + omega * dt)])


def _chord(heading: float, omega: float, speed: float, dt: float) -> tuple[float, float]:
    half = omega * dt / 2
    length = speed * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    return length * math.cos(heading + half), length * math.sin(heading + half)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def noisy_lidar(
    clean: np.ndarray,
    sigma_1: float,
    sigma_2: float,
    lidar_range: float,
    random: np.random.RandomState,
) -> np.ndarray:
    """The paper's lidar noise: clip(z1 + (1 + z2) x, 0, lidar_range), fresh z per ray.

    z1 ~ N(0, sigma_1) is drawn before z2 ~ N(0, sigma_2); a zero sigma draws nothing.
    `lidar_range` may be inf (no clipping).
    """
    clean = np.asarray(clean, dtype=np.float64)
    z1 = random.normal(0.0, sigma_1, clean.shape) if sigma_1 > 0 else 0.0
    z2 = random.normal(0.0, sigma_2, clean.shape) if sigma_2 > 0 else 0.0
    return np.clip(z1 + (1.0 + z2) * clean, 0.0, lidar_range)


class Physics(control.Physics):
    """The room in pymunk: static wall segments and a kinematic disc for the car.

    The pose (x, y, heading) is kept exactly in float64; each step drives the car's body along
    the exact arc (velocity chord/dt, angular velocity omega, `space.step`), snaps it to the
    exact end pose, and asks pymunk whether the disc swept along the arc touched a wall. Time
    is step_count * dt, so a time limit is an exact number of steps.
    """

    def __init__(self, config: RoomConfig | None = None) -> None:
        self.config = config or RoomConfig()
        self._space = pymunk.Space()
        for a, b in self.config.walls:
            wall = pymunk.Segment(self._space.static_body, a, b, 0.0)
            wall.filter = pymunk.ShapeFilter(categories=_WALL_CATEGORY)
            self._space.add(wall)
        self._body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._car = pymunk.Circle(self._body, self.config.car_radius)
        self._car.filter = pymunk.ShapeFilter(categories=_CAR_CATEGORY)
        self._space.add(self._body, self._car)
        self._ray_angles = 2 * np.pi * np.arange(self.config.n_rays) / self.config.n_rays
        self._query_info = _ffi.new("cpSegmentQueryInfo *")
        self.reset()
        self.after_reset()

    # --- control.Physics ----------------------------------------------------------------
    def reset(self) -> None:
        """Centre of the room facing the exit, time 0, no crash, zero control."""
        self._steps = 0
        self._omega = 0.0
        size = self.config.room_size
        self.set_pose(size / 2, size / 2, math.pi / 2)

    def after_reset(self) -> None:
        self._sync_body()

    def timestep(self) -> float:
        return self.config.control_timestep

    def time(self) -> float:
        return self._steps * self.config.control_timestep

    def set_control(self, control: np.ndarray) -> None:
        """Sets the angular velocity from a (1,) array, clipped to +-max_angular_velocity."""
        limit = self.config.max_angular_velocity
        omega = float(np.asarray(control, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(omega):
            raise ValueError(f"control must be finite, got {omega!r}")
        self._omega = min(max(omega, -limit), limit)

    def step(self, n_sub_steps: int = 1) -> None:
        cfg = self.config
        for _ in range(n_sub_steps):
            start = self._pose
            end = arc_step(start, self._omega, cfg.speed, cfg.control_timestep)
            chord = (end[:2] - start[:2]) / cfg.control_timestep
            self._body.velocity = (float(chord[0]), float(chord[1]))
            self._body.angular_velocity = self._omega
            self._space.step(cfg.control_timestep)
            self._pose = end
            self._sync_body()  # removes the integrator's rounding: the exact arc end pose
            self._steps += 1
            self._crashed = self._crashed or self._swept_hits_wall(start)
            self._exited = self._exited or (not self._crashed and self._beyond_exit())

    def get_state(self) -> np.ndarray:
        """(x, y, heading, step count, crashed, exited)."""
        return np.array([*self._pose, self._steps, self._crashed, self._exited], dtype=np.float64)

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (6,):
            raise ValueError(f"state must have shape (6,), got {state.shape}")
        self.set_pose(*state[:3])
        self._steps = int(state[3])
        self._crashed, self._exited = bool(state[4]), bool(state[5])

    # --- the car ------------------------------------------------------------------------
    def set_pose(self, x: float, y: float, heading: float) -> None:
        """Places the car (clears the crash/exit flags, keeps the time)."""
        pose = np.array([x, y, heading], dtype=np.float64)
        if not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be finite, got {pose.tolist()}")
        pose[2] = _wrap(pose[2])
        self._pose = pose
        self._crashed = self._exited = False
        self._sync_body()

    def pose(self) -> np.ndarray:
        """Exact (x, y, heading), heading in [-pi, pi); a new array."""
        return self._pose.copy()

    def crashed(self) -> bool:
        """Whether the car's disc has touched a wall since the last reset/placement."""
        return self._crashed

    def exited(self) -> bool:
        """Whether the car's centre has left through the exit (without crashing)."""
        return self._exited

    def lidar(self) -> np.ndarray:
        """Clean lidar ranges (n_rays,) at the current pose, by pymunk ray queries.

        Each ray is chipmunk's `cpSpaceSegmentQueryFirst`, the call `Space.segment_query_first`
        makes, issued directly with one reused result struct: the wrapper's per-call objects
        cost four times the query. `lidar_reference` casts the same rays through the public
        `Space.segment_query_first`; tests check that both agree exactly.
        """
        cfg = self.config
        x, y, heading = (float(v) for v in self._pose)
        angles = self._ray_angles + heading
        ends_x = (x + cfg.lidar_range * np.cos(angles)).tolist()
        ends_y = (y + cfg.lidar_range * np.sin(angles)).tolist()
        query, space, info, origin = _cp.cpSpaceSegmentQueryFirst, self._space._space, self._query_info, (x, y)
        ranges = np.full(cfg.n_rays, cfg.lidar_range)
        for i in range(cfg.n_rays):
            if query(space, origin, (ends_x[i], ends_y[i]), 0.0, _WALLS_ONLY, info):
                ranges[i] = info.alpha * cfg.lidar_range
        return ranges

    def lidar_reference(self) -> np.ndarray:
        """`lidar` through pymunk's public `Space.segment_query_first` (slower, same values)."""
        cfg = self.config
        x, y, heading = self._pose
        origin = (float(x), float(y))
        ranges = np.full(cfg.n_rays, cfg.lidar_range)
        for i, angle in enumerate(self._ray_angles + heading):
            end = (x + cfg.lidar_range * math.cos(angle), y + cfg.lidar_range * math.sin(angle))
            hit = self._space.segment_query_first(origin, end, 0.0, _WALLS_ONLY)
            if hit is not None:
                ranges[i] = hit.alpha * cfg.lidar_range
        return ranges

    def _sync_body(self) -> None:
        self._body.position = (float(self._pose[0]), float(self._pose[1]))
        self._body.angle = float(self._pose[2])
        self._body.velocity = (0.0, 0.0)
        self._body.angular_velocity = 0.0
        self._space.reindex_shapes_for_body(self._body)

    def _swept_hits_wall(self, start: np.ndarray) -> bool:
        """Whether the disc swept from `start` along the step's arc overlaps a wall.

        pymunk's thick segment query sweeps the disc along each chord; an arc is cut into
        chords whose sagitta is below SWEEP_TOLERANCE. Touching at exactly car_radius is no hit.
        """
        cfg = self.config
        # An arc of length l turning by a has sagitta <= l * a / 8; cut it into n chords
        # of sagitta <= l * a / (8 n^2).
        bulge = cfg.speed * cfg.control_timestep * abs(self._omega) * cfg.control_timestep / 8
        pieces = max(1, math.ceil(math.sqrt(bulge / SWEEP_TOLERANCE)))
        dt = cfg.control_timestep / pieces
        x, y, heading = (float(v) for v in start)
        for _ in range(pieces):
            dx, dy = _chord(heading, self._omega, cfg.speed, dt)
            end = (x + dx, y + dy)
            hit = self._space.segment_query_first((x, y), end, cfg.car_radius, _WALLS_ONLY)
            if hit is not None:
                return True
            x, y, heading = x + dx, y + dy, heading + self._omega * dt
        return False

    def _beyond_exit(self) -> bool:
        x, y, _ = self._pose
        low, high = self.config.exit_span
        return y > self.config.room_size and low < x < high

    # --- rendering ----------------------------------------------------------------------
    def render(self, height: int = 240, width: int = 320, camera_id: int = -1) -> np.ndarray:
        """Top-down RGB image (height, width, 3) uint8: walls, exit, car, heading, lidar.

        There is one camera, top-down over the whole room: `camera_id` -1 or 0 selects it
        (dm_control's free camera is -1); the lidar drawn is the clean scan at the pose.
        """
        if camera_id not in (-1, 0):
            raise ValueError(f"camera_id must be -1 or 0 (the top-down view), got {camera_id!r}")
        if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in (height, width)):
            raise ValueError(f"height and width must be integers >= 1, got {height!r} x {width!r}")
        cfg = self.config
        margin = 0.05 * cfg.room_size
        scale = min(height, width) / (cfg.room_size + 2 * margin)
        off_x = (width - scale * cfg.room_size) / 2
        off_y = (height - scale * cfg.room_size) / 2

        def px(x: float, y: float) -> tuple[float, float]:
            return off_x + scale * x, height - (off_y + scale * y)

        image = Image.new("RGB", (width, height), (245, 245, 240))
        draw = ImageDraw.Draw(image)
        x, y, heading = self._pose
        for r, angle in zip(self.lidar(), self._ray_angles + heading):
            end = (x + r * math.cos(angle), y + r * math.sin(angle))
            draw.line([px(x, y), px(*end)], fill=(250, 170, 160), width=1)
        wall_width = max(1, round(scale * 1.0))
        for a, b in cfg.walls:
            draw.line([px(*a), px(*b)], fill=(40, 40, 40), width=wall_width)
        low, high = cfg.exit_span
        gap = [px(low, cfg.room_size), px(high, cfg.room_size)]
        draw.line(gap, fill=(60, 180, 75), width=wall_width)
        radius = max(2.0, scale * cfg.car_radius)
        cx, cy = px(x, y)
        colour = (200, 30, 30) if self._crashed else (30, 90, 200)
        draw.ellipse([cx - radius, cy - radius, cx + radius, cy + radius], fill=colour)
        nose_length = 3 * cfg.car_radius
        nose = px(x + nose_length * math.cos(heading), y + nose_length * math.sin(heading))
        draw.line([(cx, cy), nose], fill=(20, 20, 20), width=max(1, round(radius / 2)))
        return np.asarray(image, dtype=np.uint8)


class DubinsExit(base.Task):
    """Drive out of the room through the exit without touching a wall."""

    expert_keys = ("pose",)
    novice_keys = ("lidar",)

    def __init__(
        self, sigma_1: float = SIGMA_1, sigma_2: float = SIGMA_2, random: object = None
    ) -> None:
        for name, value in (("sigma_1", sigma_1), ("sigma_2", sigma_2)):
            real = isinstance(value, (int, float, np.number))
            if not (real and value >= 0 and np.isfinite(value)):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        super().__init__(random=random)
        self.sigma_1, self.sigma_2 = float(sigma_1), float(sigma_2)

    def initialize_episode(self, physics: Physics) -> None:
        low, high = physics.config.start_box
        x, y = self.random.uniform(low, high, 2)
        physics.set_pose(x, y, self.random.uniform(-np.pi, np.pi))
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        limit = physics.config.max_angular_velocity
        return specs.BoundedArray(
            (1,), np.float64, np.full(1, -limit), np.full(1, limit), name="angular_velocity"
        )

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        cfg = physics.config
        return collections.OrderedDict(
            lidar=specs.BoundedArray(
                (cfg.n_rays,), np.float64, minimum=np.zeros(cfg.n_rays),
                maximum=np.full(cfg.n_rays, cfg.lidar_range), name="lidar",
            ),
            pose=specs.Array((3,), np.float64, name="pose"),
        )

    def before_step(self, action: object, physics: Physics) -> None:
        physics.set_control(validate_action(action, self.action_spec(physics)))

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        lidar = noisy_lidar(
            physics.lidar(), self.sigma_1, self.sigma_2, physics.config.lidar_range, self.random
        )
        return collections.OrderedDict(lidar=lidar, pose=physics.pose())

    def get_reward(self, physics: Physics) -> float:
        if physics.crashed():
            return -1.0
        return 1.0 if physics.exited() else 0.0

    def get_termination(self, physics: Physics) -> float | None:
        return 0.0 if physics.crashed() or physics.exited() else None


def _build(task_class: type, task_args: dict, params: dict) -> control.Environment:
    """The environment for `exit`'s parameters `params`, with a task of `task_class`."""
    params = dict(params)
    sigmas = {"sigma_1": params.pop("sigma_1"), "sigma_2": params.pop("sigma_2"), "random": params.pop("random")}
    time_limit, environment_kwargs = params.pop("time_limit"), params.pop("environment_kwargs")
    config = RoomConfig(**params)
    task = task_class(**task_args, **sigmas)
    steps = _positive("time_limit", time_limit) / config.control_timestep
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ValueError(
            f"time_limit must be a whole number of control steps of {config.control_timestep} s, "
            f"got {time_limit!r}"
        )
    # Half a step short of the limit, so dm_control's step_count >= time_limit / dt test
    # ends after exactly round(steps) steps whatever the float rounding of the division.
    limit = (round(steps) - 0.5) * config.control_timestep
    return control.Environment(Physics(config), task, time_limit=limit, **(environment_kwargs or {}))


@SUITE.add("paper")
def exit(  # noqa: A001 - the task's name in the registry
    room_size: float = RoomConfig.room_size,
    exit_width: float = RoomConfig.exit_width,
    n_rays: int = RoomConfig.n_rays,
    lidar_range: float = RoomConfig.lidar_range,
    sigma_1: float = SIGMA_1,
    sigma_2: float = SIGMA_2,
    speed: float = RoomConfig.speed,
    control_timestep: float = RoomConfig.control_timestep,
    max_angular_velocity: float = RoomConfig.max_angular_velocity,
    car_radius: float = RoomConfig.car_radius,
    time_limit: float = DEFAULT_TIME_LIMIT,
    random: object = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """Leave the room through the exit, steering from a noisy lidar (paper Figures 5, 6).

    The defaults are Table II's (on sigma_2 see `SIGMA_2`). The episode lasts at most
    round(time_limit / control_timestep) steps; `time_limit` must be a whole number of
    control steps.
    """
    return _build(DubinsExit, {}, locals())


class DubinsExitDiscrete(DubinsExit):
    """The same room with `levels` angular velocities, evenly spaced over
    [-max_angular_velocity, max_angular_velocity]; the action is the level's index.

    An index that is not an integer in [0, levels) raises `ValueError` (indices are not
    clipped: a nearest category is not a meaningful correction).
    """

    def __init__(self, levels: int = 3, max_angular_velocity: float = RoomConfig.max_angular_velocity,
                 **kwargs: object) -> None:
        if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 2:
            raise ValueError(f"levels must be an integer >= 2, got {levels!r}")
        super().__init__(**kwargs)
        self.levels = int(levels)
        # Set here, not at reset: experts and rules read the levels from a fresh environment.
        self.action_values = np.linspace(-1.0, 1.0, self.levels) * float(max_angular_velocity)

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


_EXIT_PARAMETERS = inspect.signature(exit).parameters


@SUITE.add("beyond")
def exit_discrete(levels: int = 3, **kwargs: object) -> control.Environment:
    """`exit` with `levels` discrete angular velocities (default 3: -1, 0, +1 rad/s); takes
    `exit`'s parameters too."""
    unknown = sorted(set(kwargs) - set(_EXIT_PARAMETERS))
    if unknown:
        raise TypeError(f"exit_discrete() got unexpected parameters {unknown}")
    params = {**{name: p.default for name, p in _EXIT_PARAMETERS.items()}, **kwargs}
    return _build(DubinsExitDiscrete, {"levels": levels, "max_angular_velocity": params["max_angular_velocity"]},
                  params)


exit_discrete.__signature__ = inspect.signature(exit).replace(  # type: ignore[attr-defined]
    parameters=[inspect.Parameter("levels", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=3, annotation=int),
                *_EXIT_PARAMETERS.values()]
)

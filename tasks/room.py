"""The Dubins car's room in pymunk: its parameters, exact kinematics, the lidar and the
`control.Physics` that steps it (used by `tasks.dubins_room`); the parameters and kinematics
are in `room_geometry`, the lidar's noise in `lidar_noise`, the drawing in `room_drawing`.

Geometry: the room is [0, room_size]^2, walls are zero-thickness pymunk segments on its
boundary, with one gap of `exit_width` centred in the top wall (y = room_size). The car is a
disc of `car_radius` driving at a fixed `speed`; the action is its angular velocity.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pymunk
from dm_control.rl import control
from pymunk._chipmunk import ffi as _ffi
from pymunk._chipmunk import lib as _cp

from . import room_drawing
from .lidar_noise import noisy_lidar, scan_normals, standard_normals
# Re-exported: the room module has always offered its parameters and kinematics.
from .room_geometry import MAX_RAYS, START_FRACTION, SWEEP_TOLERANCE, RoomConfig, _chord, arc_step, positive, wrap_angle  # noqa: F401

_WALL_CATEGORY = 0b01
_CAR_CATEGORY = 0b10
_WALLS_ONLY = pymunk.ShapeFilter(mask=_WALL_CATEGORY)


_HANDLES = ("cpSpaceSegmentQueryFirst", "cpBodySetVelocity", "cpBodySetAngularVelocity", "cpBodySetPosition",
            "cpBodySetAngle", "cpSpaceStep", "cpSpaceReindexShapesForBody")  # room.cpp's handles, in order


@functools.cache
def room_kernel() -> ctypes.CDLL | None:
    """The compiled step and scan (tasks/room.cpp), or None where they cannot be used (no
    compiler, $DROPDAGGER_COMPILED=0, or structs unlike pymunk's): Python runs them instead."""
    from . import compiled

    library = compiled.optional(Path(__file__).with_name("room.cpp"), (*compiled.OPTIMISE, "-ffp-contract=off"),
                                "the room's step and lidar")
    if library is None:
        return None
    library.dd_struct_sizes.argtypes = [ctypes.c_int]
    expected = (_ffi.sizeof("cpShapeFilter"), _ffi.sizeof("cpSegmentQueryInfo"),
                _ffi.offsetof("cpSegmentQueryInfo", "alpha"), len(_HANDLES) + 5, len(_PARAMS))
    if tuple(library.dd_struct_sizes(i) for i in range(5)) != expected:
        warnings.warn("pymunk's chipmunk structs differ from tasks/room.cpp's; the room runs in Python, slower",
                      RuntimeWarning, stacklevel=2)
        return None
    pointer = ctypes.c_void_p
    library.dd_room_step.argtypes = [pointer, pointer, pointer, ctypes.c_double, ctypes.c_int]
    library.dd_room_step.restype = ctypes.c_int
    library.dd_room_lidar.argtypes = [pointer] * 5
    library.dd_room_lidar.restype = None
    library.dd_room_noisy_lidar.argtypes = [pointer] * 5 + [ctypes.c_double, ctypes.c_double, pointer]
    library.dd_room_noisy_lidar.restype = None
    library.dd_rooms_step.argtypes = [ctypes.c_int] + [pointer] * 6 + [ctypes.c_double, ctypes.c_double, pointer,
                                                                       pointer]
    library.dd_rooms_step.restype = None
    return library


_PARAMS = ("speed", "control_timestep", "car_radius", "room_size", "exit_low", "exit_high", "boundary_walls",
           "sweep_tolerance", "lidar_range", "n_rays", "n_walls")  # room.cpp's params before the walls


def _address(cdata: object) -> int:
    return int(_ffi.cast("uintptr_t", cdata))


class Physics(control.Physics):
    """The room in pymunk: static wall segments and a kinematic disc for the car.

    The pose (x, y, heading) is kept exactly in float64; each step drives the car's body along
    the exact arc (velocity chord/dt, angular velocity omega, `space.step`), snaps it to the
    exact end pose, and asks pymunk whether the disc swept along the arc touched a wall. Time
    is step_count * dt, so a time limit is an exact number of steps. The step and the lidar
    make their chipmunk calls from C (tasks/room.cpp) where a compiler is found, from Python
    otherwise: the same calls in the same order, so the same numbers (tested bit for bit).
    """

    def __init__(self, config: RoomConfig | None = None) -> None:
        self.config = config or RoomConfig()
        self._space = pymunk.Space()
        for a, b in self.config.walls:
            wall = pymunk.Segment(self._space.static_body, a, b, 0.0)
            wall.filter = pymunk.ShapeFilter(categories=_WALL_CATEGORY)
            self._space.add(wall)
        self._body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._body_ptr = self._body._body
        self._car = pymunk.Circle(self._body, self.config.car_radius)
        self._car.filter = pymunk.ShapeFilter(categories=_CAR_CATEGORY)
        self._space.add(self._body, self._car)
        self.ray_angles = 2 * np.pi * np.arange(self.config.n_rays) / self.config.n_rays
        """Each ray's angle from the car's heading, radians (the lidar's layout, which a batch reads)."""
        self._walls = self.config.wall_boxes
        self._query_info = _ffi.new("cpSegmentQueryInfo *")
        on_boundary = (0.0, self.config.room_size)
        self._boundary_walls = all((x0 == x1 and x0 in on_boundary) or (y0 == y1 and y0 in on_boundary)
                                   for x0, y0, x1, y1 in self._walls)
        self._pose = np.zeros(3)  # exact (x, y, heading), float64, written in place (room.cpp reads it)
        self._kernel = room_kernel()
        if self._kernel is not None:
            cfg = self.config
            self._handles = np.array([_address(_ffi.addressof(_cp, name)) for name in _HANDLES]
                                     + [_address(self._space._space), _address(self._body_ptr), *_WALLS_ONLY],
                                     dtype=np.uintp)
            self._params = np.array([cfg.speed, cfg.control_timestep, cfg.car_radius, cfg.room_size, *cfg.exit_span,
                                     float(self._boundary_walls), SWEEP_TOLERANCE, cfg.lidar_range, cfg.n_rays,
                                     len(self._walls), *np.ravel(self._walls)], dtype=np.float64)
            self.kernel_addresses = (self._handles.ctypes.data, self._params.ctypes.data, self._pose.ctypes.data)
            """What tasks/room.cpp steps this room by: its chipmunk handles, parameters and pose."""
            self._rays_address = self.ray_angles.ctypes.data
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
        if type(control) is np.ndarray and control.shape == (1,):  # the task's call: no conversions
            omega = float(control[0])
        else:
            omega = float(np.asarray(control, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(omega):
            raise ValueError(f"control must be finite, got {omega!r}")
        self._omega = min(max(omega, -limit), limit)

    def step(self, n_sub_steps: int = 1) -> None:
        for _ in range(n_sub_steps):
            if self._kernel is not None:  # the same chipmunk calls from C (tasks/room.cpp)
                flags = self._kernel.dd_room_step(*self.kernel_addresses, self._omega, self._crashed | self._exited << 1)
                self._crashed, self._exited = bool(flags & 1), bool(flags & 2)
            else:
                self._step_python()
            self._steps += 1

    def _step_python(self) -> None:
        """One control step: the body along the exact arc's chord, the space stepped, the
        body snapped to the exact end pose, then the sweep and the exit test."""
        cfg = self.config
        start = self._pose.copy()
        end = arc_step(start, self._omega, cfg.speed, cfg.control_timestep)
        chord = (end[:2] - start[:2]) / cfg.control_timestep
        _cp.cpBodySetVelocity(self._body_ptr, (float(chord[0]), float(chord[1])))  # what the
        _cp.cpBodySetAngularVelocity(self._body_ptr, self._omega)  # Body setters call, without their checks
        self._space.step(cfg.control_timestep)
        self._pose[:] = end
        self._sync_body()  # removes the integrator's rounding: the exact arc end pose
        self._crashed = self._crashed or self._swept_hits_wall(start)
        self._exited = self._exited or (not self._crashed and self._beyond_exit())

    def get_state(self) -> np.ndarray:
        """(x, y, heading, step count, crashed, exited): unlike MuJoCo's state, it holds the
        time (as a step count) and the episode's flags, so `set_state` restores an episode."""
        return np.array([*self._pose, self._steps, self._crashed, self._exited], dtype=np.float64)

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (6,):
            raise ValueError(f"state must have shape (6,), got {state.shape}")
        self.set_pose(*state[:3])
        self._steps = int(state[3])
        self._crashed, self._exited = bool(state[4]), bool(state[5])

    # --- what a dm_control user reaches for ----------------------------------------------
    def copy(self, share_model: bool = False) -> Physics:
        """An independent physics in the same state (`share_model` is accepted for dm_control's
        signature; there is no model to share)."""
        other = Physics(self.config)
        other.set_state(self.get_state())
        other._omega = self._omega
        return other

    @contextlib.contextmanager
    def reset_context(self) -> Iterator[Physics]:
        """Resets, lets the caller place the car, then syncs the simulation (as MuJoCo's)."""
        self.reset()
        yield self
        self.after_reset()

    def check_invalid_state(self) -> None:
        """Raises `control.PhysicsError` if the pose is not finite (it cannot become so otherwise)."""
        if not np.all(np.isfinite(self._pose)):
            raise control.PhysicsError(f"the car's pose is not finite: {self._pose.tolist()}")

    @property
    def named(self) -> NamedView:
        """Named views of the car's state: ``named.pose["x"]``, ``["y"]``, ``["heading"]``,
        and ``named.lidar`` (the clean ranges at the pose)."""
        return NamedView(self)

    # --- the car ------------------------------------------------------------------------
    def set_pose(self, x: float, y: float, heading: float) -> None:
        """Places the car (clears the crash/exit flags, keeps the time)."""
        pose = np.array([x, y, heading], dtype=np.float64)
        if not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be finite, got {pose.tolist()}")
        pose[2] = wrap_angle(pose[2])
        self._pose[:] = pose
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

    def set_outcome(self, crashed: bool, exited: bool) -> None:
        """Records how an episode stepped elsewhere (a batch's compiled step) ended, as its own
        step would have."""
        self._crashed, self._exited = bool(crashed), bool(exited)

    def lidar(self) -> np.ndarray:
        """Clean lidar ranges (n_rays,) at the current pose, by pymunk ray queries.

        Each ray is chipmunk's `cpSpaceSegmentQueryFirst`, the call `Space.segment_query_first`
        makes, issued from a small compiled loop (tasks/room.cpp) through the function pointer
        pymunk exposes, or, without a C++ compiler, from Python with one reused result struct
        (`lidar_loop`). `lidar_reference` casts the same rays through the public
        `Space.segment_query_first`; tests check that all three agree exactly.
        """
        if self._kernel is not None:
            ranges = np.empty(self.config.n_rays)
            self._kernel.dd_room_lidar(*self.kernel_addresses, self._rays_address, ranges.ctypes.data)
            return ranges
        x, y, heading = (float(v) for v in self._pose)
        angles = self.ray_angles + heading
        return self.lidar_loop(x, y, x + self.config.lidar_range * np.cos(angles),
                               y + self.config.lidar_range * np.sin(angles))

    def noisy_lidar(self, sigma_1: float, sigma_2: float, random: np.random.RandomState,
                    draw: str = "ray") -> np.ndarray:
        """The scan with the paper's noise, `noisy_lidar(self.lidar(), sigma_1, sigma_2,
        lidar_range, random, draw)`: the same draws and numbers, scan and noise in one compiled call."""
        if self._kernel is None:
            return noisy_lidar(self.lidar(), sigma_1, sigma_2, self.config.lidar_range, random, draw)
        z = scan_normals(random, (self.config.n_rays,), sigma_1, sigma_2, draw)
        ranges = np.empty(self.config.n_rays)
        self._kernel.dd_room_noisy_lidar(*self.kernel_addresses, self._rays_address, z.ctypes.data, sigma_1, sigma_2,
                                         ranges.ctypes.data)
        return ranges

    def lidar_loop(self, x: float, y: float, ends_x: np.ndarray, ends_y: np.ndarray) -> np.ndarray:
        """`lidar`'s rays from (x, y) to the ends, one chipmunk call per ray from Python."""
        cfg = self.config
        query, space, info, origin = _cp.cpSpaceSegmentQueryFirst, self._space._space, self._query_info, (x, y)
        ranges = np.full(cfg.n_rays, cfg.lidar_range)
        for i, end in enumerate(zip(ends_x.tolist(), ends_y.tolist())):
            if query(space, origin, end, 0.0, _WALLS_ONLY, info):
                ranges[i] = info.alpha * cfg.lidar_range
        return ranges

    def lidar_reference(self) -> np.ndarray:
        """`lidar` through pymunk's public `Space.segment_query_first` (slower, same values)."""
        cfg = self.config
        x, y, heading = self._pose
        origin = (float(x), float(y))
        ranges = np.full(cfg.n_rays, cfg.lidar_range)
        for i, angle in enumerate(self.ray_angles + heading):
            end = (x + cfg.lidar_range * math.cos(angle), y + cfg.lidar_range * math.sin(angle))
            hit = self._space.segment_query_first(origin, end, 0.0, _WALLS_ONLY)
            if hit is not None:
                ranges[i] = hit.alpha * cfg.lidar_range
        return ranges

    def _sync_body(self) -> None:
        body = self._body_ptr
        _cp.cpBodySetPosition(body, (float(self._pose[0]), float(self._pose[1])))
        _cp.cpBodySetAngle(body, float(self._pose[2]))
        _cp.cpBodySetVelocity(body, (0.0, 0.0))
        _cp.cpBodySetAngularVelocity(body, 0.0)
        _cp.cpSpaceReindexShapesForBody(self._space._space, body)

    def _swept_hits_wall(self, start: np.ndarray) -> bool:
        """Whether the disc swept from `start` along the step's arc overlaps a wall.

        pymunk's thick segment query sweeps the disc along each chord; an arc is cut into
        chords whose sagitta is below SWEEP_TOLERANCE. Touching at exactly car_radius is no hit.
        """
        cfg = self.config
        # The disc moves at most speed * dt: a start farther than that (plus its radius) from
        # every wall cannot touch one, and most steps need no sweep at all.
        reach = cfg.speed * cfg.control_timestep + cfg.car_radius + 1e-6
        x, y = float(start[0]), float(start[1])
        size = cfg.room_size  # walls on the room's boundary lines: a cheap lower bound first
        if (self._boundary_walls and min(abs(x), abs(x - size), abs(y), abs(y - size)) > reach) or \
                self._wall_distance(x, y) > reach:
            return False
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

    def _wall_distance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest wall segment (all are axis-aligned)."""
        nearest = math.inf
        for x0, y0, x1, y1 in self._walls:
            dx = max(x0 - x, x - x1, 0.0)
            dy = max(y0 - y, y - y1, 0.0)
            nearest = min(nearest, math.hypot(dx, dy))
        return nearest

    def _beyond_exit(self) -> bool:
        x, y, _ = self._pose
        low, high = self.config.exit_span
        return y > self.config.room_size and low < x < high

    def render(self, height: int = 240, width: int = 320, camera_id: int | str = -1, overlays: tuple = (),
               depth: bool = False, segmentation: bool = False, scene_option: object = None,
               render_flag_overrides: dict | None = None) -> np.ndarray:
        """Top-down RGB image (height, width, 3) uint8: walls, exit, car, heading, lidar.

        The signature is dm_control's `Physics.render`, so generic render code (pixel
        wrappers, video recorders) works unchanged. There is one camera, top-down over the
        whole room: `camera_id` -1, 0 or "top" selects it (dm_control's free camera is -1); the
        lidar drawn is the clean scan at the pose. `scene_option` and `render_flag_overrides`
        set MuJoCo's visual flags and have nothing to act on here. A 2-D room has no depth
        buffer, segmentation or text overlays: asking for them is a ValueError.
        """
        room_drawing.check_render_arguments(height, width, camera_id, overlays, depth, segmentation)
        return room_drawing.draw(self.config, self._pose, self.ray_angles, self.lidar(), self._crashed, height, width)


class NamedView:
    """`Physics.named`: the pose by name and the clean lidar, read when accessed."""

    POSE_NAMES = ("x", "y", "heading")

    def __init__(self, physics: Physics) -> None:
        self._physics = physics

    @property
    def pose(self) -> dict[str, float]:
        return dict(zip(self.POSE_NAMES, map(float, self._physics.pose())))

    @property
    def lidar(self) -> np.ndarray:
        return self._physics.lidar()


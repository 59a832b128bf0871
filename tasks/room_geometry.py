"""The Dubins room's parameters (`RoomConfig`, checked once; the expert reads the same object)
and the car's exact kinematics, free of pymunk so the expert's planner can use them."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from . import checks


START_FRACTION = 0.6  # the start square's side, as a fraction of the room's
MAX_RAYS = 10_000  # a bound on a scan's cost (each ray is one pymunk query)
# Arcs are swept for collisions as chords whose sagitta is at most this many metres.
SWEEP_TOLERANCE = 1e-4



def positive(name: str, value: float) -> float:
    """`value` as a float if it is a finite number > 0, else ValueError naming it."""
    return checks.real(name, value, lambda v: v > 0, "a finite number > 0")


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
                value = positive(field.name, getattr(self, field.name))
                object.__setattr__(self, field.name, value)
        object.__setattr__(self, "n_rays", checks.integer("n_rays", self.n_rays, 1, MAX_RAYS))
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

    @functools.cached_property
    def wall_boxes(self) -> tuple[tuple[float, float, float, float], ...]:
        """The walls as (x_min, y_min, x_max, y_max) boxes (each is axis-aligned), the form
        distance checks want; computed once per config (the expert's checks read it per batch)."""
        return tuple((min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1])) for a, b in self.walls)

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

    The car moves along the chord of its arc: length `speed * dt * sinc(omega * dt / 2)`, in
    the direction of the mean heading. One formula for arcs and straights, no cancellation at
    small omega.
    """
    x, y, heading = pose
    dx, dy = _chord(heading, omega, speed, dt)
    return np.array([x + dx, y + dy, wrap_angle(heading + omega * dt)])


def _chord(heading: float, omega: float, speed: float, dt: float) -> tuple[float, float]:
    half = omega * dt / 2
    length = speed * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    return length * math.cos(heading + half), length * math.sin(heading + half)


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """An angle (float or array) wrapped into [-pi, pi)."""
    if isinstance(angle, float):
        return (angle + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi

"""A task of one's own: keep a drone hovering 1 m above the ground, seen through a noisy altimeter.

The physics is a few lines of numpy behind dm_control's `control.Physics` interface, so it runs
in a `control.Environment` like the package's tasks. The expert (a PD controller) reads the exact
height and vertical speed; the novice sees a noisy height reading and the speed.
"""

from __future__ import annotations

import collections

import numpy as np
from dm_control.rl import control
from dm_control.utils import containers
from dm_env import specs

from dropdagger import tasks
from dropdagger.experts.base import Expert

SUITE = containers.TaggedTasks()
DT, GRAVITY, THRUST = 0.05, 9.81, 2 * 9.81  # full thrust lifts at one g


class Physics(control.Physics):
    """Height z and vertical speed v; the action is thrust in [-1, 1] around hovering."""

    def __init__(self) -> None:
        self.state = np.zeros(2)
        self.thrust = 0.0
        self.steps = 0

    def reset(self) -> None:
        self.state, self.thrust, self.steps = np.zeros(2), 0.0, 0

    def after_reset(self) -> None:
        pass

    def step(self, n_sub_steps: int = 1) -> None:
        for _ in range(n_sub_steps):
            z, v = self.state
            v += DT * (THRUST * (0.5 + 0.5 * self.thrust) - GRAVITY)
            self.state = np.array([z + DT * v, v])
            self.steps += 1

    def set_control(self, control_: np.ndarray) -> None:
        self.thrust = float(np.clip(np.asarray(control_, dtype=float).reshape(-1)[0], -1.0, 1.0))

    def time(self) -> float:
        return self.steps * DT

    def timestep(self) -> float:
        return DT

    def get_state(self) -> np.ndarray:
        return np.array([*self.state, self.steps])

    def set_state(self, state: np.ndarray) -> None:
        self.state, self.steps = np.array(state[:2], dtype=float), int(state[2])


class Hover(tasks.ImitationTask):
    """Hold 1 m; touching the ground (z < 0) is a crash and ends the episode."""

    def __init__(self, noise: float = 0.1, random: object = None) -> None:
        super().__init__(expert_keys=("height", "speed"), novice_keys=("altimeter", "speed"), random=random)
        self.noise = float(noise)

    def initialize_episode(self, physics: Physics) -> None:
        physics.state = np.array([self.random.uniform(0.3, 2.0), self.random.uniform(-1.0, 1.0)])

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        return specs.BoundedArray((1,), np.float64, -1.0, 1.0, name="thrust")

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        z, v = physics.state
        return collections.OrderedDict(height=np.array([z]), speed=np.array([v]),
                                       altimeter=np.array([z + self.random.normal(0.0, self.noise)]))

    def get_reward(self, physics: Physics) -> float:
        return -abs(float(physics.state[0]) - 1.0)

    def get_termination(self, physics: Physics) -> float | None:
        return 0.0 if physics.state[0] < 0 else None

    def crashed(self, physics: Physics) -> bool:
        return bool(physics.state[0] < 0)


@SUITE.add("course")
def stay(noise: float = 0.1, random: object = None, environment_kwargs: dict | None = None) -> control.Environment:
    """Returns the hover task: 100 steps of 0.05 s."""
    return control.Environment(Physics(), Hover(noise, random), time_limit=100 * DT - DT / 2,
                               **(environment_kwargs or {}))


class HoverExpert(Expert):
    """A PD controller on the exact height and speed."""

    domain = "hover"
    observation_shapes = {"height": (1,), "speed": (1,)}
    action_shape = (1,)

    def __init__(self, kp: float = 1.5, kd: float = 1.0) -> None:
        self.kp, self.kd = float(kp), float(kd)

    def identity(self) -> dict:
        return {"expert": type(self).__name__, "kp": self.kp, "kd": self.kd}

    def act(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        return np.clip(self.kp * (1.0 - observations["height"]) - self.kd * observations["speed"], -1.0, 1.0)


def expert(env: object = None, **options: object) -> HoverExpert:
    """The expert loader dropdagger calls (`experts.load("hover", env=env, **options)`)."""
    return HoverExpert(**options)

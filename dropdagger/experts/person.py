"""A person as the expert: the action is whatever the person is commanding at that moment.

`PersonExpert` holds a command that a user interface sets (buttons, a slider, a gamepad) while
the loop runs in another thread; every query of the loop gets the current command, for every
state of the batch (one episode at a time: a person steers one car). Where the novice drives
(DropoutDAgger handed it control), the person keeps steering as if in charge, and that command
is the state's label: asking the person to label afterwards would need the episode replayed,
and a command given while watching the car is the label a person can actually give.

`ScriptedPerson` plays the part headless (tests, the docs build): another expert's action,
late by `delay` steps and perturbed by Gaussian noise, as a person's reaction would be.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Mapping

import numpy as np

from dropdagger.util import checks
from dropdagger.experts.base import Expert


class PersonExpert(Expert):
    """The person's current command, for one episode at a time."""

    domain = "person"

    def __init__(self, observation_shapes: Mapping[str, tuple[int, ...]], action_shape: tuple[int, ...],
                 minimum: float, maximum: float, initial: float = 0.0) -> None:
        self.observation_shapes = dict(observation_shapes)
        self.action_shape = tuple(action_shape)
        self.minimum, self.maximum = float(minimum), float(maximum)
        self._lock = threading.Lock()
        self._command = np.full(self.action_shape, float(initial))

    @property
    def command(self) -> np.ndarray:
        with self._lock:
            return self._command.copy()

    @command.setter
    def command(self, value: object) -> None:
        array = np.broadcast_to(np.asarray(value, dtype=np.float64), self.action_shape)
        if not np.all(np.isfinite(array)):
            raise ValueError(f"a command must be finite, got {value!r}")
        with self._lock:
            self._command = np.clip(array, self.minimum, self.maximum)

    def identity(self) -> dict:
        return {"expert": type(self).__name__}

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        batch = len(next(iter(observations.values())))
        return np.broadcast_to(self.command, (batch, *self.action_shape)).copy()


class ScriptedPerson(Expert):
    """`expert`'s actions, `delay` steps late and with Gaussian noise of std `noise`, clipped."""

    def __init__(self, expert: Expert, delay: int = 2, noise: float = 0.1, minimum: float = -1.0,
                 maximum: float = 1.0, seed: int = 0) -> None:
        self.expert, self.delay = expert, checks.integer("delay", delay, 0)
        self.noise = checks.real("noise", noise, lambda v: v >= 0, "a finite number >= 0")
        self.minimum, self.maximum = float(minimum), float(maximum)
        self.domain, self.action_shape = expert.domain, expert.action_shape
        self.observation_shapes = dict(expert.observation_shapes)
        self._late: dict[int, deque] = {}
        self._rng = np.random.default_rng(seed)

    def identity(self) -> dict:
        return {"expert": type(self).__name__, "of": self.expert.identity(), "delay": self.delay, "noise": self.noise}

    def reseed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self.expert.reseed(seed)

    def begin_episodes(self, episodes: np.ndarray, observations: Mapping[str, np.ndarray]) -> None:
        self.expert.begin_episodes(episodes, observations)
        first = self.expert.batch(observations, episodes)  # a person starts with their first reaction
        for episode, action in zip(np.asarray(episodes).tolist(), first):
            self._late[episode] = deque([action] * (self.delay + 1), maxlen=self.delay + 1)

    def end_episodes(self, episodes: np.ndarray) -> None:
        self.expert.end_episodes(episodes)
        for episode in np.asarray(episodes).tolist():
            self._late.pop(episode, None)

    def batch(self, observations: Mapping[str, np.ndarray], episodes: np.ndarray | None = None) -> np.ndarray:
        now = self.expert.batch(observations, episodes)
        if episodes is None:
            late = now
        else:
            late = []
            for episode, action in zip(np.asarray(episodes).tolist(), now):
                queue = self._late.setdefault(episode, deque([action] * (self.delay + 1), maxlen=self.delay + 1))
                queue.append(action)
                late.append(queue[0])
            late = np.stack(late)
        noisy = late + self._rng.normal(0.0, self.noise, np.shape(late))
        return np.clip(noisy, self.minimum, self.maximum)

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:  # pragma: no cover - batch overrides
        return self.batch(observations)

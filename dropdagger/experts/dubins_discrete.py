"""The Dubins room expert for discrete actions (``dubins_room/exit_discrete``): the continuous
expert's angular velocity rounded to the nearest of the task's levels."""

from __future__ import annotations

import numpy as np

from dropdagger.experts.base import Expert
from dropdagger.experts.dubins import DubinsExpert
from dropdagger.tasks.room import RoomConfig


class DiscreteDubinsExpert(Expert):
    """The Dubins expert for ``dubins_room/exit_discrete``: the level nearest to the
    continuous expert's angular velocity (its L, S and R map to -max, 0 and +max exactly
    whenever the levels include them)."""

    domain = "dubins_room"
    observation_shapes = {"pose": (3,)}
    action_shape = ()

    def __init__(self, levels: np.ndarray, config: RoomConfig | None = None, **kwargs: object) -> None:
        self.continuous = DubinsExpert(config, **kwargs)
        self.levels = np.asarray(levels, dtype=np.float64)
        if self.levels.ndim != 1 or len(self.levels) < 2:
            raise ValueError(f"levels must be a 1-D array of >= 2 angular velocities, got {levels!r}")

    def identity(self) -> dict:
        return {**self.continuous.identity(), "expert": type(self).__name__, "levels": self.levels.tolist()}

    @classmethod
    def for_task(cls, env: object, **kwargs: object) -> DiscreteDubinsExpert:
        levels = getattr(getattr(env, "task", None), "action_values", None)
        if levels is None:
            raise ValueError(f"{cls.__name__}.for_task needs a dubins_room/exit_discrete environment, got {env!r}")
        return cls(levels, DubinsExpert.for_task(env).config, **kwargs)

    def act(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        return self._nearest(self.continuous.act(observations))

    def batch(self, observations: dict[str, np.ndarray], episodes: np.ndarray | None = None) -> np.ndarray:
        """Labels a batch; episode ids reach the continuous expert, which may follow plans."""
        return self._nearest(self.continuous.batch(observations, episodes))

    def begin_episodes(self, episodes: np.ndarray, observations: dict[str, np.ndarray]) -> None:
        self.continuous.begin_episodes(episodes, observations)

    def end_episodes(self, episodes: np.ndarray) -> None:
        self.continuous.end_episodes(episodes)

    def _nearest(self, omega: np.ndarray) -> np.ndarray:
        """The index of the level nearest to each angular velocity of omega (B, 1)."""
        return np.abs(omega - self.levels[None, :]).argmin(axis=1)

"""A thin gymnasium view of a dm_env environment, for RL libraries such as stable-baselines3.

Only what expert training needs: one observation key, a continuous action spec, and the
dm_env distinction between termination (discount 0) and truncation (time limit, discount 1).
"""

from __future__ import annotations

from typing import Any

import dm_env
import gymnasium as gym
import numpy as np


class GymFromDmEnv(gym.Env):
    """Exposes `env.observation[key]` and `env.action_spec()` as gymnasium spaces."""

    metadata = {"render_modes": []}

    def __init__(self, env: dm_env.Environment, key: str) -> None:
        self.env = env
        self.key = key
        obs_spec = env.observation_spec()
        if key not in obs_spec:
            raise ValueError(f"observation key {key!r} not in {sorted(obs_spec)}")
        shape = obs_spec[key].shape
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape, np.float32)
        spec = env.action_spec()
        self.action_space = gym.spaces.Box(
            spec.minimum.astype(np.float32), spec.maximum.astype(np.float32), spec.shape, np.float32
        )

    def _obs(self, timestep: dm_env.TimeStep) -> np.ndarray:
        return np.asarray(timestep.observation[self.key], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self.env.task.random.seed(seed)
        return self._obs(self.env.reset()), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        timestep = self.env.step(np.asarray(action, dtype=np.float64))
        terminated = timestep.last() and timestep.discount == 0.0
        truncated = timestep.last() and not terminated
        return self._obs(timestep), float(timestep.reward), terminated, truncated, {}

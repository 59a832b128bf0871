"""gymnasium tasks and Stable-Baselines3 policies in dropdagger's DAgger loop.

For those who know the `imitation` library's idiom (a gymnasium environment, an SB3 expert
policy, a trainer): `gym_task` turns a gymnasium environment into the loop's task (a task
factory ``(random=seed) -> dm_env.Environment``) and `PolicyExpert` turns any policy with SB3's
``predict(observation, deterministic=True)`` into its expert::

    task = bridge.gym_task("Pendulum-v1")
    expert = bridge.PolicyExpert.for_env(model, task(random=0))  # model: e.g. stable_baselines3.SAC
    records = dagger.run(task, expert, rules.DropoutDAgger(), dagger.DaggerConfig(epochs=5))

Both views (the expert's and the novice's) are the gymnasium observation, under the key
``"observation"``; actions are a `gymnasium.spaces.Box`, clipped to its bounds. gymnasium's
termination ends an episode with discount 0 and its truncation (a time limit) with discount 1,
as dm_env has them.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping
from typing import Any

import dm_env
import numpy as np
from dm_env import specs

from dropdagger.experts.base import Expert

KEY = "observation"
"""The observation key both the expert and the novice read."""


def _box(space: Any, what: str, env: Any) -> Any:
    import gymnasium

    if not isinstance(space, gymnasium.spaces.Box):
        raise ValueError(f"{env!r}: its {what} space must be a gymnasium Box (continuous), got {space!r}")
    return space


class DmEnvFromGym(dm_env.Environment):
    """A gymnasium environment behind the dm_env API; its first reset uses `seed`."""

    def __init__(self, env: Any, seed: int | None = None) -> None:
        self.env, self._seed, self._done = env, seed, True
        self._obs_space = _box(env.observation_space, "observation", env)
        self._act_space = _box(env.action_space, "action", env)
        spec = getattr(env, "spec", None)
        self.name = f"gymnasium environment {getattr(spec, 'id', None) or type(env).__name__}"
        """The environment as errors name it (its gymnasium id, else its class)."""

    def _call(self, method: str, *args: Any, **kwargs: Any) -> tuple:
        """`env.method(...)`'s answer as the tuple gymnasium's API returns, or one error naming the environment."""
        size = 2 if method == "reset" else 5
        try:
            answer = getattr(self.env, method)(*args, **kwargs)
        except Exception as err:  # noqa: BLE001 - any fault of the environment's code, named
            raise ValueError(f"{self.name}: its {method} raised {type(err).__name__}: {err}") from err
        if not (isinstance(answer, tuple) and len(answer) == size):
            expected = "(observation, info)" if size == 2 else "(observation, reward, terminated, truncated, info)"
            got = f"a {len(answer)}-tuple" if isinstance(answer, tuple) else type(answer).__name__
            raise ValueError(f"{self.name}: its {method} must return {expected} as gymnasium's API does, got {got}"
                             + (" (gym's old 4-tuple step)" if size == 5 and got == "a 4-tuple" else ""))
        return answer

    def _observation(self, value: Any, method: str) -> dict[str, np.ndarray]:
        """The observation as the dm_env view holds it, checked against the observation space."""
        shape = tuple(self._obs_space.shape)
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{self.name}: its {method} returned an observation that is not numbers ({err})") from err
        if array.shape != shape:
            raise ValueError(f"{self.name}: its {method} returned an observation of shape {array.shape}, not its "
                             f"observation space's {shape}")
        if not np.isfinite(array).all():
            raise ValueError(f"{self.name}: its {method} returned a non-finite observation: {array.tolist()}")
        return {KEY: array}

    def reset(self) -> dm_env.TimeStep:
        observation, _ = self._call("reset", seed=self._seed)
        self._seed, self._done = None, False  # later episodes continue the environment's stream
        return dm_env.restart(self._observation(observation, "reset"))

    def step(self, action: np.ndarray) -> dm_env.TimeStep:
        if self._done:
            return self.reset()
        action = np.clip(np.asarray(action, dtype=self._act_space.dtype).reshape(self._act_space.shape),
                         self._act_space.low, self._act_space.high)
        observation, reward, terminated, truncated, _ = self._call("step", action)
        observation = self._observation(observation, "step")
        try:
            number = float(reward) if np.ndim(reward) == 0 else math.nan
        except (TypeError, ValueError):
            number = math.nan
        if not math.isfinite(number):
            raise ValueError(f"{self.name}: its step returned the reward {reward!r}, not a finite number")
        self._done = bool(terminated or truncated)
        if terminated:
            return dm_env.termination(number, observation)
        if truncated:
            return dm_env.truncation(number, observation)
        return dm_env.transition(number, observation)

    def observation_spec(self) -> dict[str, specs.Array]:
        return {KEY: specs.Array(self._obs_space.shape, np.float64, name=KEY)}

    def action_spec(self) -> specs.BoundedArray:
        space = self._act_space
        return specs.BoundedArray(space.shape, np.float64, space.low.astype(np.float64),
                                  space.high.astype(np.float64), name="action")

    def close(self) -> None:
        self.env.close()


def gym_task(env: str | Callable[[], Any], **make_kwargs: Any) -> Callable[..., DmEnvFromGym]:
    """The loop's task for a gymnasium environment: ``(random=seed) ->`` a fresh `DmEnvFromGym`
    whose first episode is ``reset(seed=seed)``. `env` is an id for `gymnasium.make` (with
    `make_kwargs`) or a function returning an environment."""
    from dropdagger.util import extras

    extras.require("train", "a gymnasium task")
    import gymnasium

    def make(random: int) -> DmEnvFromGym:
        return DmEnvFromGym(gymnasium.make(env, **make_kwargs) if isinstance(env, str) else env(), random)

    make(random=0).close()  # refuse an unknown id or a non-Box space now, before any work
    make.__qualname__ = f"gym_task({env if isinstance(env, str) else getattr(env, '__qualname__', env)!r})"
    return make


class PolicyExpert(Expert):
    """A policy with SB3's ``predict(observation, deterministic=True)`` as the expert."""

    domain = "gymnasium"

    def __init__(self, policy: Any, observation_shape: tuple[int, ...], action_shape: tuple[int, ...]) -> None:
        if not callable(getattr(policy, "predict", None)):
            raise ValueError(f"the policy must have a predict(observation, deterministic=True) method, got {policy!r}")
        self.policy = policy
        self.observation_shapes = {KEY: tuple(observation_shape)}
        self.action_shape = tuple(action_shape)

    @classmethod
    def for_env(cls, policy: Any, env: dm_env.Environment) -> PolicyExpert:
        """The expert for an environment of `gym_task` (its observation and action shapes)."""
        return cls(policy, env.observation_spec()[KEY].shape, env.action_spec().shape)

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        batch = observations[KEY]
        answer = self.policy.predict(batch.astype(np.float32), deterministic=True)
        if not (isinstance(answer, tuple) and len(answer) == 2):
            raise ValueError(f"{type(self.policy).__name__}.predict must return (actions, state) as Stable-Baselines3's "
                             f"does, got {type(answer).__name__}")
        return np.asarray(answer[0], dtype=np.float64).reshape(len(batch), *self.action_shape)

    def identity(self) -> dict:
        """The policy's class and a digest of its parameters (where it has torch ones)."""
        digest = hashlib.sha256()
        params = getattr(getattr(self.policy, "policy", None), "state_dict", None)
        for name, value in (params() if callable(params) else {}).items():
            digest.update(name.encode())
            digest.update(value.detach().cpu().numpy().tobytes())
        return {"expert": type(self).__name__, "policy": type(self.policy).__name__, "weights": digest.hexdigest()[:16]}


__all__ = ["KEY", "DmEnvFromGym", "PolicyExpert", "gym_task"]

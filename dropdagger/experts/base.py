"""The expert interface: a deterministic labeller of task observations.

An expert reads only the expert's view (the task's ``expert_keys``) and labels one
observation or a whole batch: the DAgger loop labels every visited state at once.
"""

from __future__ import annotations

import abc
import warnings
from collections.abc import Mapping

import numpy as np

from dropdagger.util.plain import settings_of


class Expert(abc.ABC):
    """Base class: subclasses set `observation_shapes` and `action_shape` and implement `act`.

    `observation_shapes` maps each observation key the expert reads to the shape of one
    observation (without the batch dimension). `act` is the one method a subclass must
    write; `batch` and calling the expert check the observations and call it.
    """

    domain: str
    observation_shapes: Mapping[str, tuple[int, ...]]
    action_shape: tuple[int, ...]

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        legacy = cls.__dict__.get("_act")
        if legacy is not None and "act" not in cls.__dict__:  # the hook's earlier, private name
            warnings.warn(f"{cls.__qualname__}._act: name the method act (Expert's public hook); "
                          "_act is read as act for now", DeprecationWarning, stacklevel=2)
            cls.act = legacy

    @abc.abstractmethod
    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        """Actions for a batch: each key of `observations` holds checked float64 observations
        stacked to (B, *shape); returns (B, *action_shape)."""

    def batch(self, observations: Mapping[str, np.ndarray], episodes: np.ndarray | None = None) -> np.ndarray:
        """Labels a batch: each key holds an array of shape (B, *shape); returns (B, *action).

        Args:
          observations: the expert's view of B states.
          episodes: (B,) integer ids of the episodes the states belong to, for experts that
            keep per-episode state (`begin_episodes`); stateless experts ignore them.
        """
        checked = self._check(observations, batched=True)
        return self.act(checked)

    def propose(self, observations: Mapping[str, np.ndarray],
                episodes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Returns (the actions the expert takes, the labels it gives) for a batch.

        The two differ only for an expert that acts with noise but labels with its mean; by
        default both are `batch`'s actions.
        """
        actions = self.batch(observations, episodes)
        return actions, actions

    def identity(self) -> dict:
        """What tells this expert apart in a run's identity: its class and settings (by
        default every attribute, public or of one leading underscore, holding a number,
        string, boolean or a short list of them: `util.plain.settings_of`; experts with weights
        add their checksum), so a run folder refuses the same class built with other settings
        instead of returning the first one's records. An expert whose plain attributes change
        as it runs (counters) overrides this with its settings alone."""
        cls = type(self)
        return {"expert": cls.__name__, "expert_class": f"{cls.__module__}:{cls.__qualname__}",
                **settings_of(self, _NOT_SETTINGS)}

    def begin_episodes(self, episodes: np.ndarray, observations: Mapping[str, np.ndarray]) -> None:
        """Tells the expert that episodes `episodes` (ids) start at `observations` (stacked).

        The loop calls it before the first `batch` of an episode and queries the expert once
        per step of every live episode, so a stateful expert may count its calls. Stateless
        experts (the default) do nothing.
        """

    def end_episodes(self, episodes: np.ndarray) -> None:
        """Tells the expert that episodes `episodes` ended (a stateful expert frees them)."""

    def reseed(self, seed: int) -> None:
        """Seeds the expert's own randomness (a sampling expert); deterministic ones ignore it."""

    def __call__(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        """Labels one observation (a task's observation dict)."""
        checked = self._check(observation, batched=False)
        return self.act({k: v[None] for k, v in checked.items()})[0]

    def _check(self, observation: Mapping[str, np.ndarray], batched: bool) -> dict:
        if not isinstance(observation, Mapping):
            raise ValueError(
                f"{type(self).__name__} expects an observation dict with keys "
                f"{sorted(self.observation_shapes)}, got {type(observation).__name__}"
            )
        missing = sorted(set(self.observation_shapes) - set(observation))
        if missing:
            raise ValueError(
                f"{type(self).__name__} needs observation keys {sorted(self.observation_shapes)}; "
                f"missing {missing} (got {sorted(observation)})"
            )
        out, batch = {}, None
        for key, shape in self.observation_shapes.items():
            value = np.asarray(observation[key], dtype=np.float64)
            expected = (("B",) if batched else ()) + tuple(shape)
            got_shape = value.shape[1:] if batched else value.shape
            if (batched and value.ndim != len(shape) + 1) or got_shape != tuple(shape):
                raise ValueError(
                    f"observation[{key!r}] must have shape {expected}, got {value.shape}"
                )
            if batched:
                if batch is not None and value.shape[0] != batch:
                    raise ValueError(
                        f"observation[{key!r}] has batch size {value.shape[0]}, other keys {batch}"
                    )
                batch = value.shape[0]
            if not np.all(np.isfinite(value)):
                raise ValueError(f"observation[{key!r}] must be finite")
            out[key] = value
        return out


_NOT_SETTINGS = ("domain", "observation_shapes", "action_shape")


class CheckedExpert(Expert):
    """An expert whose every answer is checked before it acts: one finite action and label of
    its `action_shape` per state, and any error it raises named after it (the DAgger loop
    queries experts through this, so a plugin's NaN or wrongly shaped action names the
    expert rather than surfacing as a bad observation or numpy's broadcast error)."""

    def __init__(self, expert: Expert) -> None:
        self.expert = expert
        self.domain = getattr(expert, "domain", "")
        self.observation_shapes = expert.observation_shapes
        self.action_shape = tuple(expert.action_shape)
        self.name = f"expert {type(expert).__module__}.{type(expert).__qualname__}"

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:  # pragma: no cover - propose is used
        return self.propose(observations)[0]

    def propose(self, observations: Mapping[str, np.ndarray],
                episodes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        from dropdagger.util import checks

        batch = len(episodes) if episodes is not None else len(next(iter(observations.values()), ()))
        try:
            actions, labels = self.expert.propose(observations, episodes)
        except Exception as err:  # noqa: BLE001 - any fault of an expert's code, named
            raise ValueError(f"{self.name} failed on a batch of {batch} states: {type(err).__name__}: {err}") from err
        shape = (batch, *self.action_shape)
        return (checks.finite_array(f"{self.name}: its actions", actions, shape),
                checks.finite_array(f"{self.name}: its labels", labels, shape))

    def identity(self) -> dict:
        return self.expert.identity()

    def begin_episodes(self, episodes: np.ndarray, observations: Mapping[str, np.ndarray]) -> None:
        self.expert.begin_episodes(episodes, observations)

    def end_episodes(self, episodes: np.ndarray) -> None:
        self.expert.end_episodes(episodes)

    def reseed(self, seed: int) -> None:
        self.expert.reseed(seed)

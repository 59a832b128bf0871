"""What a decision rule is asked and what it answers: the action space it measures distances
in (continuous, or a discrete task's declared action values), the `Query` of one batch of
states and the `Decision` a rule returns."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class ContinuousActions:
    """Actions in R^A, shape (B, A): L2 distance, samples summarised by their mean."""

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)

    def center(self, samples: np.ndarray) -> np.ndarray:
        """The action a set of samples (N, B, A) stands for: their mean."""
        return samples.mean(0)

    def spread(self, samples: np.ndarray) -> np.ndarray:
        """L2 norm of the per-dimension standard deviation of samples (N, B, A), (B,)."""
        return np.linalg.norm(samples.std(0), axis=-1)


@dataclasses.dataclass(frozen=True)
class DiscreteActions:
    """Action indices, shape (B,), into `values` (e.g. angular velocities): the distance is
    |values[a] - values[b]|, so a tau below the smallest gap means "the same action"; samples
    (N, B) are summarised by their most frequent action."""

    values: tuple[float, ...]

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        values = np.asarray(self.values)
        return np.abs(values[np.asarray(a, dtype=int)] - values[np.asarray(b, dtype=int)])

    def center(self, samples: np.ndarray) -> np.ndarray:
        """The majority action of samples (N, B); ties go to the lowest index."""
        counts = (samples[..., None] == np.arange(len(self.values))).sum(0)
        return counts.argmax(-1)

    def spread(self, samples: np.ndarray) -> np.ndarray:
        """The share of samples that disagree with the majority, (B,)."""
        return 1.0 - (samples == self.center(samples)[None]).mean(0)


CONTINUOUS = ContinuousActions()
ActionSpace = ContinuousActions | DiscreteActions


@dataclasses.dataclass
class Query:
    """What a rule sees for a batch of B states: actions have shape (B, A), or (B,) indices
    for a discrete action space."""

    epoch: int
    novice_observation: np.ndarray
    novice_action: np.ndarray
    """The novice's deterministic action (dropout off)."""
    expert_action: np.ndarray
    samples: np.ndarray | None
    """MC-dropout samples (N, B, A) or (N, B) when the rule's `n_samples` > 0."""
    rng: np.random.Generator
    space: ActionSpace = CONTINUOUS
    """The action space's distance and summary of samples."""
    episodes: np.ndarray | None = None
    """The episode (id within its phase) of each state, for rules that carry a mode per episode."""
    expert_observation: dict | None = None
    """What the expert sees of each state (by key, rows per state), for gates that judge by it."""

    _given: dict = dataclasses.field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Every array a rule is handed is a read-only copy of the loop's: the loop's labels and
        observations cannot be changed by a rule (writing to one raises; a copy made writable
        again and written is refused by `written`, naming the rule)."""
        for name in ARRAYS:
            value = getattr(self, name)
            if value is not None:
                self._given[name] = value
                setattr(self, name, _read_only(value))
        if self.expert_observation is not None:
            self._given["expert_observation"] = self.expert_observation
            self.expert_observation = {key: _read_only(v) for key, v in self.expert_observation.items()}

    def written(self) -> list[str]:
        """The arrays of this query that differ from the loop's (a rule wrote into its copy)."""
        def same(a: object, b: object) -> bool:
            return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(b).dtype.kind in "fc")

        changed = [name for name in ARRAYS if name in self._given and not same(getattr(self, name), self._given[name])]
        given = self._given.get("expert_observation")
        if given is not None and (self.expert_observation.keys() != given.keys()
                                  or not all(same(self.expert_observation[k], given[k]) for k in given)):
            changed.append("expert_observation")
        return changed


ARRAYS = ("novice_observation", "novice_action", "expert_action", "samples", "episodes")
"""The arrays of a `Query` (besides `expert_observation`, a dict of them)."""


def _read_only(value: object) -> np.ndarray:
    copy = np.array(value, copy=True)
    copy.flags.writeable = False
    return copy


@dataclasses.dataclass
class Decision:
    """The outcome for a batch: the action taken and who took it."""

    action: np.ndarray
    novice_acted: np.ndarray
    expert_queried: np.ndarray
    """States where the expert's action was needed (it acted, or its label is kept)."""


def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """L2 distance between continuous actions along the last axis."""
    return CONTINUOUS.distance(a, b)

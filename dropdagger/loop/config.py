"""One DAgger run's settings, as the command line, presets and the loop read them: plain data
that loads without torch, so `dropdagger run --help` lists every setting from the dataclasses."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping

from dropdagger.util import checks
from dropdagger.novice.config import NoviceConfig, known_settings

EVAL_POLICIES = ("deterministic", "sample", "mean")
"""How the novice acts alone (`DaggerConfig.eval_policy`)."""


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """One DAgger run's settings (docs: Specification); the rule's hyperparameters live in the rule."""

    epochs: int = 10
    """DAgger epochs: collect, aggregate, train, evaluate."""
    episodes: int = 50
    """Combined-system episodes per DAgger epoch (safety performance)."""
    eval_episodes: int = 50
    """Novice-alone episodes per DAgger epoch (learning performance)."""
    novice: NoviceConfig = NoviceConfig()
    task_kwargs: Mapping = dataclasses.field(default_factory=dict)
    """Passed to the task's factory when the task is given by name (e.g. lidar noise)."""
    eval_policy: str = "deterministic"
    """How the novice acts alone: "deterministic" (dropout off), "sample" (one MC-dropout
    sample per step) or "mean" (the mean of 50 samples)."""

    def __post_init__(self) -> None:
        for name in ("epochs", "episodes", "eval_episodes"):
            checks.integer(name, getattr(self, name), 1, 100_000)
        if not isinstance(self.novice, NoviceConfig):
            raise ValueError(f"novice must be a NoviceConfig, got {self.novice!r}")
        if not isinstance(self.task_kwargs, Mapping):
            raise ValueError(f"task_kwargs must be a mapping of task parameters, got {self.task_kwargs!r}")
        if self.eval_policy not in EVAL_POLICIES:
            raise ValueError(f"eval_policy must be one of {list(EVAL_POLICIES)}, got {self.eval_policy!r}")

    def to_dict(self) -> dict:
        """Plain data, every setting (a run's identity; names hash `identity.name_form` of it)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: Mapping) -> DaggerConfig:
        """Returns the config of `to_dict` output.

        Raises:
          ValueError: for a setting that is not a field, or a bad value.
        """
        data = known_settings(cls, data, "DAgger")
        return cls(novice=NoviceConfig.from_dict(data.pop("novice", {})), **data)

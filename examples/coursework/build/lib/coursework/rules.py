"""A rule of one's own: SafeDAgger* with the largest per-dimension error instead of the L2 distance."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from dropdagger import rules


@dataclasses.dataclass
class CloseEnough(rules.DecisionRule):
    """The novice acts where no dimension of its action is more than `tolerance` from the expert's."""

    id: ClassVar[str] = "close_enough"
    tolerance: float = 0.2

    def __post_init__(self) -> None:
        if not (isinstance(self.tolerance, (int, float)) and self.tolerance >= 0):
            raise ValueError(f"tolerance must be a number >= 0, got {self.tolerance!r}")

    def novice_acts(self, q: rules.Query) -> np.ndarray:
        error = np.abs(np.asarray(q.novice_action) - np.asarray(q.expert_action))
        return error.reshape(len(error), -1).max(axis=1) <= self.tolerance

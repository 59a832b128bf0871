"""The Dubins expert's memory of the plans it follows (`replan_distance`), one row per live
episode in flat arrays so that a batch gathers its plans in one index."""

from __future__ import annotations

import numpy as np


class Plans:
    """Per-episode plans in rows of flat arrays, so a batch gathers them in one index.

    Rows of ended episodes are reused; `put` for a known id overwrites its row (ids are
    unique only within one phase of episodes).
    """

    def __init__(self) -> None:
        self.rows: dict[int, int] = {}
        self.free: list[int] = []
        self.signs, self.segments = np.zeros((0, 3)), np.zeros((0, 3))
        self.lengths, self.steps = np.zeros(0), np.zeros(0, dtype=np.int64)
        self.predicted = np.zeros((0, 3))  # where the car is if it followed the plan so far

    def slots(self, ids: np.ndarray) -> np.ndarray:
        """Rows (B,) of ids, -1 for unknown ones."""
        return np.array([self.rows.get(i, -1) for i in ids.tolist()], dtype=np.intp)

    def put(self, ids: np.ndarray, signs: np.ndarray, segments: np.ndarray,
            lengths: np.ndarray, starts: np.ndarray) -> None:
        """Stores fresh plans (at step 0, predicted at their start) for ids."""
        for i in ids.tolist():
            if i not in self.rows:
                if not self.free:
                    self._grow()
                self.rows[i] = self.free.pop()
        slots = self.slots(ids)
        self.signs[slots], self.segments[slots], self.lengths[slots] = signs, segments, lengths
        self.steps[slots], self.predicted[slots] = 0, starts

    def drop(self, ids: np.ndarray) -> None:
        for i in ids.tolist():
            row = self.rows.pop(int(i), None)
            if row is not None:
                self.free.append(row)

    def _grow(self) -> None:
        old = len(self.lengths)
        extra = max(old, 64)
        for name in ("signs", "segments", "lengths", "steps", "predicted"):
            value = getattr(self, name)
            setattr(self, name, np.concatenate([value, np.zeros((extra, *value.shape[1:]), value.dtype)]))
        self.free.extend(range(old + extra - 1, old - 1, -1))

"""The interface every novice implements (the built-in `Novice` and a `ModuleNovice` of your
own), so that the loop, the rules and the trainer depend on it rather than on one class."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from dropdagger.novice.config import NoviceConfig


@runtime_checkable
class NovicePolicy(Protocol):
    """What the DAgger loop, the rules and `fit_many` use of a novice."""

    obs_size: int
    act_size: int
    config: NoviceConfig
    members: int  # ensemble members trained together (1 for a module novice)
    sizes: object  # what novices must share to be trained in one call

    @property
    def discrete(self) -> bool:
        """Whether actions are indices into the task's action values."""

    def reseed(self, seed: int) -> None:
        """Seeds the MC-dropout samples of `sample` and `predict`."""

    def reinitialise(self, seed: int) -> None:
        """Fresh weights (training from scratch)."""

    def dropout_rates(self) -> np.ndarray:
        """The dropout rate of each layer (learned for Concrete Dropout)."""

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Actions for a batch of observations, dropout off."""

    def sample(self, observations: np.ndarray, n: int) -> np.ndarray:
        """`n` MC-dropout actions per observation: (n, batch, act_size), or indices."""

    def predict(self, observations: np.ndarray, n: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """The samples' mean and standard deviation per observation."""

    def fit(self, observations: np.ndarray, actions: np.ndarray, seed: int = 0) -> str:
        """Trains on (observations, expert actions); returns the trainer used."""

    def state_dict(self) -> dict:
        """Everything needed to restore the novice (tensors and plain data)."""

    def load_state_dict(self, state: dict) -> None:
        """Restores what `state_dict` gave."""


def finite_output(novice: NovicePolicy, method: str, value: np.ndarray) -> np.ndarray:
    """`value`, the novice's answer, or ValueError naming the novice where it is not finite (a
    module of one's own that outputs NaN is named, not the rule that reads its actions)."""
    array = np.asarray(value)
    if array.dtype.kind == "f" and not np.isfinite(array).all():
        module = getattr(getattr(novice, "config", None), "module", None)
        name = f"the novice module {module!r}" if module else "the novice"
        raise ValueError(f"{name} gave non-finite actions ({method}, {int((~np.isfinite(array)).sum())} of "
                         f"{array.size} numbers): check its weights and outputs, or lower the learning rate")
    return value

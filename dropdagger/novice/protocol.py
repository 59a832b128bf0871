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

"""The dropout novice: a K-member ensemble of MLPs with an observation normaliser.

All members live in one stacked parameter tensor of shape (K, P) (`mlp`), so K members, N
Monte-Carlo dropout samples and a batch of observations cost one batched forward pass.
Dropout ("inverted": kept units are scaled by 1/(1-d)) is applied to the input of every
weight layer, as in Gal and Ghahramani's MC dropout. `act` is the deterministic network
(dropout off); `sample` keeps dropout on. The rate is either fixed (the paper's d) or learned
per layer by Concrete Dropout. Continuous actions are regressed with MSE; discrete actions
(``loss="cross_entropy"``) are `act_size` logits.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import torch

from dropdagger.util import checks
from dropdagger.novice import native, streams
from dropdagger.novice.config import MAX_SAMPLES, NoviceConfig
from dropdagger.novice.mlp import hashed_samples, init_params, layer_sizes, stacked_forward
from dropdagger.novice.training import fit_many, sampler_for


def _logit(p: float) -> float:
    return math.log(p) - math.log1p(-p)


class Novice:
    """An ensemble of K dropout MLPs with an observation normaliser fitted on its data.

    For discrete actions (``config.loss == "cross_entropy"``) `act_size` is the number of
    actions; `act` and `sample` return action indices.
    """

    def __init__(self, obs_size: int, act_size: int, config: NoviceConfig = NoviceConfig(), seed: int = 0) -> None:
        if obs_size < 1 or act_size < 1:
            raise ValueError(f"obs_size and act_size must be >= 1, got {obs_size}, {act_size}")
        if config.loss == "cross_entropy" and act_size < 2:
            raise ValueError(f"a discrete novice needs act_size >= 2 actions, got {act_size}")
        self.obs_size, self.act_size = int(obs_size), int(act_size)
        self.config = config.for_observations(self.obs_size)  # dropout_inputs decided for this observation
        self.sizes = layer_sizes(self.obs_size, self.act_size, config.hidden)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.params = init_params(self.sizes, config.ensemble_size, self.generator)
        self.reseed(seed)
        self.dropout_logits = self._initial_logits()
        self.obs_mean = torch.zeros(self.obs_size)
        self.obs_std = torch.ones(self.obs_size)
        self.trained = False

    @property
    def members(self) -> int:
        return self.config.ensemble_size

    @property
    def discrete(self) -> bool:
        return self.config.loss == "cross_entropy"

    def _initial_logits(self) -> torch.Tensor:
        value = _logit(self.config.concrete_init) if self.config.concrete else 0.0
        return torch.full((self.members, len(self.sizes)), value)

    def dropout_rates(self) -> np.ndarray:
        """Each member's dropout probability per layer, (K, layers): learned or fixed."""
        if self.config.concrete:
            return torch.sigmoid(self.dropout_logits).double().numpy()
        return np.tile(self.config.layer_rates(len(self.sizes)), (self.members, 1))

    def keep_probabilities(self) -> torch.Tensor | None:
        """1 - dropout rate, (K, layers), or None without dropout."""
        if not self.config.concrete and not any(self.config.layer_rates(len(self.sizes))):
            return None
        return torch.as_tensor(1.0 - self.dropout_rates(), dtype=torch.float32)

    def reseed(self, seed: int) -> None:
        """Restarts the stream of MC-dropout samples: the samples after `reseed(s)` depend only
        on s, the weights, and the calls since."""
        self.sample_key = streams.splitmix64((int(seed) ^ 0x5A17) & streams.MASK64)
        self.sample_calls = 0

    def reinitialise(self, seed: int) -> None:
        """Fresh weights (training from scratch), from `seed`."""
        self.generator.manual_seed(int(seed))
        self.params = init_params(self.sizes, self.members, self.generator)
        self.dropout_logits = self._initial_logits()
        self.trained = False

    def _inputs(self, observations: np.ndarray | torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        if x.ndim != 2 or x.shape[1] != self.obs_size:
            raise ValueError(f"observations must have shape (B, {self.obs_size}), got {tuple(x.shape)}")
        return (x - self.obs_mean) / self.obs_std

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Deterministic action (dropout off): the members' mean (B, act_size), or for discrete
        actions the index (B,) with the highest mean probability."""
        x = self._inputs(observations)
        with torch.no_grad():
            out = stacked_forward(self.params, self.sizes, x.expand(self.members, -1, -1))
        if self.discrete:
            return torch.softmax(out, -1).mean(0).argmax(-1).numpy()
        return self._bounded(out).mean(0).double().numpy()

    def _bounded(self, out: torch.Tensor) -> torch.Tensor:
        """The network's actions from its last layer's outputs: `output_bound * tanh`, or as they are."""
        bound = self.config.output_bound
        return out if bound is None else torch.tanh(out) * bound

    def _sample_outputs(self, observations: np.ndarray, n: int) -> torch.Tensor:
        """(n, B, act_size) outputs of n MC-dropout passes, sample i from member i % K."""
        checks.integer("n", n, 1, MAX_SAMPLES)
        x = self._inputs(observations)
        keep = self.keep_probabilities()
        call, self.sample_calls = self.sample_calls, self.sample_calls + 1
        if keep is None:  # no dropout: each member's deterministic output, computed as `act` does
            with torch.no_grad():
                out = stacked_forward(self.params, self.sizes, x.expand(self.members, -1, -1))
            return self._bounded(out[torch.arange(n) % self.members])
        keeps = keep
        if sampler_for(self.config) == "native":
            out = native.sample(native.Kernel.of(self.obs_size, self.act_size, self.config), self.params.numpy(),
                                keeps.numpy(), x.numpy(), int(n), self.sample_key, call, torch.get_num_threads())
            return self._bounded(torch.from_numpy(out))
        with torch.no_grad():
            return self._bounded(hashed_samples(self.params, self.sizes, x, keeps, int(n), self.sample_key, call,
                                                self.config.batch_size))

    def sample(self, observations: np.ndarray, n: int) -> np.ndarray:
        """n stochastic actions per observation (MC dropout, members in turn): (n, B, act_size),
        or for discrete actions the chosen indices (n, B)."""
        out = self._sample_outputs(observations, n)
        return out.argmax(-1).numpy() if self.discrete else out.double().numpy()

    def predict(self, observations: np.ndarray, n: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation over `n` MC samples, each (B, act_size): of the action,
        or for discrete actions of the action probabilities."""
        out = self._sample_outputs(observations, n)
        if self.discrete:
            out = torch.softmax(out, -1)
        out = out.double().numpy()
        return out.mean(0), out.std(0)

    def fit(self, observations: np.ndarray, actions: np.ndarray, seed: int = 0) -> str:
        """Trains on (observations, actions) per the config (from scratch unless warm_start).

        Returns:
          The trainer used ("native" or "torch"; see `dropdagger.novice.training`).
        """
        return fit_many([self], [(observations, actions)], [seed])

    def state_dict(self) -> dict:
        return {
            "obs_size": self.obs_size,
            "act_size": self.act_size,
            "config": dataclasses.asdict(self.config),
            "params": self.params.clone(),
            "dropout_logits": self.dropout_logits.clone(),
            "obs_mean": self.obs_mean.clone(),
            "obs_std": self.obs_std.clone(),
            "trained": self.trained,
            "generator": self.generator.get_state(),
            "sample_key": self.sample_key,
            "sample_calls": self.sample_calls,
        }

    def load_state_dict(self, state: dict) -> None:
        if state["params"].shape != self.params.shape:
            raise ValueError(f"saved novice has params {tuple(state['params'].shape)}, expected {tuple(self.params.shape)}")
        self.params = state["params"].clone()
        self.dropout_logits = state.get("dropout_logits", self._initial_logits()).clone()
        self.obs_mean, self.obs_std = state["obs_mean"].clone(), state["obs_std"].clone()
        self.trained = bool(state["trained"])
        self.generator.set_state(state["generator"])
        self.sample_key = int(state.get("sample_key", self.sample_key))
        self.sample_calls = int(state.get("sample_calls", 0))

    def save(self, path: str | Path) -> None:
        torch.save(self.state_dict(), Path(path))

    @classmethod
    def from_state_dict(cls, state: dict) -> "Novice":
        novice = cls(state["obs_size"], state["act_size"], NoviceConfig.from_dict(state["config"]))
        novice.load_state_dict(state)
        return novice

    @classmethod
    def load(cls, path: str | Path) -> "Novice":
        """Loads a novice saved by `save` (safe loading: tensors and plain data only)."""
        return cls.from_state_dict(torch.load(Path(path), map_location="cpu", weights_only=True))

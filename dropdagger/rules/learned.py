"""The small networks rules learn beside the novice: SafeDAgger's and LazyDAgger's deviation
classifier and ThriftyDAgger's Q-function of task success, each an MLP (64, 64) with one logit
on standardised inputs. Torch is imported here only, so a rule module loads without it and
torch loads when one of these networks first fits or predicts."""

from __future__ import annotations

import numpy as np
import torch


def logit_mlp(inputs: int) -> torch.nn.Module:
    """An MLP (64, 64) with one logit."""
    return torch.nn.Sequential(torch.nn.Linear(inputs, 64), torch.nn.ReLU(), torch.nn.Linear(64, 64), torch.nn.ReLU(),
                               torch.nn.Linear(64, 1))


def seeded_mlp(inputs: int, seed: int) -> torch.nn.Module:
    """`logit_mlp` initialised from `seed`, leaving the user's global generator alone."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return logit_mlp(inputs)


def _step(net: torch.nn.Module, optimiser: torch.optim.Optimizer, x: torch.Tensor, y: torch.Tensor) -> None:
    loss = torch.nn.functional.binary_cross_entropy_with_logits(net(x)[:, 0], y)
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()


def _adam(net: torch.nn.Module) -> torch.optim.Optimizer:
    return torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-5)


class DeviationClassifier:
    """Predicts from an observation whether the novice deviates from the expert (SafeDAgger)."""

    def __init__(self, net: torch.nn.Module, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.net, self.mean, self.std = net.eval(), mean, std

    @classmethod
    def fit(cls, observations: np.ndarray, deviates: np.ndarray, seed: int, epochs: int) -> DeviationClassifier:
        """Cross-entropy on minibatches of 256 in a fresh order each epoch, Adam 1e-3."""
        generator = torch.Generator().manual_seed(int(seed))
        x = torch.as_tensor(np.array(observations, dtype=np.float32))
        y = torch.as_tensor(deviates, dtype=torch.float32)
        mean, std = x.mean(0), x.std(0, unbiased=False).clamp(min=1e-6)
        x = (x - mean) / std
        net = seeded_mlp(x.shape[1], seed)
        optimiser = _adam(net)
        for _ in range(epochs):
            order = torch.randperm(len(x), generator=generator)
            for start in range(0, len(x), 256):
                idx = order[start : start + 256]
                _step(net, optimiser, x[idx], y[idx])
        return cls(net, mean, std)

    def safe_probability(self, observations: np.ndarray) -> np.ndarray:
        """The predicted probability of staying close, (B,)."""
        x = (torch.as_tensor(np.array(observations, dtype=np.float32)) - self.mean) / self.std
        with torch.no_grad():
            return torch.sigmoid(-self.net(x)[:, 0]).double().numpy()

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "mean": self.mean, "std": self.std, "in": int(self.mean.shape[0])}

    @classmethod
    def from_state(cls, state: dict) -> DeviationClassifier:
        net = logit_mlp(state["in"])
        net.load_state_dict(state["net"])
        return cls(net, state["mean"], state["std"])


class SuccessQ:
    """Q(o, a): the discounted chance of the task's next success (ThriftyDAgger), on inputs
    standardised by the observations it was fit on, with discrete actions one-hot."""

    def __init__(self, state: dict, levels: int | None) -> None:
        """`state` holds the kept steps ("obs", "act", "target") and, once fit, "net" and "in"."""
        self.state, self.levels = state, levels
        self._net: torch.nn.Module | None = None

    def add(self, obs: np.ndarray, act: np.ndarray, target: np.ndarray) -> None:
        """Keeps these steps beside the earlier ones; the observations' mean and sd follow all."""
        new = {"obs": obs, "act": act, "target": target.astype(np.float32)}
        for key, value in new.items():
            if key in self.state:
                old = self.state[key]
                new[key] = np.concatenate([old.numpy(), value.reshape((len(value),) + old.shape[1:])])
        x = torch.as_tensor(new["obs"])
        self.state.update({k: torch.as_tensor(v) for k, v in new.items()}, mean=x.mean(0),
                          std=x.std(0, unbiased=False).clamp(min=1e-6))

    def inputs(self, observations: np.ndarray, actions: np.ndarray) -> torch.Tensor:
        x = (torch.as_tensor(np.array(observations, dtype=np.float32)) - self.state["mean"]) / self.state["std"]
        if self.levels is not None:
            a = np.eye(self.levels, dtype=np.float32)[np.asarray(actions, dtype=int)]
        else:
            a = np.array(actions, dtype=np.float32).reshape(len(x), -1)
        return torch.cat([x, torch.as_tensor(a)], 1)

    def fit(self, seed: int, steps: int) -> None:
        """Cross-entropy against the kept targets on `steps` random minibatches of 256."""
        inputs = self.inputs(self.state["obs"].numpy(), self.state["act"].numpy())
        target = self.state["target"]
        generator = torch.Generator().manual_seed(seed)
        net = seeded_mlp(inputs.shape[1], seed)
        optimiser = _adam(net)
        for _ in range(steps):
            idx = torch.randint(len(inputs), (min(256, len(inputs)),), generator=generator)
            _step(net, optimiser, inputs[idx], target[idx])
        self.state["net"] = net.state_dict()
        self.state["in"] = int(inputs.shape[1])
        self._net = net.eval()

    def risk(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """1 - Q(o, a), (B,)."""
        if self._net is None:
            self._net = logit_mlp(self.state["in"])
            self._net.load_state_dict(self.state["net"])
            self._net.eval()
        with torch.no_grad():
            return 1.0 - torch.sigmoid(self._net(self.inputs(observations, actions))[:, 0]).double().numpy()

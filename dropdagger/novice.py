"""Dropout MLP novices: one model, an ensemble, or many runs' ensembles trained at once.

All models of a `Novice` (its ensemble members) live in one stacked parameter tensor of
shape (M, P); a forward pass is a chain of batched matmuls over the M models, so K members,
N Monte-Carlo dropout samples and a batch of observations cost one call. `fit_many` stacks
the novices of several runs the same way and trains them in one optimisation loop, each
model on its own data with its own minibatch schedule (a per-model mask switches a model's
Adam update off once its epoch has no minibatches left), so the result is the same as
training each model alone.

Dropout (probability d, "inverted": kept units are scaled by 1/(1-d)) is applied to the
input of every weight layer, as in Gal and Ghahramani's MC dropout. `act` is the
deterministic network (dropout off); `sample` keeps dropout on.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch


@dataclasses.dataclass(frozen=True)
class NoviceConfig:
    """The paper's novice and optimiser (PAPER.md, "The novice")."""

    hidden: tuple[int, ...] = (64, 64, 32)
    dropout: float = 0.05
    """Dropout probability d at every weight layer, in [0, 1)."""
    ensemble_size: int = 1
    """K members; K = 1 is the paper's single dropout network."""
    bootstrap: bool = True
    """With K > 1, each member trains on its own bootstrap resample (else its own shuffle)."""
    learning_rate: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 1e-5
    """L2 weight added to the gradient, as torch.optim.Adam's weight_decay."""
    train_epochs: int = 100
    batch_size: int = 32
    warm_start: bool = False
    """Continue from the previous DAgger epoch's weights instead of re-initialising."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.dropout < 1.0):
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout!r}")
        for name in ("ensemble_size", "train_epochs", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty tuple of positive widths, got {self.hidden!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        if self.weight_decay < 0:
            raise ValueError(f"weight_decay must be >= 0, got {self.weight_decay!r}")


def _layer_sizes(obs_size: int, act_size: int, hidden: Sequence[int]) -> list[tuple[int, int]]:
    sizes = [obs_size, *hidden, act_size]
    return list(zip(sizes[:-1], sizes[1:]))


def _init_params(sizes: list[tuple[int, int]], members: int, generator: torch.Generator) -> torch.Tensor:
    """nn.Linear's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), for weights and biases."""
    chunks = []
    for fan_in, fan_out in sizes:
        bound = 1.0 / math.sqrt(fan_in)
        n = fan_in * fan_out + fan_out
        chunks.append((torch.rand(members, n, generator=generator) * 2 - 1) * bound)
    return torch.cat(chunks, dim=1)


def stacked_forward(
    params: torch.Tensor,
    sizes: list[tuple[int, int]],
    x: torch.Tensor,
    keep: torch.Tensor | None,
    generator: torch.Generator | None,
) -> torch.Tensor:
    """Runs M MLPs on x of shape (M, B, in); dropout with keep-probabilities `keep` (M,) if given."""
    offset = 0
    last = len(sizes) - 1
    for layer, (fan_in, fan_out) in enumerate(sizes):
        weight = params[:, offset : offset + fan_in * fan_out].view(-1, fan_in, fan_out)
        offset += fan_in * fan_out
        bias = params[:, offset : offset + fan_out].unsqueeze(1)
        offset += fan_out
        if keep is not None:
            k = keep.view(-1, 1, 1)
            mask = torch.rand(x.shape, generator=generator, dtype=x.dtype) < k
            x = x * mask / k
        x = torch.baddbmm(bias, x, weight)
        if layer < last:
            x = torch.relu(x)
    return x


class Novice:
    """An ensemble of K dropout MLPs with an observation normaliser fitted on its data."""

    def __init__(self, obs_size: int, act_size: int, config: NoviceConfig = NoviceConfig(), seed: int = 0) -> None:
        if obs_size < 1 or act_size < 1:
            raise ValueError(f"obs_size and act_size must be >= 1, got {obs_size}, {act_size}")
        self.obs_size, self.act_size, self.config = int(obs_size), int(act_size), config
        self.sizes = _layer_sizes(self.obs_size, self.act_size, config.hidden)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.params = _init_params(self.sizes, config.ensemble_size, self.generator)
        self.obs_mean = torch.zeros(self.obs_size)
        self.obs_std = torch.ones(self.obs_size)
        self.trained = False

    @property
    def members(self) -> int:
        return self.config.ensemble_size

    def reinitialise(self, seed: int) -> None:
        """Fresh weights (training from scratch), from `seed`."""
        self.generator.manual_seed(int(seed))
        self.params = _init_params(self.sizes, self.members, self.generator)
        self.trained = False

    def _inputs(self, observations: np.ndarray | torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        if x.ndim != 2 or x.shape[1] != self.obs_size:
            raise ValueError(f"observations must have shape (B, {self.obs_size}), got {tuple(x.shape)}")
        return (x - self.obs_mean) / self.obs_std

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Deterministic action (dropout off), averaged over members: (B, act_size)."""
        x = self._inputs(observations)
        with torch.no_grad():
            out = stacked_forward(self.params, self.sizes, x.expand(self.members, -1, -1), None, None)
        return out.mean(0).double().numpy()

    def sample(self, observations: np.ndarray, n: int) -> np.ndarray:
        """n stochastic actions per observation (MC dropout, members in turn): (n, B, act_size)."""
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        x = self._inputs(observations)
        per_member = -(-n // self.members)
        batch = x.shape[0]
        xs = x.repeat(per_member, 1).expand(self.members, -1, -1)
        keep = torch.full((self.members,), 1.0 - self.config.dropout)
        with torch.no_grad():
            out = stacked_forward(self.params, self.sizes, xs, keep if self.config.dropout > 0 else None, self.generator)
        # (members, per_member * B, A) -> (per_member, members, B, A): sample j of member k at [j, k].
        out = out.view(self.members, per_member, batch, self.act_size).transpose(0, 1)
        return out.reshape(per_member * self.members, batch, self.act_size)[:n].double().numpy()

    def predict(self, observations: np.ndarray, n: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of `n` MC samples per observation, each (B, act_size)."""
        samples = self.sample(observations, n)
        return samples.mean(0), samples.std(0)

    def fit(self, observations: np.ndarray, actions: np.ndarray, seed: int = 0) -> None:
        """Trains on (observations, actions) per the config (from scratch unless warm_start)."""
        fit_many([self], [(observations, actions)], [seed])

    def state_dict(self) -> dict:
        return {
            "obs_size": self.obs_size,
            "act_size": self.act_size,
            "config": dataclasses.asdict(self.config),
            "params": self.params.clone(),
            "obs_mean": self.obs_mean.clone(),
            "obs_std": self.obs_std.clone(),
            "trained": self.trained,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        if state["params"].shape != self.params.shape:
            raise ValueError(f"saved novice has params {tuple(state['params'].shape)}, expected {tuple(self.params.shape)}")
        self.params = state["params"].clone()
        self.obs_mean, self.obs_std = state["obs_mean"].clone(), state["obs_std"].clone()
        self.trained = bool(state["trained"])
        self.generator.set_state(state["generator"])

    def save(self, path: str | Path) -> None:
        torch.save(self.state_dict(), Path(path))

    @classmethod
    def load(cls, path: str | Path) -> "Novice":
        """Loads a novice saved by `save` (safe loading: tensors and plain data only)."""
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
        config = dict(state["config"])
        config["hidden"] = tuple(config["hidden"])
        config["betas"] = tuple(config["betas"])
        novice = cls(state["obs_size"], state["act_size"], NoviceConfig(**config))
        novice.load_state_dict(state)
        return novice


def _normaliser(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    mean = x.mean(0)
    std = x.std(0, unbiased=False)
    return mean, torch.where(std > 1e-6, std, torch.ones_like(std))


def fit_many(
    novices: Sequence[Novice],
    datasets: Sequence[tuple[np.ndarray, np.ndarray]],
    seeds: Sequence[int],
    chunk: int = 64,
) -> None:
    """Trains several novices (same layer sizes and optimiser settings) in one batched loop.

    Each novice is re-initialised from its seed unless its config says `warm_start`, fits its
    normaliser to its own data, and each of its members runs `train_epochs` epochs of
    shuffled minibatches over its own data (a bootstrap resample when K > 1 and bootstrap).
    Every novice draws its random numbers from its own generator, in a fixed order that
    depends only on its own data size, so it ends with the same weights whether it is
    trained alone or beside others.
    """
    if not (len(novices) == len(datasets) == len(seeds)) or not novices:
        raise ValueError("fit_many needs one dataset and one seed per novice")
    first = novices[0]
    shared = ("hidden", "learning_rate", "betas", "weight_decay", "train_epochs", "batch_size")
    for nov in novices[1:]:
        if nov.sizes != first.sizes or any(getattr(nov.config, f) != getattr(first.config, f) for f in shared):
            raise ValueError("fit_many needs novices with the same sizes and optimiser settings")
    cfg = first.config
    b = cfg.batch_size

    xs, ys, gens = [], [], []
    for nov, (obs, act), seed in zip(novices, datasets, seeds):
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        y = torch.as_tensor(np.asarray(act, dtype=np.float32))
        if x.ndim != 2 or x.shape[1] != nov.obs_size or y.shape != (x.shape[0], nov.act_size) or len(x) == 0:
            raise ValueError(
                f"dataset must be observations (N, {nov.obs_size}) and actions (N, {nov.act_size}) "
                f"with N >= 1, got {tuple(x.shape)} and {tuple(y.shape)}"
            )
        if not cfg.warm_start or not nov.trained:
            nov.reinitialise(seed)
        nov.obs_mean, nov.obs_std = _normaliser(x)
        xs.append((x - nov.obs_mean) / nov.obs_std)
        ys.append(y)
        gens.append(torch.Generator().manual_seed(int(seed) + 7919))

    counts = [len(x) for x in xs]
    steps_of = [-(-n // b) for n in counts]
    steps = max(steps_of)
    n_pad = steps * b  # every minibatch is full width; rows past a model's data are masked
    x_all = torch.zeros(len(novices), n_pad, first.obs_size)
    y_all = torch.zeros(len(novices), n_pad, first.act_size)
    for i, (x, y) in enumerate(zip(xs, ys)):
        x_all[i, : len(x)], y_all[i, : len(y)] = x, y
    members = [nov.members for nov in novices]
    run_of = torch.repeat_interleave(torch.arange(len(novices)), torch.tensor(members))
    m = len(run_of)
    n_model = torch.tensor(counts)[run_of]
    steps_model = torch.tensor(steps_of)[run_of]
    boot = []  # member k of a run reads row boot[k][j] for its j-th example
    for nov, n, g in zip(novices, counts, gens):
        if nov.members > 1 and nov.config.bootstrap:
            boot.append(torch.randint(0, n, (nov.members, n), generator=g))
        else:
            boot.append(torch.arange(n).expand(nov.members, n))
    keep = torch.cat([torch.full((nov.members,), 1.0 - nov.config.dropout) for nov in novices])
    keep_b = keep.view(1, -1, 1, 1)
    use_dropout = bool((keep < 1).any())

    params = torch.cat([nov.params for nov in novices])
    adam_m, adam_v = torch.zeros_like(params), torch.zeros_like(params)
    t = torch.zeros(m)
    (b1, b2), lr, wd, eps = cfg.betas, cfg.learning_rate, cfg.weight_decay, 1e-8
    positions = torch.arange(n_pad)
    # One buffer per layer, so each layer's mask is contiguous.
    noise_buffers = [torch.empty(min(chunk, steps), m, b, fan_in) for fan_in, _ in first.sizes] if use_dropout else []
    # Bias corrections by lookup (index 0 unused): exact, so a model's updates do not depend
    # on how many other models share the tensors.
    horizon = cfg.train_epochs * steps + 1
    corr1 = lr / (1 - torch.full((horizon,), b1, dtype=torch.float64).cumprod(0) / b1)
    corr2 = 1 / (1 - torch.full((horizon,), b2, dtype=torch.float64).cumprod(0) / b2)
    corr1, corr2 = corr1.float(), corr2.float()  # entry t holds step t's correction
    corr1[0] = corr2[0] = 0.0  # t = 0 only before a model's first step, when it is inactive

    for _ in range(cfg.train_epochs):
        order = torch.zeros(m, n_pad, dtype=torch.long)
        row = 0
        for nov, n, g, bt in zip(novices, counts, gens, boot):
            for k in range(nov.members):
                order[row, :n] = bt[k][torch.randperm(n, generator=g)]
                row += 1
        for chunk_start in range(0, steps, chunk):
            chunk_steps = min(chunk, steps - chunk_start)
            lo, hi = chunk_start * b, (chunk_start + chunk_steps) * b
            idx = order[:, lo:hi].view(m, chunk_steps, b).transpose(0, 1)  # (chunk, M, b)
            xc, yc = x_all[run_of[None, :, None], idx], y_all[run_of[None, :, None], idx]  # contiguous
            valid = (positions[lo:hi][None, :] < n_model[:, None]).view(m, chunk_steps, b).transpose(0, 1)
            scale = valid / (valid.sum(-1, keepdim=True).clamp(min=1) * first.act_size)
            masks = None
            if use_dropout:  # each novice's uniforms for the steps it takes in this chunk
                masks = [buf[:chunk_steps].zero_() for buf in noise_buffers]  # 0 < keep: kept
                row = 0
                for nov, n_steps, g in zip(novices, steps_of, gens):
                    take = min(chunk_steps, n_steps - chunk_start)
                    if take > 0 and nov.config.dropout > 0:
                        for layer_mask in masks:
                            layer_mask[:take, row : row + nov.members].uniform_(generator=g)
                    row += nov.members
                for layer_mask in masks:  # in place: scaled inverted-dropout masks
                    layer_mask.lt_(keep_b).mul_(1 / keep_b)
            # Adam's per-model step counts and bias corrections for the whole chunk at once.
            active = (torch.arange(chunk_start, chunk_start + chunk_steps)[:, None] < steps_model[None, :]).float()
            tc = (t + active.cumsum(0)).long()  # (chunk, M)
            t = t + active.sum(0)
            step_size = (corr1[tc] * active).unsqueeze(-1)
            inv_bc2 = corr2[tc].unsqueeze(-1)
            w1, w2 = ((1 - b1) * active).unsqueeze(-1), ((1 - b2) * active).unsqueeze(-1)
            for j in range(chunk_steps):
                grad = loss_gradient(params, first.sizes, xc[j], yc[j], scale[j],
                                     None if masks is None else [mask[j] for mask in masks])
                grad.add_(params, alpha=wd)
                adam_m.lerp_(grad, w1[j])
                adam_v.lerp_(grad.mul_(grad), w2[j])
                denom = (adam_v * inv_bc2[j]).sqrt_().add_(eps)
                params.addcdiv_(adam_m * step_size[j], denom, value=-1.0)

    start = 0
    for nov in novices:
        nov.params = params[start : start + nov.members].clone()
        nov.trained = True
        start += nov.members


def loss_gradient(
    params: torch.Tensor,
    sizes: list[tuple[int, int]],
    x: torch.Tensor,
    y: torch.Tensor,
    scale: torch.Tensor,
    masks: Sequence[torch.Tensor] | None,
) -> torch.Tensor:
    """Gradient of sum_m sum_i scale[m, i] * |f_m(x[m, i]) - y[m, i]|^2 with respect to `params`.

    Written out by hand (it is a plain MLP): autograd's per-op bookkeeping costs more than
    the arithmetic at these sizes. `masks[l]` (M, B, fan_in of layer l) is the scaled
    dropout mask of layer l's input. Checked against autograd in tests/test_novice.py.
    """
    weights, inputs, pre = [], [], []
    offset = 0
    for layer, (fan_in, fan_out) in enumerate(sizes):
        weight = params[:, offset : offset + fan_in * fan_out].view(-1, fan_in, fan_out)
        offset += fan_in * fan_out
        bias = params[:, offset : offset + fan_out].unsqueeze(1)
        offset += fan_out
        h = x if masks is None else x * masks[layer]
        z = torch.baddbmm(bias, h, weight)
        weights.append(weight)
        inputs.append(h)
        pre.append(z)
        x = torch.relu(z)
    g = (pre[-1] - y).mul_(2 * scale.unsqueeze(-1))
    grads: list[torch.Tensor] = []
    for layer in range(len(sizes) - 1, -1, -1):
        grads.append(g.sum(1))
        grads.append(torch.bmm(inputs[layer].transpose(1, 2), g).flatten(1))
        if layer:
            g = torch.bmm(g, weights[layer].transpose(1, 2))
            if masks is not None:
                g = g * masks[layer]
            g = torch.ops.aten.threshold_backward(g, pre[layer - 1], 0)
    return torch.cat(grads[::-1], dim=1)

"""Dropout MLP novices: one model, an ensemble, or many runs' ensembles trained at once.

All models of a `Novice` (its ensemble members) live in one stacked parameter tensor of
shape (M, P); a forward pass is a chain of batched matmuls over the M models, so K members,
N Monte-Carlo dropout samples and a batch of observations cost one call. `fit_many` stacks
the novices of several runs the same way and trains them in one optimisation loop, each
model on its own data with its own minibatch schedule (a per-model mask switches a model's
Adam update off once its epoch has no minibatches left), so the result is the same as
training each model alone.

Dropout ("inverted": kept units are scaled by 1/(1-d)) is applied to the input of every
weight layer, as in Gal and Ghahramani's MC dropout. `act` is the deterministic network
(dropout off); `sample` keeps dropout on. The rate is either fixed (the paper's d) or
learned per layer by Concrete Dropout (Gal, Hron and Kendall, 2017). Continuous actions are
regressed with MSE; discrete actions (``loss="cross_entropy"``) are `act_size` logits.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

LOSSES = ("mse", "cross_entropy")


@dataclasses.dataclass(frozen=True)
class NoviceConfig:
    """The paper's novice and optimiser (PAPER.md, "The novice"), and the options beyond it."""

    hidden: tuple[int, ...] = (64, 64, 32)
    dropout: float = 0.05
    """Dropout probability d at every weight layer, in [0, 1) (ignored when `concrete`)."""
    ensemble_size: int = 1
    """K members; K = 1 is the paper's single dropout network."""
    bootstrap: bool = True
    """With K > 1, each member trains on its own bootstrap resample (else its own shuffle)."""
    learning_rate: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 1e-5
    """L2 weight added to the gradient, as torch.optim.Adam's weight_decay (not with `concrete`,
    whose weight regulariser replaces it)."""
    train_epochs: int = 100
    batch_size: int = 32
    warm_start: bool = False
    """Continue from the previous DAgger epoch's weights instead of re-initialising."""
    loss: str = "mse"
    """"mse" for continuous actions; "cross_entropy" for discrete ones (act_size logits)."""
    concrete: bool = False
    """Learn each layer's dropout rate by Concrete Dropout instead of fixing it to `dropout`."""
    concrete_init: float = 0.1
    """Initial learned rate, in (0, 1)."""
    concrete_temperature: float = 0.1
    """Temperature of the relaxed Bernoulli masks."""
    concrete_length_scale: float = 0.1
    """Prior length scale l: the weight regulariser is l^2 / N * |W|^2 / (1 - p)."""
    concrete_precision: float = 1.0
    """Model precision tau: the rate regulariser is 2 / (tau N) * fan_in * -H(p)."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.dropout < 1.0):
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout!r}")
        for name in ("ensemble_size", "train_epochs", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty tuple of positive widths, got {self.hidden!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        if self.weight_decay < 0:
            raise ValueError(f"weight_decay must be >= 0, got {self.weight_decay!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {list(LOSSES)}, got {self.loss!r}")
        if not (0.0 < self.concrete_init < 1.0):
            raise ValueError(f"concrete_init must be in (0, 1), got {self.concrete_init!r}")
        for name in ("concrete_temperature", "concrete_length_scale", "concrete_precision"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")

    @property
    def rate_label(self) -> float | str:
        """The dropout rate for tables: d, or "concrete" where it is learned."""
        return "concrete" if self.concrete else self.dropout

    @classmethod
    def from_dict(cls, data: Mapping) -> "NoviceConfig":
        """The inverse of `dataclasses.asdict` (JSON turns tuples into lists)."""
        data = dict(data)
        for key in ("hidden", "betas"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)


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


def _layers(params: torch.Tensor, sizes: list[tuple[int, int]]):
    """(weight (M, in, out), bias (M, 1, out)) views of the flat parameters, layer by layer."""
    offset = 0
    for fan_in, fan_out in sizes:
        weight = params[:, offset : offset + fan_in * fan_out].view(-1, fan_in, fan_out)
        offset += fan_in * fan_out
        yield weight, params[:, offset : offset + fan_out].unsqueeze(1)
        offset += fan_out


def stacked_forward(
    params: torch.Tensor,
    sizes: list[tuple[int, int]],
    x: torch.Tensor,
    keep: torch.Tensor | None,
    generator: torch.Generator | None,
) -> torch.Tensor:
    """Runs M MLPs on x of shape (M, B, in); Bernoulli dropout with keep-probabilities
    `keep` (M, layers) on every layer's input if given."""
    last = len(sizes) - 1
    for layer, (weight, bias) in enumerate(_layers(params, sizes)):
        if keep is not None:
            k = keep[:, layer].view(-1, 1, 1)
            x = x * (torch.rand(x.shape, generator=generator, dtype=x.dtype) < k) / k
        x = torch.baddbmm(bias, x, weight)
        if layer < last:
            x = torch.relu(x)
    return x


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
        self.obs_size, self.act_size, self.config = int(obs_size), int(act_size), config
        self.sizes = _layer_sizes(self.obs_size, self.act_size, config.hidden)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.params = _init_params(self.sizes, config.ensemble_size, self.generator)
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
        return np.full((self.members, len(self.sizes)), self.config.dropout)

    def keep_probabilities(self) -> torch.Tensor | None:
        """1 - dropout rate, (K, layers), or None without dropout."""
        if not self.config.concrete and self.config.dropout == 0:
            return None
        return torch.as_tensor(1.0 - self.dropout_rates(), dtype=torch.float32)

    def reinitialise(self, seed: int) -> None:
        """Fresh weights (training from scratch), from `seed`."""
        self.generator.manual_seed(int(seed))
        self.params = _init_params(self.sizes, self.members, self.generator)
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
            out = stacked_forward(self.params, self.sizes, x.expand(self.members, -1, -1), None, None)
        if self.discrete:
            return torch.softmax(out, -1).mean(0).argmax(-1).numpy()
        return out.mean(0).double().numpy()

    def _sample_outputs(self, observations: np.ndarray, n: int) -> torch.Tensor:
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        x = self._inputs(observations)
        per_member = -(-n // self.members)
        batch = x.shape[0]
        xs = x.repeat(per_member, 1).expand(self.members, -1, -1)
        with torch.no_grad():
            out = stacked_forward(self.params, self.sizes, xs, self.keep_probabilities(), self.generator)
        # (members, per_member * B, A) -> (per_member, members, B, A): sample j of member k at [j, k].
        out = out.view(self.members, per_member, batch, self.act_size).transpose(0, 1)
        return out.reshape(per_member * self.members, batch, self.act_size)[:n]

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

    def fit(self, observations: np.ndarray, actions: np.ndarray, seed: int = 0) -> None:
        """Trains on (observations, actions) per the config (from scratch unless warm_start)."""
        fit_many([self], [(observations, actions)], [seed])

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
        }

    def load_state_dict(self, state: dict) -> None:
        if state["params"].shape != self.params.shape:
            raise ValueError(f"saved novice has params {tuple(state['params'].shape)}, expected {tuple(self.params.shape)}")
        self.params = state["params"].clone()
        self.dropout_logits = state.get("dropout_logits", self._initial_logits()).clone()
        self.obs_mean, self.obs_std = state["obs_mean"].clone(), state["obs_std"].clone()
        self.trained = bool(state["trained"])
        self.generator.set_state(state["generator"])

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


def _normaliser(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    std, mean = torch.std_mean(x, dim=0, unbiased=False)
    return mean, torch.where(std > 1e-6, std, torch.ones_like(std))


def _labels(nov: Novice, actions: np.ndarray, n: int) -> torch.Tensor:
    """Training targets: (N, act_size) floats, or (N, 1) action indices for a discrete novice."""
    if nov.discrete:
        y = np.asarray(actions).reshape(-1)
        if y.shape != (n,) or not np.all(np.isfinite(y)) or np.any(y != np.round(y)) or y.min() < 0 or y.max() >= nov.act_size:
            raise ValueError(
                f"discrete labels must be N = {n} action indices in [0, {nov.act_size}), got shape {np.shape(actions)}"
            )
        return torch.as_tensor(y.astype(np.float32)).view(-1, 1)
    y = torch.as_tensor(np.asarray(actions, dtype=np.float32))
    if y.shape != (n, nov.act_size):
        raise ValueError(f"actions must have shape ({n}, {nov.act_size}), got {tuple(y.shape)}")
    return y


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
    for nov in novices[1:]:
        if nov.sizes != first.sizes or optimiser_key(nov.config) != optimiser_key(first.config):
            raise ValueError("fit_many needs novices with the same sizes and optimiser settings")
    cfg = first.config
    b = cfg.batch_size
    # Largest dataset first: at every step the models still training are a leading slice,
    # so a model whose epoch is over costs nothing while others go on.
    by_size = sorted(range(len(novices)), key=lambda i: -len(datasets[i][0]))
    novices = [novices[i] for i in by_size]
    datasets = [datasets[i] for i in by_size]
    seeds = [seeds[i] for i in by_size]

    xs, ys, gens = [], [], []
    for nov, (obs, act), seed in zip(novices, datasets, seeds):
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if x.ndim != 2 or x.shape[1] != nov.obs_size or len(x) == 0:
            raise ValueError(f"dataset observations must have shape (N >= 1, {nov.obs_size}), got {tuple(x.shape)}")
        ys.append(_labels(nov, act, len(x)))
        if not cfg.warm_start or not nov.trained:
            nov.reinitialise(seed)
        nov.obs_mean, nov.obs_std = _normaliser(x)
        xs.append((x - nov.obs_mean) / nov.obs_std)
        gens.append(torch.Generator().manual_seed(int(seed) + 7919))

    counts = [len(x) for x in xs]
    steps_of = [-(-n // b) for n in counts]
    steps = max(steps_of)
    n_pad = steps * b  # every minibatch is full width; rows past a model's data are masked
    x_all = torch.zeros(len(novices), n_pad, first.obs_size)
    y_all = torch.zeros(len(novices), n_pad, ys[0].shape[1])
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

    if cfg.concrete:
        step = _ConcreteStep(first.sizes, cfg, n_model, first.act_size)
        params = torch.cat([torch.cat([nov.params, nov.dropout_logits], 1) for nov in novices])
    else:
        keep = torch.cat([torch.full((nov.members,), 1.0 - nov.config.dropout) for nov in novices])
        step = _FixedStep(first.sizes, cfg, keep, first.act_size)
        params = torch.cat([nov.params for nov in novices])
    draws = [cfg.concrete or nov.config.dropout > 0 for nov in novices]
    adam_m, adam_v = torch.zeros_like(params), torch.zeros_like(params)
    t = torch.zeros(m)
    (b1, b2), lr, eps = cfg.betas, cfg.learning_rate, 1e-8
    wd = 0.0 if cfg.concrete else cfg.weight_decay
    positions = torch.arange(n_pad)
    # One uniform-noise buffer per layer, so each layer's mask is contiguous.
    buffers = [torch.empty(min(chunk, steps), m, b, fan_in) for fan_in, _ in first.sizes] if any(draws) else []
    # Bias corrections by lookup (entry t for step t): exact, so a model's updates do not
    # depend on how many other models share the tensors.
    horizon = cfg.train_epochs * steps + 1
    corr1 = (lr / (1 - torch.full((horizon,), b1, dtype=torch.float64).cumprod(0) / b1)).float()
    corr2 = (1 / (1 - torch.full((horizon,), b2, dtype=torch.float64).cumprod(0) / b2)).float()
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
            scale = valid / valid.sum(-1, keepdim=True).clamp(min=1)
            noise = None
            if buffers:  # each novice's uniforms for the steps it takes in this chunk
                noise = [buf[:chunk_steps].fill_(0.5) for buf in buffers]
                row = 0
                for nov, n_steps, g, draw in zip(novices, steps_of, gens, draws):
                    take = min(chunk_steps, n_steps - chunk_start)
                    if take > 0 and draw:
                        for layer_noise in noise:
                            layer_noise[:take, row : row + nov.members].uniform_(generator=g)
                    row += nov.members
                step.prepare(noise)
            # Adam's per-model step counts and bias corrections for the whole chunk at once.
            active = (torch.arange(chunk_start, chunk_start + chunk_steps)[:, None] < steps_model[None, :]).float()
            live = active.sum(1).long().tolist()  # step j trains models [:live[j]]
            tc = (t + active.cumsum(0)).long()  # (chunk, M)
            t = t + active.sum(0)
            step_size = (corr1[tc] * active).unsqueeze(-1)
            inv_bc2 = corr2[tc].unsqueeze(-1)
            w1, w2 = ((1 - b1) * active).unsqueeze(-1), ((1 - b2) * active).unsqueeze(-1)
            for j in range(chunk_steps):
                k = live[j]
                p, am, av = params[:k], adam_m[:k], adam_v[:k]
                grad = step.gradient(p, xc[j, :k], yc[j, :k], scale[j, :k],
                                     None if noise is None else [u[j, :k] for u in noise], k)
                if wd:
                    grad.add_(p, alpha=wd)
                am.lerp_(grad, w1[j, :k])
                av.lerp_(grad.mul_(grad), w2[j, :k])
                denom = (av * inv_bc2[j, :k]).sqrt_().add_(eps)
                p.addcdiv_(am * step_size[j, :k], denom, value=-1.0)

    n_params = first.params.shape[1]
    start = 0
    for nov in novices:
        rows = params[start : start + nov.members]
        nov.params = rows[:, :n_params].clone()
        if cfg.concrete:
            nov.dropout_logits = rows[:, n_params:].clone()
        nov.trained = True
        start += nov.members


def optimiser_key(cfg: NoviceConfig) -> tuple:
    """The settings novices must share to train in one batched loop (`fit_many`)."""
    return (cfg.hidden, cfg.learning_rate, cfg.betas, cfg.weight_decay, cfg.train_epochs, cfg.batch_size,
            cfg.loss, cfg.concrete, cfg.concrete_temperature, cfg.concrete_length_scale, cfg.concrete_precision)


def _output_gradient(z: torch.Tensor, y: torch.Tensor, scale: torch.Tensor, loss: str) -> torch.Tensor:
    """d/dz of sum_i scale_i * loss(z_i, y_i): MSE averaged over action dimensions, or
    cross-entropy of logits z against the action index y."""
    if loss == "mse":
        return (z - y).mul_(2 * scale.unsqueeze(-1) / z.shape[-1])
    probs = torch.softmax(z, -1)
    probs.scatter_add_(-1, y.long(), torch.full_like(y, -1.0))
    return probs.mul_(scale.unsqueeze(-1))


def _output_loss(z: torch.Tensor, y: torch.Tensor, scale: torch.Tensor, loss: str) -> torch.Tensor:
    """sum_i scale_i * loss(z_i, y_i), the function `_output_gradient` differentiates."""
    if loss == "mse":
        return (((z - y) ** 2).mean(-1) * scale).sum()
    nll = -torch.log_softmax(z, -1).gather(-1, y.long())[..., 0]
    return (nll * scale).sum()


class _FixedStep:
    """Gradient of the data loss with fixed-rate dropout masks (hand-written backward)."""

    def __init__(self, sizes: list[tuple[int, int]], cfg: NoviceConfig, keep: torch.Tensor, act_size: int) -> None:
        self.sizes, self.loss = sizes, cfg.loss
        self.keep = keep.view(1, -1, 1, 1)

    def prepare(self, noise: list[torch.Tensor]) -> None:
        for layer_noise in noise:  # in place: uniforms -> scaled inverted-dropout masks
            layer_noise.lt_(self.keep).mul_(1 / self.keep)

    def gradient(self, params, x, y, scale, masks, k: int) -> torch.Tensor:
        return loss_gradient(params, self.sizes, x, y, scale, masks, self.loss)


class _ConcreteStep:
    """Gradient of data loss plus Concrete Dropout's regularisers, by autograd.

    The parameter rows end with one dropout logit per layer. Masks are relaxed Bernoulli
    draws z = 1 - sigmoid((logit(p) + logit(u)) / temperature) from the uniforms u; the
    regulariser per model (N its dataset size) is, summed over layers,
    l^2 / N * |W|^2 / (1 - p) + 2 / (tau N) * fan_in * (p log p + (1 - p) log(1 - p)).
    """

    def __init__(self, sizes: list[tuple[int, int]], cfg: NoviceConfig, n_model: torch.Tensor, act_size: int) -> None:
        self.sizes, self.loss, self.temperature = sizes, cfg.loss, cfg.concrete_temperature
        self.n_params = sum(i * o + o for i, o in sizes)
        n = n_model.float()
        self.weight_reg = (cfg.concrete_length_scale**2 / n)[:, None]
        self.rate_reg = (2.0 / (cfg.concrete_precision * n))[:, None]
        self.fan_in = torch.tensor([float(i) for i, _ in sizes])

    def prepare(self, noise: list[torch.Tensor]) -> None:
        for layer_noise in noise:
            layer_noise.clamp_(1e-7, 1 - 1e-7)

    def gradient(self, params, x, y, scale, noise, k: int) -> torch.Tensor:
        """For the leading `k` models (those still training)."""
        params = params.detach().requires_grad_(True)
        weights_flat, logits = params[:, : self.n_params], params[:, self.n_params :]
        p = torch.sigmoid(logits)  # (M, layers)
        h = x
        for layer, (weight, bias) in enumerate(_layers(weights_flat, self.sizes)):
            u = noise[layer]
            pl = p[:, layer].view(-1, 1, 1)
            drop = torch.sigmoid((logits[:, layer].view(-1, 1, 1) + torch.log(u) - torch.log1p(-u)) / self.temperature)
            h = torch.baddbmm(bias, h * (1 - drop) / (1 - pl), weight)
            if layer < len(self.sizes) - 1:
                h = torch.relu(h)
        data = _output_loss(h, y, scale, self.loss)
        squares = torch.stack([(w**2).sum((1, 2)) for w, _ in _layers(weights_flat, self.sizes)], 1)  # (M, layers)
        entropy = p * torch.log(p) + (1 - p) * torch.log1p(-p)
        active = (scale.sum(1) > 0).float()[:, None]  # no regulariser pull on a model without data here
        reg = (self.weight_reg[:k] * squares / (1 - p) + self.rate_reg[:k] * self.fan_in * entropy) * active
        (grad,) = torch.autograd.grad(data + reg.sum(), params)
        return grad


def loss_gradient(
    params: torch.Tensor,
    sizes: list[tuple[int, int]],
    x: torch.Tensor,
    y: torch.Tensor,
    scale: torch.Tensor,
    masks: Sequence[torch.Tensor] | None,
    loss: str = "mse",
) -> torch.Tensor:
    """Gradient of sum_m sum_i scale[m, i] * loss(f_m(x[m, i]), y[m, i]) with respect to `params`.

    Written out by hand (it is a plain MLP): autograd's per-op bookkeeping costs more than
    the arithmetic at these sizes. `masks[l]` (M, B, fan_in of layer l) is the scaled
    dropout mask of layer l's input. Checked against autograd in tests/test_novice.py.
    """
    weights, inputs, pre = [], [], []
    for layer, (weight, bias) in enumerate(_layers(params, sizes)):
        h = x if masks is None else x * masks[layer]
        z = torch.baddbmm(bias, h, weight)
        weights.append(weight)
        inputs.append(h)
        pre.append(z)
        x = torch.relu(z)
    g = _output_gradient(pre[-1], y, scale, loss)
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

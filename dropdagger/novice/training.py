"""Training novices: many runs' novices (and their ensemble members) in one call.

`fit_many` trains every model on its own data with its own minibatch schedule: passes of
shuffled minibatches (or a fixed number of updates), inverted dropout on every weight
layer's input (or on the hidden layers' only), MSE or cross-entropy, L2 weight decay, Adam. All randomness comes from the
counter-based streams of `streams.py`, keyed by the novice's seed and member, so a model
ends with the same weights whether it trains alone or beside others.

Two trainers compute the same schedule:
  * "native": kernel.cpp through `native.py`, on the CPU (the default where a C++ compiler
    is found and the kernel passes its self-check against torch, `preferred`): each model's
    whole schedule runs on one thread, models spread over threads;
  * "torch": batched matmuls over the models in lockstep (any device, Concrete Dropout and
    bounded outputs).
They agree to float rounding (tests compare them); each is deterministic.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import types
import warnings
from collections.abc import Sequence

import numpy as np
import torch

from dropdagger.novice import native, streams
from dropdagger.novice.concrete import ConcreteStep
from dropdagger.novice.config import ADAM_EPS as EPS, NoviceConfig, optimiser_key
from dropdagger.novice.gradients import loss_gradient
from dropdagger.novice.mlp import init_params, layer_sizes


@dataclasses.dataclass
class Schedule:
    """One model's training: its data, keys and number of updates."""

    x: np.ndarray
    """(n, in) normalised observations, float32."""
    y: np.ndarray
    """(n, act) targets, or (n, 1) action indices, float32."""
    boot: np.ndarray | None
    """Bootstrap rows (n,) that pass orders index into, or None."""
    mask_key: int
    order_key: int
    keep: tuple[float, ...]
    """Each weight layer's keep rate, 1 - dropout (all 1 with Concrete Dropout's own masks)."""
    steps_per_pass: int
    total: int

    @property
    def passes(self) -> int:
        return -(-self.total // self.steps_per_pass)


def trainer_for(config: NoviceConfig) -> str:
    """Which trainer `fit_many` uses for novices with `config`: "native", "torch" or "module"."""
    if config.module is not None:
        return "module"
    if config.concrete or config.output_bound is not None or config.device != "cpu" or not preferred():
        return "torch"
    return "native"


def preferred() -> bool:
    """Whether novices train on the native kernel here: where it is `available` and passes its
    `self_check`, else torch; $DROPDAGGER_TRAINER set to "native" or "torch" decides instead. The
    choice depends on this machine's build alone, never on a timing, so every process on a
    machine makes the same one (a resumed run refuses another trainer than its records')."""
    forced = os.environ.get("DROPDAGGER_TRAINER", "").lower()
    if forced not in ("", "native", "torch"):
        raise ValueError(f"DROPDAGGER_TRAINER must be 'native' or 'torch', got {forced!r}")
    if not native.available():
        return False
    return forced == "native" or self_check()


@functools.cache
def self_check() -> bool:
    """Whether the kernel trains `native.PROBE`'s models to the torch trainer's weights (the same schedule
    from the same start, up to rounding: rtol 1e-4, atol 2e-5); a kernel that does not is not used,
    with one warning."""
    first, rows, params = _probe()
    kernel = _fit_native(first, rows, params.clone(), 1)
    reference = _fit_torch(first, rows, params.clone())
    if bool(torch.allclose(kernel, reference, rtol=1e-4, atol=2e-5)):
        return True
    worst = float((kernel - reference).abs().max())
    warnings.warn(f"the native training kernel ({native.variant()} build) differs from the torch trainer by {worst:.3g} "
                  "on its self-check; training runs on torch", RuntimeWarning, stacklevel=2)
    return False


def _probe() -> tuple:
    """`native.PROBE`'s network (what the trainers read of a novice), its models' schedules
    and their stacked initial weights."""
    kernel, models, steps = native.PROBE
    sizes, batch = kernel.sizes, kernel.batch
    config = NoviceConfig(hidden=sizes[1:-1], batch_size=batch, train_steps=steps, dropout=0.05)
    first = types.SimpleNamespace(config=config, obs_size=sizes[0], act_size=sizes[-1],
                                  sizes=layer_sizes(sizes[0], sizes[-1], config.hidden))
    rng = np.random.default_rng(0)
    x = rng.normal(size=(steps * batch, sizes[0])).astype(np.float32)
    y = rng.normal(size=(steps * batch, sizes[-1])).astype(np.float32)
    rows = [Schedule(x, y, None, 2 * i, 2 * i + 1, (0.95,) * (len(sizes) - 1), steps, steps)
            for i in range(models)]
    return first, rows, init_params(first.sizes, 1, torch.Generator().manual_seed(0)).repeat(models, 1)


def sampler_for(config: NoviceConfig) -> str:
    """Which kernel draws the MC-dropout samples of an MLP novice with `config`: the trainer's,
    or the native one wherever it is built for options only the torch trainer trains (the two
    samplers give the same samples to float rounding)."""
    if trainer_for(config) == "native" or ((config.concrete or config.output_bound is not None)
                                           and config.device == "cpu" and native.available()):
        return "native"
    return "torch"


def normaliser(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and standard deviation per input (1 where a column is constant)."""
    std, mean = torch.std_mean(x, dim=0, unbiased=False)
    return mean, torch.where(std > 1e-6, std, torch.ones_like(std))


def labels(novice, actions: np.ndarray, n: int) -> np.ndarray:
    """Training targets: (n, act_size) floats, or (n, 1) action indices for a discrete novice."""
    if novice.discrete:
        y = np.asarray(actions).reshape(-1)
        if (y.shape != (n,) or not np.all(np.isfinite(y)) or np.any(y != np.round(y)) or y.min() < 0
                or y.max() >= novice.act_size):
            raise ValueError(f"discrete labels must be N = {n} action indices in [0, {novice.act_size}), "
                             f"got shape {np.shape(actions)}")
        return y.astype(np.float32).reshape(-1, 1)
    y = np.asarray(actions, dtype=np.float32)
    if y.shape != (n, novice.act_size):
        raise ValueError(f"actions must have shape ({n}, {novice.act_size}), got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("actions must be finite")
    return np.ascontiguousarray(y)


def _schedules(novices: Sequence, datasets: Sequence, seeds: Sequence[int]) -> list[list[Schedule]]:
    """Checks each novice's data, fits its normaliser, re-initialises it unless warm-started,
    and lays out its members' schedules."""
    out = []
    for nov, (obs, act), seed in zip(novices, datasets, seeds):
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != nov.obs_size or len(x) == 0:
            raise ValueError(f"dataset observations must have shape (N >= 1, {nov.obs_size}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("dataset observations must be finite")
        y = labels(nov, act, len(x))
        cfg = nov.config
        if not cfg.warm_start or not nov.trained:
            nov.reinitialise(seed)
        xt = torch.from_numpy(x)
        nov.obs_mean, nov.obs_std = normaliser(xt)
        x = ((xt - nov.obs_mean) / nov.obs_std).numpy()
        n = len(x)
        per_pass = -(-n // cfg.batch_size)
        total = cfg.train_steps if cfg.train_steps is not None else cfg.train_epochs * per_pass
        keep = tuple(1.0 if cfg.concrete else float(np.float32(1.0 - d)) for d in cfg.layer_rates(len(nov.sizes)))
        rows = []
        for member in range(nov.members):
            mask_key, order_key, boot_key = streams.model_keys(seed, member)
            boot = streams.bootstrap_rows(boot_key, n) if nov.members > 1 and cfg.bootstrap else None
            rows.append(Schedule(x, y, boot, mask_key, order_key, keep, per_pass, total))
        out.append(rows)
    return out


def fit_many(novices: Sequence, datasets: Sequence[tuple[np.ndarray, np.ndarray]], seeds: Sequence[int],
             threads: int | None = None) -> str:
    """Trains several novices (same layer sizes and optimiser settings) in one call.

    Args:
      novices: `Novice` objects; each is re-initialised from its seed unless its config says
        `warm_start` and it was trained before, and fits its normaliser to its own data.
      datasets: one (observations (N, obs), actions (N, act) or indices (N,)) per novice.
      seeds: one training seed per novice (its masks, orders and bootstrap derive from it).
      threads: CPU threads for the native trainer (default: torch's thread count).

    Returns:
      The trainer used, "native" or "torch".

    Raises:
      ValueError: for mismatched arguments, novices that cannot share a call, or bad data.
    """
    if not (len(novices) == len(datasets) == len(seeds)) or not novices:
        raise ValueError("fit_many needs one dataset and one seed per novice")
    first = novices[0]
    if first.config.module is not None:  # novices of your own train one by one
        for nov, (obs, act), seed in zip(novices, datasets, seeds):
            trainer = nov.fit(obs, act, seed)
        return trainer
    for nov in novices[1:]:
        if nov.sizes != first.sizes or optimiser_key(nov.config) != optimiser_key(first.config):
            raise ValueError("fit_many needs novices with the same sizes and optimiser settings")
    schedules = _schedules(novices, datasets, seeds)
    trainer = trainer_for(first.config)
    params = torch.cat([nov.params for nov in novices])
    rows = [s for group in schedules for s in group]
    if trainer == "native":
        params = _fit_native(first, rows, params, threads or torch.get_num_threads())
    else:
        extra = torch.cat([nov.dropout_logits for nov in novices]) if first.config.concrete else None
        params = _fit_torch(first, rows, params if extra is None else torch.cat([params, extra], 1))
    if not torch.isfinite(params).all():
        raise ValueError(f"training diverged (non-finite weights) with learning_rate={first.config.learning_rate!r}; "
                         "use a smaller learning rate")
    n_params = first.params.shape[1]
    start = 0
    for nov in novices:
        block = params[start : start + nov.members]
        nov.params = block[:, :n_params].clone()
        if nov.config.concrete:
            nov.dropout_logits = block[:, n_params:].clone()
        nov.trained = True
        start += nov.members
    return trainer


def _fit_native(first, rows: list[Schedule], params: torch.Tensor, threads: int) -> torch.Tensor:
    """The native kernel, called once per slice of passes (so an interrupt lands between them)."""
    cfg = first.config
    kernel = native.Kernel.of(first.obs_size, first.act_size, cfg)
    # Most passes first, so the models still training in a slice are a leading block of p;
    # then most steps first, so threads finish together.
    order = sorted(range(len(rows)), key=lambda i: (-rows[i].passes, -rows[i].total))
    p = np.ascontiguousarray(params.numpy()[order], dtype=np.float32)
    m, v = np.zeros_like(p), np.zeros_like(p)
    passes = max(r.passes for r in rows)
    slice_size = max(1, -(-passes // 10))
    for begin in range(0, passes, slice_size):
        live = [i for i, k in enumerate(order) if rows[k].passes > begin]
        if live != list(range(len(live))):  # p[:len(live)] must be these models, each with its own data
            raise RuntimeError(f"models still training in pass {begin} are not a leading block: {live}")
        n = len(live)
        native.train(kernel, cfg, [rows[order[i]] for i in live], p[:n], m[:n], v[:n], (begin, begin + slice_size),
                     threads)
    out = np.empty_like(p)
    out[order] = p
    return torch.from_numpy(out)


def _dropout_bits(seeds: torch.Tensor, count: int, device: torch.device) -> torch.Tensor:
    """(k, count) int64 tensor of 32-bit hashes for each row's seed (streams.bits, on `device`)."""
    index = torch.arange(count, device=device, dtype=torch.int64) * streams.GOLDEN32
    return streams.fmix32_torch((seeds.to(torch.int64)[:, None] + index) & streams.MASK32)


def _rows_read(row: Schedule, n_pad: int) -> np.ndarray:
    """The data rows a model's pass positions map to (its bootstrap, or itself), padded to n_pad."""
    rows = row.boot if row.boot is not None else np.arange(len(row.x), dtype=np.int64)
    return np.concatenate([rows, np.zeros(n_pad - len(rows), dtype=np.int64)])


def _fit_torch(first, rows: list[Schedule], params: torch.Tensor) -> torch.Tensor:
    """Batched matmuls over all models in lockstep; a model whose schedule is over sits out."""
    trainer = _TorchTrainer(first, rows, params)
    for p in range(max(r.passes for r in trainer.rows)):
        orders = trainer.pass_orders(p)
        for j in range(int(trainer.per_pass.max())):
            trainer.step(orders, p, j)
    out = torch.empty_like(trainer.params)
    out[torch.tensor(trainer.order, device=trainer.device)] = trainer.params
    return out.cpu()


class _TorchTrainer:
    """The torch trainer's state: every model's data, keys and Adam moments, stacked."""

    def __init__(self, first, rows: list[Schedule], params: torch.Tensor) -> None:
        cfg = self.cfg = first.config
        self.device = device = torch.device(cfg.device)
        self.sizes, self.b = first.sizes, cfg.batch_size
        self.order = sorted(range(len(rows)), key=lambda i: -rows[i].steps_per_pass)  # live models: a leading slice
        self.rows = rows = [rows[i] for i in self.order]
        m = len(rows)
        self.params = params[self.order].to(device).contiguous()
        self.n_pad = n_pad = max(r.steps_per_pass for r in rows) * self.b
        self.x_all = torch.zeros(m, n_pad, first.obs_size, device=device)
        self.y_all = torch.zeros(m, n_pad, rows[0].y.shape[1], device=device)
        for i, r in enumerate(rows):
            self.x_all[i, : len(r.x)], self.y_all[i, : len(r.y)] = torch.from_numpy(r.x), torch.from_numpy(r.y)
        self.counts = torch.tensor([len(r.x) for r in rows], device=device)
        self.per_pass = np.array([r.steps_per_pass for r in rows])
        self.totals = np.array([r.total for r in rows])
        self.keep = torch.tensor([r.keep for r in rows], device=device)  # (models, layers)
        self.threshold = torch.tensor([[streams.keep_threshold(k) if k < 1 else 2**32 for k in r.keep] for r in rows],
                                      device=device)
        self.dropout = any(k < 1 for r in rows for k in r.keep) or cfg.concrete
        self.concrete = ConcreteStep(self.sizes, cfg, self.counts.to(torch.float64)) if cfg.concrete else None
        self.adam_m, self.adam_v = torch.zeros_like(self.params), torch.zeros_like(self.params)
        self.wd = 0.0 if cfg.concrete else cfg.weight_decay
        self.horizon = int(self.totals.max()) + 1
        steps_t = torch.arange(self.horizon, dtype=torch.float64)
        (b1, b2), lr = cfg.betas, cfg.learning_rate
        self.corr1 = (lr / (1 - b1**steps_t)).float().to(device)  # entry t: after t updates (t >= 1)
        self.corr2 = (1 / (1 - b2**steps_t)).float().to(device)
        self.positions = torch.arange(n_pad, device=device)
        self.rows_index = torch.arange(m, device=device)
        self.mask_keys = np.array([r.mask_key for r in rows], dtype=np.uint64)
        self.order_keys = np.array([r.order_key for r in rows], dtype=np.uint64)
        self.boot = torch.from_numpy(np.stack([_rows_read(r, n_pad) for r in rows])).to(device)

    def pass_orders(self, p: int) -> torch.Tensor:
        """Every model's minibatch order of pass p at once: a stable argsort of its hash keys, padding last."""
        seeds = torch.as_tensor(streams.stream_seeds(self.order_keys, np.full(len(self.rows), p)).astype(np.int64),
                                device=self.device)
        keys = _dropout_bits(seeds, self.n_pad, self.device)
        keys = torch.where(self.positions[None, :] < self.counts[:, None], keys, 2**32)
        return torch.gather(self.boot, 1, torch.argsort(keys, dim=1, stable=True))

    def noise(self, k: int, t: np.ndarray) -> list[torch.Tensor] | None:
        """The leading k models' dropout scales (or Concrete uniforms) at their update counts t."""
        if not self.dropout:
            return None
        counters = t[:k, None].astype(np.uint64) * np.uint64(streams.LAYER_SLOTS) + np.arange(
            len(self.sizes), dtype=np.uint64)[None, :]
        seeds = streams.stream_seeds(self.mask_keys[:k, None], counters)  # (k, layers)
        noise = []
        for layer, (fan_in, _) in enumerate(self.sizes):
            seed = torch.as_tensor(seeds[:, layer].astype(np.int64), device=self.device)
            h = _dropout_bits(seed, self.b * fan_in, self.device).view(k, self.b, fan_in)
            if self.concrete is not None:
                noise.append(((h >> 8).float() + 0.5) * 2.0**-24)
            else:
                noise.append(torch.where(h < self.threshold[:k, layer, None, None], 1.0 / self.keep[:k, layer, None, None],
                                         0.0))
        return noise

    def step(self, orders: torch.Tensor, p: int, j: int) -> None:
        """Minibatch j of pass p for every model still training."""
        b = self.b
        t = p * self.per_pass + j  # each model's update count so far
        active = (j < self.per_pass) & (t < self.totals)
        if not active.any():
            return
        k = int(np.flatnonzero(active).max()) + 1
        idx = orders[:k, j * b : (j + 1) * b]
        x = self.x_all[self.rows_index[:k, None], idx]
        y = self.y_all[self.rows_index[:k, None], idx]
        valid = (self.positions[j * b : (j + 1) * b][None, :] < self.counts[:k, None]).float()
        scale = valid / valid.sum(-1, keepdim=True).clamp(min=1)
        noise = self.noise(k, t)
        pk = self.params[:k]
        if self.concrete is not None:
            grad = self.concrete.gradient(pk, x, y, scale, noise)
        else:
            grad = loss_gradient(pk, self.sizes, x, y, scale, noise, self.cfg.loss, self.cfg.output_bound)
        if self.wd:
            grad = grad + self.wd * pk
        live = torch.as_tensor(active[:k], device=self.device).float()[:, None]
        tc = torch.as_tensor(np.minimum(t[:k] + 1, self.horizon - 1), device=self.device)
        b1, b2 = self.cfg.betas
        self.adam_m[:k].lerp_(grad, (1 - b1) * live)
        self.adam_v[:k].lerp_(grad * grad, (1 - b2) * live)
        denom = (self.adam_v[:k] * self.corr2[tc][:, None]).sqrt_().add_(EPS)
        pk.addcdiv_(self.adam_m[:k] * (self.corr1[tc][:, None] * live), denom, value=-1.0)


"""The CPU training kernel (kernel.cpp), compiled once per network shape with the system's
C++ compiler and cached; `available()` says whether it can be used here.

The kernel is a plain shared library called through ctypes (no Python in the training loop,
no torch headers to compile against); it runs each model's whole schedule on one thread,
models spread over `threads` threads.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from dropdagger.novice.config import ADAM_EPS, NoviceConfig
from dropdagger.tasks import compiled

SOURCE = Path(__file__).with_name("kernel.cpp")
FLAGS = (*compiled.OPTIMISE, *(("-mprefer-vector-width=512",) if compiled.X86 else ()), "-ffp-contract=fast",
         "-pthread")
VARIANTS = {"generic": 0, "avx2": 1, "avx512": 2}
"""The kernel's builds (its DD_VARIANT): register blocking and vector width for a register file."""


def variant() -> str:
    """The kernel build for this CPU, from the instruction sets the compiler's -march=native
    enables here: "avx512" (16-float registers, 32 of them), "avx2" (AVX2 and FMA: 8 floats,
    16 registers) or "generic"; $DROPDAGGER_KERNEL_VARIANT picks one (to compare them: a
    variant this CPU cannot run crashes)."""
    forced = os.environ.get("DROPDAGGER_KERNEL_VARIANT", "")
    if forced:
        if forced not in VARIANTS:
            raise ValueError(f"DROPDAGGER_KERNEL_VARIANT must be one of {sorted(VARIANTS)}, got {forced!r}")
        return forced
    found = compiled.features(flags=FLAGS)
    if "avx512f" in found:
        return "avx512"
    if {"avx2", "fma"} <= found:
        return "avx2"
    return "generic"


@dataclasses.dataclass(frozen=True)
class Kernel:
    """What one compiled kernel is built for: the layer widths (observations to actions), the
    minibatch and the loss."""

    sizes: tuple[int, ...]
    batch: int
    cross_entropy: bool

    @classmethod
    def of(cls, obs_size: int, act_size: int, config: NoviceConfig) -> Kernel:
        """The kernel a novice with `config` trains and samples with."""
        return cls((int(obs_size), *config.hidden, int(act_size)), int(config.batch_size),
                   config.loss == "cross_entropy")

    @property
    def defines(self) -> tuple[str, ...]:
        return (f"-DDD_SIZES={','.join(map(str, self.sizes))}", f"-DDD_BATCH={self.batch}",
                f"-DDD_CROSS_ENTROPY={int(self.cross_entropy)}", f"-DDD_VARIANT={VARIANTS[variant()]}")


class Model(Protocol):
    """One model's training as the kernel reads it (`training.Schedule`)."""

    x: np.ndarray
    y: np.ndarray
    boot: np.ndarray | None
    total: int
    mask_key: int
    order_key: int
    keep: tuple[float, ...]


@functools.cache
def library(kernel: Kernel) -> ctypes.CDLL:
    """The kernel for one network shape, compiled on first use (a few seconds) and cached."""
    lib = compiled.build(SOURCE, FLAGS, kernel.defines)
    pointers = ctypes.POINTER(ctypes.c_void_p)
    lib.dd_train.argtypes = [ctypes.c_int, ctypes.c_int, pointers, pointers, pointers, ctypes.c_void_p, ctypes.c_void_p,
                             pointers,
                             pointers, pointers, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int,
                             ctypes.c_int, ctypes.c_float, ctypes.c_float, ctypes.c_float, ctypes.c_float,
                             ctypes.c_float]
    lib.dd_train.restype = ctypes.c_int
    lib.dd_sample.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                              ctypes.c_int64, ctypes.c_int64, ctypes.c_uint64, ctypes.c_uint64, ctypes.c_void_p]
    lib.dd_sample.restype = ctypes.c_int
    lib.dd_param_count.restype = ctypes.c_int
    return lib


@functools.cache
def available() -> bool:
    """Whether the native kernel builds and loads here (else training runs on torch); off where
    $DROPDAGGER_TRAINER is "torch" or all compiled code is (`compiled.enabled`)."""
    if os.environ.get("DROPDAGGER_TRAINER", "").lower() == "torch" or not compiled.enabled():
        return False
    try:
        library(PROBE[0])
        return True
    except (RuntimeError, OSError) as err:
        warnings.warn(f"the native training kernel is unavailable ({err}); training runs on torch, slower",
                      RuntimeWarning, stacklevel=2)
        return False


PROBE = (Kernel((20, 64, 64, 32, 6), 32, False), 4, 8)
"""What `training.self_check` trains (the kernel, models, steps)."""


def _pointers(arrays: Sequence[np.ndarray | None]):
    return (ctypes.c_void_p * len(arrays))(*[None if a is None else a.ctypes.data for a in arrays])


def train(kernel: Kernel, config: NoviceConfig, models: Sequence[Model], params: np.ndarray, adam_m: np.ndarray,
          adam_v: np.ndarray, passes: tuple[int, int], threads: int) -> None:
    """Trains `models` (rows of `params`, updated in place with their Adam moments, with
    `config`'s optimiser) over passes [begin, end), model i up to Adam step models[i].total.
    A model's x (n, in) and y (n, out or 1) are float32, its boot int64 or None, its keep the
    keep rate per weight layer."""
    lib = library(kernel)
    n = len(models)
    for name, array, dtype in (("params", params, np.float32), ("adam_m", adam_m, np.float32),
                               ("adam_v", adam_v, np.float32)):
        if array.dtype != dtype or not array.flags.c_contiguous or array.shape != (n, lib.dd_param_count()):
            raise ValueError(f"{name} must be a C-contiguous float32 array of shape ({n}, {lib.dd_param_count()})")
    xs, ys, boots = [m.x for m in models], [m.y for m in models], [m.boot for m in models]
    for x, y, boot in zip(xs, ys, boots):
        if x.dtype != np.float32 or y.dtype != np.float32 or not (x.flags.c_contiguous and y.flags.c_contiguous):
            raise ValueError("xs and ys must be C-contiguous float32 arrays")
        if boot is not None and (boot.dtype != np.int64 or len(boot) != len(x)):
            raise ValueError("bootstrap rows must be int64 arrays as long as their data")
    # Everything the kernel reads stays referenced here until it returns.
    counts = np.array([len(x) for x in xs], dtype=np.int64)
    total = np.asarray([m.total for m in models], dtype=np.int64)
    masks = np.asarray([m.mask_key for m in models], dtype=np.uint64)
    orders = np.asarray([m.order_key for m in models], dtype=np.uint64)
    keep = np.ascontiguousarray([m.keep for m in models], dtype=np.float32)
    layers = len(kernel.sizes) - 1
    if keep.shape != (n, layers):
        raise ValueError(f"keeps must be ({n}, {layers}): a keep rate per model and weight layer, got {keep.shape}")
    hyper = (config.learning_rate, *config.betas, ADAM_EPS, config.weight_decay)
    code = lib.dd_train(
        n, int(threads), _pointers(xs), _pointers(ys), _pointers(boots), counts.ctypes.data, total.ctypes.data,
        _pointers(list(params)), _pointers(list(adam_m)), _pointers(list(adam_v)),
        masks.ctypes.data, orders.ctypes.data, keep.ctypes.data, int(passes[0]), int(passes[1]), *map(float, hyper),
    )
    if code != 0:
        raise RuntimeError(f"the native training kernel failed with code {code}")


def sample(kernel: Kernel, params: np.ndarray, keeps: np.ndarray, x: np.ndarray, n: int, key: int, call: int,
           threads: int) -> np.ndarray:
    """n MC-dropout forward passes of normalised states x (rows, in): (n, rows, out) outputs,
    sample i drawn by member i % members of `params` (members, P) with keeps (members, layers)."""
    lib = library(kernel)
    sizes = kernel.sizes
    params = np.ascontiguousarray(params, dtype=np.float32)
    keeps = np.ascontiguousarray(keeps, dtype=np.float32)
    x = np.ascontiguousarray(x, dtype=np.float32)
    if params.ndim != 2 or params.shape[1] != lib.dd_param_count() or keeps.shape != (len(params), len(sizes) - 1):
        raise ValueError(f"params must be (members, {lib.dd_param_count()}) with keeps (members, {len(sizes) - 1})")
    out = np.empty((int(n), len(x), sizes[-1]), dtype=np.float32)
    code = lib.dd_sample(len(params), int(threads), params.ctypes.data, keeps.ctypes.data, x.ctypes.data, len(x),
                         int(n), ctypes.c_uint64(key), ctypes.c_uint64(call), out.ctypes.data)
    if code != 0:
        raise RuntimeError(f"the native sampling kernel failed with code {code}")
    return out

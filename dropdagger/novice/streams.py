"""Counter-based random numbers for training: dropout masks, minibatch orders, bootstraps.

Every random number a novice's training uses is a hash of (its key, a counter), not a draw
from a generator: a model's masks and minibatches depend only on its own key, so it trains
to the same weights alone or beside others, on any backend, thread count or resume point.
The native kernel (kernel.cpp) implements the same functions; tests check that they agree.

  splitmix64 (Steele, Lea and Flood, 2014) derives 64-bit keys and per-step seeds;
  fmix32 (MurmurHash3's finaliser) turns seed + index * golden into 32 uniform bits.
"""

from __future__ import annotations

import numpy as np
import torch

GOLDEN32 = 0x9E3779B9
MASK32 = 0xFFFFFFFF
MASK64 = (1 << 64) - 1
LAYER_SLOTS = 64  # mask counters are step * 64 + layer: up to 64 weight layers


def splitmix64(x: int) -> int:
    """SplitMix64's output function of the 64-bit integer x."""
    z = (x + 0x9E3779B97F4A7C15) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def splitmix64_array(x: np.ndarray) -> np.ndarray:
    """`splitmix64` of a uint64 array (numpy's uint64 arithmetic wraps, as C's does)."""
    with np.errstate(over="ignore"):
        z = x.astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def stream_seeds(key: int | np.ndarray, counters: np.ndarray) -> np.ndarray:
    """The 32-bit seeds (uint32) of `counters` (uint64 array) in the stream `key` (or in
    streams `key`, an array broadcast against `counters`)."""
    with np.errstate(over="ignore"):
        mixed = np.asarray(key, dtype=np.uint64) + splitmix64_array(np.asarray(counters, dtype=np.uint64))
    return (splitmix64_array(mixed) & np.uint64(MASK32)).astype(np.uint32)


def fmix32(h: np.ndarray) -> np.ndarray:
    """MurmurHash3's 32-bit finaliser of a uint32 array."""
    h = h.astype(np.uint32)
    with np.errstate(over="ignore"):
        h ^= h >> np.uint32(16)
        h *= np.uint32(0x85EBCA6B)
        h ^= h >> np.uint32(13)
        h *= np.uint32(0xC2B2AE35)
        h ^= h >> np.uint32(16)
    return h


def fmix32_torch(h: torch.Tensor) -> torch.Tensor:
    """`fmix32` of an int64 tensor holding 32-bit values (any device); int64 products wrap,
    and only their low 32 bits are kept."""
    h = h ^ (h >> 16)
    h = (h * 0x85EBCA6B) & MASK32
    h = h ^ (h >> 13)
    h = (h * 0xC2B2AE35) & MASK32
    return h ^ (h >> 16)


def bits(seed: np.ndarray | int, count: int) -> np.ndarray:
    """32 random bits for indices 0..count-1 under each seed: (..., count) uint32."""
    index = np.arange(count, dtype=np.uint32) * np.uint32(GOLDEN32)
    with np.errstate(over="ignore"):
        return fmix32(np.asarray(seed, dtype=np.uint32)[..., None] + index)


def model_keys(seed: int, member: int) -> tuple[int, int, int]:
    """(mask, order, bootstrap) keys of ensemble member `member` of a novice trained from `seed`."""
    base = splitmix64((splitmix64(int(seed) & MASK64) + int(member)) & MASK64)
    return tuple(splitmix64((base + tag) & MASK64) for tag in (1, 2, 3))  # type: ignore[return-value]


def pass_order(order_key: int, epoch: int, n: int) -> np.ndarray:
    """The minibatch order of training pass `epoch` over n examples: a stable argsort of hash keys."""
    keys = bits(stream_seeds(order_key, np.array([epoch]))[0], n)
    return np.argsort(keys, kind="stable")


def bootstrap_rows(boot_key: int, n: int) -> np.ndarray:
    """A bootstrap resample of n rows (with replacement): floor(u32 * n / 2^32)."""
    draws = bits(stream_seeds(boot_key, np.array([0]))[0], n).astype(np.uint64)
    return ((draws * np.uint64(n)) >> np.uint64(32)).astype(np.int64)


def keep_threshold(keep: float) -> int:
    """A unit is kept where its 32 bits are below this: floor(keep * 2^32), as the kernel does."""
    return int(min(np.floor(float(np.float32(keep)) * 2.0**32), float(MASK32)))

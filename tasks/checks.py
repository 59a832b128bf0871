"""Argument checks shared by the tasks and the library (`dropdagger.util.checks`): one message style,
naming the value and what was expected."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

INTEGERS = (int, np.integer)
REALS = (int, float, np.integer, np.floating)


def is_integer(value: object) -> bool:
    """An int (or numpy integer), not a bool."""
    return isinstance(value, INTEGERS) and not isinstance(value, (bool, np.bool_))


def is_real(value: object) -> bool:
    """A finite int or float (or numpy number), not a bool."""
    return isinstance(value, REALS) and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)


def integer(name: str, value: object, minimum: int = 1, maximum: int | None = None) -> int:
    """Returns `value` as an int if it is an integer in [minimum, maximum], else raises ValueError."""
    if not is_integer(value) or value < minimum or (maximum is not None and value > maximum):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name} must be an integer {bound}, got {value!r}")
    return int(value)


def real(name: str, value: object, ok: Callable[[float], bool] = lambda v: True, expected: str = "a finite number",
         finite: bool = True) -> float:
    """Returns `value` as a float if it is a number (finite unless `finite` is False; never NaN)
    satisfying `ok`, else raises ValueError."""
    number = isinstance(value, REALS) and not isinstance(value, (bool, np.bool_)) and not math.isnan(value)
    if not (is_real(value) if finite else number) or not ok(float(value)):
        raise ValueError(f"{name} must be {expected}, got {value!r}")
    return float(value)


def interval(name: str, value: object, low: float, high: float = math.inf, low_open: bool = True,
             high_open: bool = False) -> float:
    """Returns `value` as a float if it is a finite number in the interval, else raises
    ValueError naming it, e.g. "must be a finite number in (0, 1]"."""
    above = (lambda v: v > low) if low_open else (lambda v: v >= low)
    below = (lambda v: v < high) if high_open else (lambda v: v <= high)
    text = f"{'(' if low_open else '['}{low}, {high}{')' if high_open or high == math.inf else ']'}"
    return real(name, value, lambda v: above(v) and below(v), f"a finite number in {text}")


def boolean(name: str, value: object) -> bool:
    """Returns `value` if it is a bool, else raises ValueError (1 and "yes" are not booleans)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def _array(name: str, value: object, shape: tuple[int, ...], kinds: str, expected: str) -> np.ndarray:
    """`value` as an array if its dtype kind is one of `kinds` and its shape `shape`, else ValueError."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError, RuntimeError):  # ragged lists, objects numpy cannot read
        array = None
    if array is None or array.dtype.kind not in kinds or array.shape != tuple(shape):
        got = f"an array of shape {array.shape} and dtype {array.dtype}" if array is not None else repr(value)[:80]
        raise ValueError(f"{name} must be {expected} of shape {tuple(shape)}, got {got}")
    return array


def finite_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """Returns `value` as an array if it holds finite numbers (not booleans) of `shape`, else
    raises ValueError (a plugin's answer checked before it acts, so its fault names it)."""
    array = _array(name, value, shape, "iuf", "finite numbers")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite numbers, got {array[~np.isfinite(array)][0]} among them")
    return array


def boolean_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """Returns `value` as an array if it holds booleans of `shape`, else raises ValueError
    (0.5 or NaN is not a decision: cast to bool, both would read as True)."""
    return _array(name, value, shape, "b", "booleans")


SEEDS = 2**32
"""Seeds of an environment are integers in [0, SEEDS) (dm_control's RandomState takes 32 bits)."""


def is_seed(value: object) -> bool:
    """Whether `value` can seed an environment: an integer (not a bool) in [0, SEEDS)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and 0 <= value < SEEDS
MAX_ENVS = 65_536
"""The most environments one batch holds (each is a whole simulation with its own memory)."""


def batch_seeds(seeds: Sequence[int] | None, num_envs: int) -> np.ndarray:
    """`seeds` as num_envs integers in [0, 2**32); None: a random s and s + arange(num_envs)."""
    integer("num_envs", num_envs, 1, MAX_ENVS)
    if seeds is None:
        start = int(np.random.SeedSequence().generate_state(1)[0])
        return (start + np.arange(num_envs, dtype=np.int64)) % SEEDS
    try:
        values = list(seeds)
    except TypeError as err:  # a single number, not one per environment
        raise ValueError(f"seeds must be a sequence of num_envs={num_envs} integers (one per environment), "
                         f"got {seeds!r}") from err
    if len(values) != num_envs:
        raise ValueError(f"seeds must hold num_envs={num_envs} seeds, got {len(values)}")
    for seed in values:
        if not is_seed(seed):
            raise ValueError(f"seeds must be integers in [0, 2**32), got {seed!r}")
    return np.array(values, dtype=np.int64)

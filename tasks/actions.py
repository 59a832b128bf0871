"""Action checking shared by every task: one clear error instead of a silent bad step."""

from __future__ import annotations

import numpy as np
from dm_env import specs


def validate_action(action: object, spec: specs.BoundedArray) -> np.ndarray:
    """Returns `action` as a float64 array clipped to `spec`'s bounds.

    Raises `ValueError` for a wrong shape, a non-numeric dtype, or NaN/inf entries.
    Out-of-range values are clipped (as MuJoCo clamps `ctrlrange`), not refused, so that
    a policy whose outputs overshoot slightly still drives the system.
    """
    if type(action) is np.ndarray and action.dtype.kind == "f" and action.shape == spec.shape:
        array = action.astype(np.float64)  # the usual call: a policy's float array, checked below
    else:
        array = _checked_array(action, spec)
    if not np.isfinite(array).all():
        raise ValueError(f"action must be finite, got {array.tolist()}")
    return np.minimum(np.maximum(array, spec.minimum), spec.maximum)


def _checked_array(action: object, spec: specs.BoundedArray) -> np.ndarray:
    """`action` as float64, or ValueError for a wrong dtype or shape."""
    array = np.asarray(action)
    if array.dtype == object or not (
        np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
    ):
        raise ValueError(
            f"action must be a real numeric array of shape {spec.shape}, got dtype {array.dtype}"
        )
    if array.shape != spec.shape:
        raise ValueError(f"action must have shape {spec.shape}, got shape {array.shape}")
    return array.astype(np.float64)

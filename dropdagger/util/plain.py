"""An object's settings as plain JSON data, for run identities: its attributes that hold numbers,
strings, booleans, None, arrays, tensors or torch modules (large ones by a digest), and dicts,
namespaces or dataclasses of them. Random streams, functions and other objects are no settings:
a plugin that keeps one (a closure with its gain) names its settings in its own `identity`."""

from __future__ import annotations

import dataclasses
import hashlib
import types
from collections.abc import Collection, Mapping

import numpy as np

PLAIN = (bool, int, float, str, type(None))
NO_SETTING = object()
"""What `plain` gives for a value that is no setting."""


def plain(value: object) -> object:
    """`value` as JSON data where it is a setting, else `NO_SETTING`: a number, string, boolean or
    None; up to 64 of them in a list, tuple or array; a larger array, tensor or torch module by its
    shape and a digest of its numbers; a dict with string keys, a namespace or a dataclass by
    their fields, where each is a setting."""
    if hasattr(value, "detach") and hasattr(value, "numpy"):  # a torch tensor (util imports no torch)
        value = value.detach().cpu().numpy()
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return repr(value)
    if isinstance(value, PLAIN):
        return value
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and (value.ndim > 2 or value.size > 64):
        return {"shape": list(value.shape), "sha256": hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest()}
    if isinstance(value, (tuple, list, np.ndarray)) and np.ndim(value) <= 2 and np.size(value) <= 64:
        return _all([plain(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)])
    if hasattr(value, "state_dict") and callable(value.state_dict):  # a torch module: its weights
        state = {k: plain(v) for k, v in value.state_dict().items()}
        return _all({"module": type(value).__qualname__, **state}) if state else NO_SETTING
    if isinstance(value, Mapping) and all(isinstance(k, str) for k in value):
        return _all({k: plain(v) for k, v in sorted(value.items())})
    if isinstance(value, types.SimpleNamespace) or dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _all({k: plain(v) for k, v in sorted(vars(value).items())})
    return NO_SETTING


def _all(found: list | dict) -> object:
    """`found` where every item is a setting, else `NO_SETTING`."""
    items = found.values() if isinstance(found, dict) else found
    return NO_SETTING if any(v is NO_SETTING for v in items) else found


def settings_of(obj: object, skip: Collection[str] = ()) -> dict:
    """`obj`'s instance attributes that are settings (`plain`), by name: public ones and those of
    one leading underscore (never dunder names or `skip`)."""
    found = {name: plain(value) for name, value in sorted(vars(obj).items())
             if name not in skip and not name.startswith("__")}
    return {name: value for name, value in found.items() if value is not NO_SETTING}

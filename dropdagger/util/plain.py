"""An object's settings as plain JSON data, for run identities: its attributes that hold a
number, string, boolean, None or a short list of them (arrays, models and streams are no
settings: an expert with weights or a rule with learned parts names those itself)."""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

PLAIN = (bool, int, float, str, type(None))
NO_SETTING = object()
"""What `plain` gives for a value that is no setting."""


def plain(value: object) -> object:
    """`value` as JSON data where it is a setting (a number, string, boolean, None or up to 64
    of them), else `NO_SETTING`."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return repr(value)
    if isinstance(value, PLAIN):
        return value
    if isinstance(value, (tuple, list, np.ndarray)) and np.ndim(value) <= 2 and np.size(value) <= 64:
        items = [plain(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
        return NO_SETTING if any(v is NO_SETTING for v in items) else items
    return NO_SETTING


def settings_of(obj: object, skip: Collection[str] = (), private: bool = False) -> dict:
    """`obj`'s instance attributes that are settings (`plain`), by name: the public ones, and
    with `private` those of one leading underscore too (never dunder names or `skip`)."""
    found = {name: plain(value) for name, value in sorted(vars(obj).items())
             if name not in skip and not name.startswith("__") and (private or not name.startswith("_"))}
    return {name: value for name, value in found.items() if value is not NO_SETTING}

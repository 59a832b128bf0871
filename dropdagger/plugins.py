"""Code from outside the package: objects named ``"module:attribute"`` (a course's own rule,
task or expert, importable from the Python path), and those that installed packages register
through entry points in the groups ``dropdagger.rules``, ``dropdagger.tasks`` and
``dropdagger.experts``.

In a package's ``pyproject.toml``::

    [project.entry-points."dropdagger.rules"]
    close_enough = "coursework.rules:CloseEnough"      # a DecisionRule subclass
    [project.entry-points."dropdagger.tasks"]
    point_reach = "coursework.point_reach"             # a domain module with a SUITE
    [project.entry-points."dropdagger.experts"]
    point_reach = "coursework.point_reach:expert"      # expert(env=None, **options) -> Expert
"""

from __future__ import annotations

import importlib
import re
from importlib import metadata

SPEC = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


def is_spec(name: object) -> bool:
    """Whether `name` has the form "module:attribute"."""
    return isinstance(name, str) and bool(SPEC.match(name))


def import_object(spec: str, what: str) -> object:
    """The object `spec` ("package.module:attribute") names.

    Raises:
      ValueError: for a malformed spec, a module that cannot be imported or a missing attribute,
        naming `what` was asked for.
    """
    if not is_spec(spec):
        raise ValueError(f"{what} {spec!r} is neither a registered name nor of the form 'module:attribute'")
    module_name, _, attribute = spec.partition(":")
    try:
        target = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"{what} {spec!r}: cannot import {module_name!r} ({err}); is it installed or on the path?") from err
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ValueError(f"{what} {spec!r}: {module_name!r} has no attribute {attribute!r}")
        target = getattr(target, part)
    return target


def entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    """The installed entry points of `group`, by name."""
    return {ep.name: ep for ep in metadata.entry_points(group=group)}

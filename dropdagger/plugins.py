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
import inspect
import re
import sys
from importlib import metadata

SPEC = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


def is_spec(name: object) -> bool:
    """Whether `name` has the form "module:attribute"."""
    return isinstance(name, str) and bool(SPEC.match(name))


def import_object(spec: str, what: str, kind: type | None = None) -> object:
    """The object `spec` ("package.module:attribute") names, checked before anyone calls it.

    Only what can be a plugin is loaded: a class (a subclass of `kind`, where given) or a
    Python function (a factory, whose result its caller checks), defined outside the standard
    library; ``builtins:print`` or ``os:system`` is refused, never called.

    Raises:
      ValueError: for a malformed spec, a module that cannot be imported or raises while
        importing, a missing attribute or an object that cannot be a plugin, naming `what`
        was asked for.
    """
    if not is_spec(spec):
        raise ValueError(f"{what} {spec!r} is neither a registered name nor of the form 'module:attribute'")
    module_name, _, attribute = spec.partition(":")
    try:
        target = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"{what} {spec!r}: cannot import {module_name!r} ({err}); is it installed or on the path?") from err
    except Exception as err:  # noqa: BLE001 - any fault of the plugin's module, named
        raise ValueError(f"{what} {spec!r}: importing {module_name!r} raised {type(err).__name__}: {err}") from err
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ValueError(f"{what} {spec!r}: {module_name!r} has no attribute {attribute!r}")
        target = getattr(target, part)
    return loadable(target, f"{what} {spec!r}", kind)


def loadable(target: object, name: str, kind: type | None = None) -> object:
    """`target` if it can be a plugin (see `import_object`), else ValueError naming it as `name`."""
    expected = f"a subclass of {kind.__name__} or a function" if kind is not None else "a class or a function"
    if not (inspect.isclass(target) or inspect.isfunction(target)):
        raise ValueError(f"{name} must be {expected} of your own, got {target!r}")
    if str(getattr(target, "__module__", "")).split(".")[0] in sys.stdlib_module_names:
        raise ValueError(f"{name} is {target!r} of the standard library, not {expected} of your own")
    if kind is not None and inspect.isclass(target) and not issubclass(target, kind):
        raise ValueError(f"{name} must be {expected}, got the class {target.__qualname__}")
    return target


def load_entry_point(point: metadata.EntryPoint, what: str, kind: type | None = None) -> object:
    """The object an installed package's entry point names, checked like `import_object`'s."""
    try:
        target = point.load()
    except Exception as err:  # noqa: BLE001 - any fault of the package's module, named
        raise ValueError(f"{what} {point.name!r} ({point.value}, installed): loading it raised "
                         f"{type(err).__name__}: {err}") from err
    return loadable(target, f"{what} {point.name!r} ({point.value}, installed)", kind)


def entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    """The installed entry points of `group`, by name."""
    return {ep.name: ep for ep in metadata.entry_points(group=group)}

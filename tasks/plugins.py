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

`Registry` is the one lookup by name that rules, tasks, experts and novice modules share. It
lives in the task layer, which imports nothing else of dropdagger, so the tasks can use it.
"""

from __future__ import annotations

import importlib
import inspect
import re
import sys
from collections.abc import Callable, Iterator, MutableMapping
from importlib import metadata
from typing import Generic, TypeVar

T = TypeVar("T")

SPEC = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


class NotImportable(ValueError):
    """A plugin's module that cannot be imported where the code runs (not installed, not on the
    path): told apart so that a caller can say where it was looked for (a Dask worker)."""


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
        raise NotImportable(f"{what} {spec!r}: cannot import {module_name!r} ({err}); is it installed or on the path?") from err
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


def load_entry_point(point: metadata.EntryPoint, what: str, kind: type | None = None, plugin: bool = True) -> object:
    """The object an installed package's entry point names, checked like `import_object`'s
    (`plugin=False`: any object, e.g. a task domain's module, for the caller to check)."""
    try:
        target = point.load()
    except Exception as err:  # noqa: BLE001 - any fault of the package's module, named
        raise ValueError(f"{what} {point.name!r} ({point.value}, installed): loading it raised "
                         f"{type(err).__name__}: {err}") from err
    return loadable(target, f"{what} {point.name!r} ({point.value}, installed)", kind) if plugin else target


def unknown(what: str, name: object, names: list[str], form: str | None) -> str:
    """The one message for a name no registry of `what` knows, listing the valid `names` (and
    the ``module:attribute`` `form`, where one is accepted); the command line's early checks
    (`dropdagger.util.names`) give the same."""
    alternative = f", or '{form}'" if form is not None else ""
    return f"unknown {what} {name!r}; valid {what}s: {names}{alternative}"


def entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    """The installed entry points of `group`, by name."""
    return {ep.name: ep for ep in metadata.entry_points(group=group)}


class Registry(MutableMapping[str, T], Generic[T]):
    """Objects of one kind by name: the package's own, those added in this process, installed
    packages' (entry points of `group`, loaded on first use) and ``"module:attribute"`` names.

    As a mapping it holds the built-ins and additions; `names` also lists what installed
    packages offer (loaded by `lookup` on first use and kept apart). `check(obj, name)` returns the object to keep or raises
    ValueError; it runs on every addition, so a registered object is always a valid one.
    """

    def __init__(self, what: str, group: str, check: Callable[[object, str], T], kind: type | None = None,
                 form: str | None = "module:attribute", plugin: bool = True) -> None:
        """`form`: the ``"module:attribute"`` form `lookup` accepts (None: none); `plugin`: whether
        installed objects must be classes or functions (`loadable`; a task domain is a module)."""
        self.what, self.group, self._check, self._kind, self._form = what, group, check, kind, form
        self._plugin = plugin
        self._items: dict[str, T] = {}
        self._builtin: set[str] = set()
        self._installed: dict[str, T] = {}  # entry points loaded, kept apart from what is registered

    def add(self, name: str, obj: object, builtin: bool = False) -> T:
        """Registers `obj` as `name`; a built-in's name cannot be taken.

        Raises:
          ValueError: for a malformed or taken name, or an object `check` refuses.
        """
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"a {self.what} name must be an identifier, got {name!r}")
        if name in self._builtin and not builtin:
            raise ValueError(f"{self.what} {name!r} is the package's own; choose another name")
        checked = self._check(obj, f"{self.what} {name!r}")
        self._items[name] = checked
        if builtin:
            self._builtin.add(name)
        return checked

    def installed(self) -> dict[str, metadata.EntryPoint]:
        """Installed packages' entry points of this registry's group, by name."""
        return entry_points(self.group)

    def names(self) -> list[str]:
        """Every name `lookup` accepts besides ``"module:attribute"``."""
        return sorted(set(self._items) | set(self.installed()))

    def lookup(self, name: str) -> T:
        """The object of `name`: registered, installed (loaded on first use and kept apart) or
        ``"module:attribute"`` (imported and checked, not registered).

        Raises:
          ValueError: for an unknown name, naming the valid ones, or an object `check` refuses.
        """
        if name in self._items:
            return self._items[name]
        if name in self._installed:
            return self._installed[name]
        installed = self.installed()
        if isinstance(name, str) and name in installed:
            point = installed[name]
            target = load_entry_point(point, self.what, self._kind, self._plugin)
            loaded = self._check(target, f"{self.what} {name!r} ({point.value})")
            self._installed[name] = loaded
            return loaded
        if self._form is not None and is_spec(name):
            return self._check(import_object(name, self.what, self._kind), f"{self.what} {name!r}")
        raise ValueError(unknown(self.what, name, self.names(), self._form))

    def __getitem__(self, name: str) -> T:
        return self._items[name]

    def __setitem__(self, name: str, obj: T) -> None:
        self.add(name, obj)

    def __delitem__(self, name: str) -> None:
        if name in self._builtin:
            raise ValueError(f"{self.what} {name!r} is the package's own and cannot be removed")
        del self._items[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"Registry({self.what!r}: {sorted(self._items)})"

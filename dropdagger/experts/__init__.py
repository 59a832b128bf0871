"""Experts by domain: `load("dubins_room")`, `load("half_cheetah")`.

An expert is a callable on a task's observation dict that reads only the expert's view;
`expert.batch(observations)` labels a stack of observations at once.
"""

from __future__ import annotations

from collections.abc import Callable

from dropdagger.experts.base import Expert

from dropdagger import plugins

DOMAINS = ("dubins_room", "half_cheetah")
_LOADERS: dict[str, Callable[..., Expert]] = {}
ENTRY_POINTS = "dropdagger.experts"  # installed packages' experts: domain -> loader(env=None, **options)


def register(domain_name: str, loader: Callable[..., Expert]) -> None:
    """Makes `load(domain_name, env, **options)` call `loader(env=env, **options)`: the expert
    of a task domain of your own (see `tasks.register`)."""
    if not callable(loader):
        raise ValueError(f"an expert loader must be callable (env=None, **options) -> Expert, got {loader!r}")
    if domain_name in DOMAINS:
        raise ValueError(f"domain {domain_name!r} is the package's own; choose another name")
    _LOADERS[domain_name] = loader


def load(domain_name: str, env: object | None = None, load: str | None = None, **options: object) -> Expert:
    """Returns the expert for `domain_name`.

    Args:
      domain_name: "dubins_room", "half_cheetah", a domain registered with `register`, or one
        an installed package names (entry points of the group ``dropdagger.experts``).
      env: an environment of the task, to match a task built with non-default parameters.
      load: "module:function", a loader of your own to call as `function(env=env, **options)`
        instead (for a task given as "module:factory").
      **options: the expert's own settings (its class's keyword arguments).

    Raises:
      ValueError: for an unknown domain, or a loader that does not give an Expert.
    """
    if load is not None:
        expert = plugins.import_object(load, "expert loader", Expert)(env=env, **options)
    elif domain_name == "dubins_room":
        from dropdagger.experts.dubins import DubinsExpert
        from dropdagger.experts.dubins_discrete import DiscreteDubinsExpert

        if env is None:
            return DubinsExpert(**options)
        if getattr(env.task, "action_values", None) is not None:  # exit_discrete declares its actions' values
            return DiscreteDubinsExpert.for_task(env, **options)
        return DubinsExpert.for_task(env, **options)
    elif domain_name == "half_cheetah":
        from dropdagger.experts.half_cheetah import HalfCheetahExpert

        if env is None:
            return HalfCheetahExpert.load(**options)
        return HalfCheetahExpert.for_task(env, **options)
    else:
        installed = plugins.entry_points(ENTRY_POINTS)
        if domain_name not in _LOADERS and domain_name in installed:
            register(domain_name, plugins.load_entry_point(installed[domain_name], "expert loader", Expert))
        if domain_name not in _LOADERS:
            valid = sorted(set(DOMAINS) | set(_LOADERS) | set(installed))
            raise ValueError(f"unknown domain {domain_name!r}; valid domains: {valid}, or load='module:function'")
        expert = _LOADERS[domain_name](env=env, **options)
    if not isinstance(expert, Expert):
        raise ValueError(f"the expert loader for {domain_name!r} gave {expert!r}, not an Expert")
    return expert


__all__ = ["DOMAINS", "Expert", "load", "register"]

"""Experts by name: `load("dubins_room")`, `load("half_cheetah")`, or `load(env=env)` for
the expert a task declares (`ImitationTask.expert`).

An expert is a callable on a task's observation dict that reads only the expert's view;
`expert.batch(observations)` labels a stack of observations at once. Every expert, the
package's own included, is a loader ``(env=None, **options) -> Expert`` in `EXPERTS`.
"""

from __future__ import annotations

from collections.abc import Callable

from dropdagger.experts.base import Expert
from dropdagger.tasks import plugins
from dropdagger.tasks.base import ImitationTask

ENTRY_POINTS = "dropdagger.experts"  # installed packages' experts: name -> loader(env=None, **options)
Loader = Callable[..., Expert]


def _checked_loader(loader: object, name: str) -> Loader:
    if not callable(loader):
        raise ValueError(f"{name}: an expert loader must be callable (env=None, **options) -> Expert, got {loader!r}")
    return loader


EXPERTS: plugins.Registry[Loader] = plugins.Registry("expert", ENTRY_POINTS, _checked_loader, Expert,
                                                     form="module:function")
"""Expert loaders by name: the package's, those `register`ed here, installed packages'."""


def _dubins(env: object = None, **options: object) -> Expert:
    """The Dubins-path planner, for the room of `env` (its parameters) or the default room."""
    from dropdagger.experts.dubins import DubinsExpert

    return DubinsExpert(**options) if env is None else DubinsExpert.for_task(env, **options)


def _dubins_discrete(env: object = None, **options: object) -> Expert:
    """The planner's action snapped to the nearest of a discrete room's declared levels."""
    from dropdagger.experts.dubins_discrete import DiscreteDubinsExpert

    if env is None:
        raise ValueError("the dubins_room_discrete expert needs the environment (its action levels)")
    return DiscreteDubinsExpert.for_task(env, **options)


def _half_cheetah(env: object = None, **options: object) -> Expert:
    """The shipped TRPO policy matching `env`'s frame skip and convention (default: rllab's, 5)."""
    from dropdagger.experts.half_cheetah import HalfCheetahExpert

    return HalfCheetahExpert.load(**options) if env is None else HalfCheetahExpert.for_task(env, **options)


for _name, _loader in (("dubins_room", _dubins), ("dubins_room_discrete", _dubins_discrete),
                       ("half_cheetah", _half_cheetah)):
    EXPERTS.add(_name, _loader, builtin=True)
DOMAINS = ("dubins_room", "half_cheetah")  # the package's task domains, each with its expert


def register(name: str, loader: Loader) -> None:
    """Makes `load(name, env, **options)` call `loader(env=env, **options)`: the expert of a
    task domain of your own (see `tasks.register`)."""
    EXPERTS.add(name, loader)


def declared(env: object) -> str | None:
    """The expert `env`'s task declares (`ImitationTask.expert`), or None."""
    task = getattr(env, "task", None)
    return task.expert if isinstance(task, ImitationTask) else None


def load(domain_name: str | None = None, env: object | None = None, load: str | None = None,
         **options: object) -> Expert:
    """Returns the expert of `domain_name`, or the one `env`'s task declares.

    Args:
      domain_name: a registered expert ("dubins_room", "half_cheetah", one added with
        `register` or by an installed package under the entry points ``dropdagger.experts``);
        a task domain whose task declares another expert of that domain (the room's discrete
        task, "dubins_room_discrete") gets the declared one. None: the declared one.
      env: an environment of the task, to match a task built with non-default parameters.
      load: "module:function", a loader of your own to call as `function(env=env, **options)`
        instead (for a task given as "module:factory").
      **options: the expert's own settings (its class's keyword arguments).

    Raises:
      ValueError: for an unknown expert, no name and no declaration, or a loader that does
        not give an Expert.
    """
    if load is not None:
        loader: Loader = plugins.import_object(load, "expert loader", Expert)
        name = load
    else:
        task_expert = declared(env)
        if domain_name is None and task_expert is None:
            raise ValueError(f"no expert named, and {env!r} declares none (ImitationTask.expert)")
        name = domain_name if domain_name is not None else task_expert
        if task_expert is not None and domain_name is not None and task_expert.startswith(domain_name + "_"):
            name = task_expert  # a domain's variant task names its own expert
        loader = EXPERTS.lookup(name)
    try:
        expert = loader(env=env, **options)
    except ValueError:  # the loader's own refusal, already worded
        raise
    except Exception as err:  # noqa: BLE001 - any fault of a loader's code, named
        if isinstance(err, TypeError) and options:  # settings it does not take: the caller names them
            raise
        raise ValueError(f"the expert loader {name!r} raised {type(err).__name__}: {err}") from err
    if not isinstance(expert, Expert):
        raise ValueError(f"the expert loader for {name!r} gave {expert!r}, not an Expert")
    return expert


__all__ = ["DOMAINS", "EXPERTS", "Expert", "declared", "load", "register"]

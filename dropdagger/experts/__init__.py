"""Experts by domain: `load("dubins_room")`, `load("half_cheetah")`.

An expert is a callable on a task's observation dict that reads only the expert's view;
`expert.batch(observations)` labels a stack of observations at once.
"""

from __future__ import annotations

from dropdagger.experts.base import Expert

DOMAINS = ("dubins_room", "half_cheetah")


def load(domain_name: str, env: object | None = None, **options: object) -> Expert:
    """Returns the expert for `domain_name`.

    Args:
      domain_name: "dubins_room" or "half_cheetah".
      env: an environment of the task, to match a task built with non-default parameters.
      **options: the expert's own settings (its class's keyword arguments).

    Raises:
      ValueError: for an unknown domain or option.
    """
    if domain_name == "dubins_room":
        from dropdagger.experts.dubins import DiscreteDubinsExpert, DubinsExpert

        if env is None:
            return DubinsExpert(**options)
        if getattr(env.task, "action_values", None) is not None:  # exit_discrete declares its actions' values
            return DiscreteDubinsExpert.for_task(env, **options)
        return DubinsExpert.for_task(env, **options)
    if domain_name == "half_cheetah":
        from dropdagger.experts.half_cheetah import HalfCheetahExpert

        if env is None:
            return HalfCheetahExpert.load(**options)
        return HalfCheetahExpert.for_task(env, **options)
    raise ValueError(f"unknown domain {domain_name!r}; valid domains: {list(DOMAINS)}")


__all__ = ["DOMAINS", "Expert", "load"]

"""dm_control-style tasks for safe imitation learning.

Loaded like `dm_control.suite` domains::

    import tasks
    env = tasks.load("dubins_room", "exit", task_kwargs={"random": 0})
    env = tasks.load("half_cheetah", "run_noisy")

Each task's `Task` names whose view each observation key is in ``expert_keys`` and
``novice_keys`` (see the domain modules' docstrings).
"""

from __future__ import annotations

import inspect
import os

# Headless by default: MuJoCo renders offscreen through EGL unless the user chose a backend.
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from dm_control.rl import control  # noqa: E402

from tasks import dubins_room, half_cheetah  # noqa: E402

_DOMAINS = {
    name: module
    for name, module in list(locals().items())
    if inspect.ismodule(module) and hasattr(module, "SUITE")
}

ALL_TASKS: tuple[tuple[str, str], ...] = tuple(
    (domain, task) for domain in sorted(_DOMAINS) for task in _DOMAINS[domain].SUITE
)
TASKS_BY_DOMAIN: dict[str, tuple[str, ...]] = {
    domain: tuple(_DOMAINS[domain].SUITE) for domain in sorted(_DOMAINS)
}


def load(
    domain_name: str,
    task_name: str,
    task_kwargs: dict | None = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """Returns the `control.Environment` for `domain_name`/`task_name`.

    `task_kwargs` go to the task's factory (``random`` seeds it, as in dm_control);
    `environment_kwargs` go to `control.Environment`.
    """
    if domain_name not in _DOMAINS:
        raise ValueError(
            f"unknown domain {domain_name!r}; valid domains: {sorted(_DOMAINS)}"
        )
    suite = _DOMAINS[domain_name].SUITE
    if task_name not in suite:
        raise ValueError(
            f"unknown task {task_name!r} in domain {domain_name!r}; valid tasks: {sorted(suite)}"
        )
    task_kwargs = dict(task_kwargs or {})
    seed = task_kwargs.get("random")
    if not (seed is None or isinstance(seed, np.random.RandomState)
            or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and 0 <= seed < 2**32)):
        raise ValueError(f"task_kwargs['random'] must be None, an integer in [0, 2**32) or a "
                         f"numpy.random.RandomState (as in dm_control), got {seed!r}")
    if environment_kwargs is not None:
        task_kwargs["environment_kwargs"] = environment_kwargs
    factory = suite[task_name]
    valid = set(inspect.signature(factory).parameters)
    unknown = sorted(set(task_kwargs) - valid)
    if unknown:
        raise ValueError(
            f"unknown task_kwargs {unknown} for {domain_name}/{task_name}; valid: {sorted(valid)}"
        )
    return factory(**task_kwargs)


def parse_task(name: str) -> tuple[str, str]:
    """Splits ``"domain/task"`` and checks it names a registered task."""
    domain, sep, task = name.partition("/")
    if not sep or (domain, task) not in ALL_TASKS:
        valid = ", ".join(f"{d}/{t}" for d, t in ALL_TASKS)
        raise ValueError(f"unknown task {name!r}; valid tasks: {valid}")
    return domain, task


__all__ = ["ALL_TASKS", "TASKS_BY_DOMAIN", "dubins_room", "half_cheetah", "load", "parse_task"]

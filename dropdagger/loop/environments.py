"""Environments as the loop resolves and sees them: a task name or factory into the loop's one
factory signature, ``factory(random=seed) -> env`` (validated once per process), and the `View`
of an environment (whose observation keys the novice and the expert read, the action space, the
crash test).

A task factory of one's own takes the seed as the keyword ``random``, as dm_control's SUITE
factories do (a ``"module:factory"`` task also takes its task parameters as keywords):
``factory(random: int, **task_kwargs) -> dm_env.Environment``. So a SUITE's own factory is a
task as it stands."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping

import dm_env
import numpy as np
from dm_env import specs

from dropdagger import tasks
from dropdagger.rules.decisions import CONTINUOUS, ActionSpace, DiscreteActions
from dropdagger.tasks import ImitationTask, plugins

EnvFactory = Callable[..., dm_env.Environment]
"""A task factory, called as ``factory(random=seed)`` (`env_factory` gives one for any task)."""


def env_factory(task: str | EnvFactory, task_kwargs: Mapping | None = None) -> EnvFactory:
    """Returns the factory ``(random=seed) -> env`` of a registered "domain/task" name, a
    "module:factory" name (called with `task_kwargs`) or a factory.

    Raises:
      ValueError: for an unknown task, a factory that takes no ``random`` keyword, raises or
        gives no dm_env.Environment, bad task parameters, or a ``random`` parameter (the loop
        seeds every episode itself).
    """
    if callable(task):
        return _takes_random(task, repr(getattr(task, "__qualname__", task)), {})
    if "random" in dict(task_kwargs or {}):
        raise ValueError(f"task_kwargs['random'] = {dict(task_kwargs)['random']!r} would be ignored: the loop seeds "
                         "every episode from the run's seed; set the seed instead (`seed=`, `--seed`, `--seeds`)")
    if plugins.is_spec(task):  # a task factory of your own, "module:factory", called like a SUITE's
        factory = plugins.import_object(task, "task")
        kwargs = dict(task_kwargs or {})
        _takes_random(factory, repr(task), kwargs)
        built(factory, repr(task), kwargs).close()  # refuse bad parameters before any work
        return lambda random: factory(random=random, **kwargs)
    domain, name = tasks.parse_task(task)
    kwargs = dict(task_kwargs or {})
    key = (domain, name, repr(sorted(kwargs.items())))
    factory = _FACTORIES.pop(key, None)
    if factory is None:
        factory = TaskFactory(domain, name, kwargs)
        factory.probe()  # refuse bad parameters before any work
    _FACTORIES[key] = factory  # the most recent last; validated once per process and task
    while len(_FACTORIES) > 16:
        del _FACTORIES[next(iter(_FACTORIES))]
    return factory


def _takes_random(factory: Callable, name: str, kwargs: Mapping) -> Callable:
    """`factory` if it can be called as ``factory(random=seed, **kwargs)``, else ValueError naming it."""
    try:
        inspect.signature(factory).bind(random=0, **kwargs)
    except TypeError as err:
        raise ValueError(f"task factory {name} cannot be called as factory(random=seed"
                         f"{', **task_kwargs' if kwargs else ''}) ({err}); a task factory takes the seed as the "
                         "keyword `random`, as dm_control's SUITE factories do") from err
    except ValueError:  # no signature to read (a builtin): its first call tells
        pass
    return factory


def built(factory: Callable, name: str, kwargs: Mapping, random: int = 0) -> dm_env.Environment:
    """``factory(random=random, **kwargs)``, checked: ValueError naming the factory where it
    raises or gives no dm_env.Environment."""
    try:
        env = factory(random=random, **kwargs)
    except Exception as err:  # noqa: BLE001 - any fault of the user's factory, named in one line
        raise ValueError(f"task {name}: calling factory(random={random}{', **task_kwargs' if kwargs else ''}) raised "
                         f"{type(err).__name__}: {err}") from err
    if not isinstance(env, dm_env.Environment):
        raise ValueError(f"task {name} is not a task factory: called with random={random} it gave {env!r}, not a "
                         "dm_env.Environment")
    return env


@dataclasses.dataclass(frozen=True, eq=False)
class TaskFactory:
    """``(random=seed) -> tasks.load(domain, name, task_kwargs={**kwargs, "random": seed})``, a registered
    task's `EnvFactory`; an `EnvBatch` of one steps its environments as a `tasks.load_batch`.
    `probe()` is one environment of the task, built once: the one that validated the parameters,
    kept for what needs an environment without stepping it (the expert's settings)."""

    domain: str
    name: str
    kwargs: Mapping
    _probe: list = dataclasses.field(default_factory=list, repr=False)

    def __call__(self, random: int) -> dm_env.Environment:
        return tasks.load(self.domain, self.name, task_kwargs={**self.kwargs, "random": random})

    def probe(self) -> dm_env.Environment:
        if not self._probe:
            self._probe.append(tasks.load(self.domain, self.name, task_kwargs=dict(self.kwargs)))
        return self._probe[0]


_FACTORIES: dict[tuple, TaskFactory] = {}
"""Validated factories by (domain, task, parameters), so that resolving a run, loading its
expert and running it build the task's probe environment once (a few recent ones kept)."""


@dataclasses.dataclass(frozen=True)
class View:
    """How the loop sees an environment: the novice's and the expert's observation keys,
    the action space, and the task (for its crash test)."""

    novice_keys: tuple[str, ...]
    expert_keys: tuple[str, ...]
    obs_size: int
    space: ActionSpace
    act_size: int
    """Continuous: the action's size; discrete: the number of actions (the novice's logits)."""
    label_size: int
    """Continuous: the action's size; discrete: 1 (labels are indices)."""

    @classmethod
    def of(cls, env: dm_env.Environment) -> View:
        """The view of `env`, from its task's declarations if it is an `ImitationTask`."""
        task = getattr(env, "task", None)
        spec = env.observation_spec()
        declared = isinstance(task, ImitationTask)
        novice_keys = task.novice_keys if declared else tuple(spec)
        expert_keys = task.expert_keys if declared else tuple(spec)
        missing = sorted(set(novice_keys + expert_keys) - set(spec))
        if missing:
            raise ValueError(f"the task declares observation keys {missing} that its observation_spec "
                             f"lacks (it has {sorted(spec)}); with flat_observation, use the task's own keys")
        obs_size = int(sum(np.prod(spec[k].shape, dtype=int) for k in novice_keys))
        action_spec = env.action_spec()
        if isinstance(action_spec, specs.DiscreteArray):
            values = task.action_values if declared and task.action_values is not None else np.arange(
                action_spec.num_values)
            if len(values) != action_spec.num_values:
                raise ValueError(f"the task declares {len(values)} action values for {action_spec.num_values} actions")
            return cls(novice_keys, expert_keys, obs_size, DiscreteActions(tuple(float(v) for v in values)),
                       int(action_spec.num_values), 1)
        size = int(np.prod(action_spec.shape, dtype=int))
        return cls(novice_keys, expert_keys, obs_size, CONTINUOUS, size, size)


def crashed(env: dm_env.Environment) -> bool:
    """Whether `env`'s finished episode counts as a crash, as its task declares (else never)."""
    task = getattr(env, "task", None)
    return bool(task.crashed(env.physics)) if isinstance(task, ImitationTask) else False

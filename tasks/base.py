"""The contract between a task and an imitation loop, declared like dm_control's `control.Task`.

An `ImitationTask` says whose view each observation key is (the expert's exact state, the
novice's sensors), the values of a discrete action space, how many physics steps make one
control step (experts are trained for one control rate), and what counts as a crash. A
dm_control task that is not an `ImitationTask` still runs in the loop: every observation key
is shown to both, and no episode counts as a crash.
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from . import checks
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs


class ImitationTask(base.Task):
    """A dm_control task with the declarations an imitation loop reads."""

    expert: ClassVar[str | None] = None
    """The registered expert that labels this task (`dropdagger.experts.load(env=env)` reads
    it); None where the task's domain name is its expert's."""

    def __init__(
        self,
        expert_keys: Sequence[str],
        novice_keys: Sequence[str],
        action_values: Sequence[float] | None = None,
        frame_skip: int = 1,
        random: object = None,
    ) -> None:
        """Declares the task's views.

        Args:
          expert_keys: observation keys the expert reads (e.g. the exact pose).
          novice_keys: observation keys the novice sees, concatenated in this order.
          action_values: for a discrete action space, the value of each action index (rules
            measure distances between actions by these values); None for continuous actions.
          frame_skip: physics steps per control step.
          random: seed or `numpy.random.RandomState`, as for `dm_control.suite.base.Task`.
        """
        checks.integer("frame_skip", frame_skip, 1)
        super().__init__(random=random)
        self.expert_keys = tuple(expert_keys)
        self.novice_keys = tuple(novice_keys)
        self.action_values = None if action_values is None else np.asarray(action_values, dtype=np.float64)
        self.frame_skip = int(frame_skip)

    def crashed(self, physics) -> bool:
        """Whether the episode, now over, ended in a failure counted as a crash (default: never)."""
        return False


class Environment(control.Environment):
    """`control.Environment` whose observation spec is flattened like its observations where
    ``flat_observation`` is set (dm_control flattens only specs it derives itself)."""

    def observation_spec(self):
        spec = super().observation_spec()
        if not self._flat_observation or list(spec) == [control.FLAT_OBSERVATION_KEY]:
            return spec
        size = sum(int(np.prod(s.shape, dtype=int)) for s in spec.values())
        dtypes = {np.dtype(s.dtype) for s in spec.values()}
        dtype = dtypes.pop() if len(dtypes) == 1 else np.float64
        return collections.OrderedDict({control.FLAT_OBSERVATION_KEY: specs.Array((size,), dtype,
                                                                                  name=control.FLAT_OBSERVATION_KEY)})


ENVIRONMENT_SETTINGS = ("flat_observation", "legacy_step")
"""The `control.Environment` settings a task's `environment_kwargs` may set (the task sets the
time limit and the control step from its own parameters)."""


def control_steps(time_limit: object, control_timestep: float) -> int:
    """The number of control steps of an episode of `time_limit` seconds.

    Raises:
      ValueError: for a time limit that is not positive or not a whole number of steps.
    """
    steps = checks.real("time_limit", time_limit, lambda v: v > 0, "a positive number of seconds") / control_timestep
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ValueError(f"time_limit must be a whole number of control steps of {control_timestep:g} s, "
                         f"got {time_limit!r}")
    return round(steps)


def environment_settings(environment_kwargs: dict | None, control_step: str) -> dict:
    """`environment_kwargs` checked: the settings of `ENVIRONMENT_SETTINGS` pass; the time limit
    and the control step, which the task's own parameters set (`control_step` says which), and
    unknown names are refused, naming them."""
    settings = dict(environment_kwargs or {})
    if "time_limit" in settings:
        raise ValueError(f"environment_kwargs['time_limit'] = {settings['time_limit']!r}: set the episode's length "
                         "with task_kwargs={'time_limit': seconds} instead")
    for key in ("n_sub_steps", "control_timestep"):
        if key in settings:
            raise ValueError(f"environment_kwargs[{key!r}] = {settings[key]!r}: {control_step}")
    unknown = sorted(set(settings) - set(ENVIRONMENT_SETTINGS))
    if unknown:
        raise ValueError(f"unknown environment_kwargs {unknown}; valid: {list(ENVIRONMENT_SETTINGS)}")
    return settings

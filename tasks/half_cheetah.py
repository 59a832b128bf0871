"""HalfCheetah as in rllab (and the DropoutDAgger paper), as a dm_control domain.

Observation keys:
  * ``state`` - the expert's view: qpos[1:] (8), qvel (9), centre of mass of the torso
    subtree (3); 20 floats, always clean.
  * ``novice_state`` - the novice's view of the same 20 numbers: a clean copy in ``run``,
    plus N(0, ``novice_noise``^2) per dimension, drawn afresh each step, in ``run_noisy``.

Reward per step: forward velocity of the torso subtree's centre of mass minus
0.05 * |a|^2 (rllab's ``1e-1 * 0.5 * sum(a^2)``). One physics step of 0.01 s per control
step (rllab's frame skip 1; `frame_skip` = 5 gives gym's HalfCheetah timing); episodes last
100 control steps (1 s by default). Reset noise: qpos + N(0, 0.01^2), qvel + N(0, 0.1^2).
Actions in [-1, 1]^6; out-of-range actions are clipped, malformed ones raise `ValueError`.
"""

from __future__ import annotations

import collections
import os

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers

from tasks.actions import validate_action

_MODEL_PATH = os.path.join(os.path.dirname(__file__), "half_cheetah.xml")
EPISODE_STEPS = 100
PHYSICS_TIMESTEP = 0.01
CONTROL_COST = 0.05
QPOS_NOISE = 0.01
QVEL_NOISE = 0.1
NOVICE_NOISE = 0.1
OBSERVATION_SIZE = 20

SUITE = containers.TaggedTasks()


def get_model_and_assets() -> tuple[str, dict]:
    """Returns the model XML string and its (empty) asset dict."""
    with open(_MODEL_PATH) as f:
        return f.read(), {}


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.number)) and not isinstance(value, bool) and bool(np.isfinite(value))


def _make(
    novice_noise: float,
    time_limit: float | None,
    frame_skip: int,
    random: object,
    environment_kwargs: dict | None,
) -> control.Environment:
    if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
        raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
    if time_limit is None:
        time_limit = EPISODE_STEPS * PHYSICS_TIMESTEP * frame_skip
    if not _is_number(time_limit) or time_limit <= 0:
        raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
    environment_kwargs = dict(environment_kwargs or {})
    if "n_sub_steps" in environment_kwargs:
        raise ValueError("set the physics steps per control step with frame_skip, not environment_kwargs['n_sub_steps']")
    physics = Physics.from_xml_string(*get_model_and_assets())
    task = HalfCheetah(novice_noise=novice_noise, random=random)
    task.frame_skip = int(frame_skip)
    return control.Environment(physics, task, time_limit=time_limit, n_sub_steps=int(frame_skip), **environment_kwargs)


@SUITE.add("paper")
def run(
    time_limit: float | None = None,
    frame_skip: int = 1,
    random: object = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """The novice sees the expert's clean state (paper Figure 3). `time_limit` defaults to
    100 control steps; `frame_skip` physics steps of 0.01 s make one control step."""
    return _make(0.0, time_limit, frame_skip, random, environment_kwargs)


@SUITE.add("paper")
def run_noisy(
    novice_noise: float = NOVICE_NOISE,
    time_limit: float | None = None,
    frame_skip: int = 1,
    random: object = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """The novice sees the state plus Gaussian noise of std `novice_noise` (paper Figure 4)."""
    return _make(novice_noise, time_limit, frame_skip, random, environment_kwargs)


class Physics(mujoco.Physics):
    """MuJoCo physics with named accessors for the quantities rllab's HalfCheetah reads."""

    def _sensor(self, name: str) -> np.ndarray:
        # Plain slices of sensordata: dm_control's `named` indexing costs more than a step.
        if not hasattr(self, "_sensor_slices"):
            self._sensor_slices = {}
        if name not in self._sensor_slices:
            index = self.model.name2id(name, "sensor")
            start = self.model.sensor_adr[index]
            self._sensor_slices[name] = slice(start, start + self.model.sensor_dim[index])
        return self.data.sensordata[self._sensor_slices[name]]

    def forward_velocity(self) -> float:
        """Forward velocity of the torso subtree's centre of mass."""
        return float(self._sensor("torso_subtreelinvel")[0])

    def torso_com(self) -> np.ndarray:
        """Centre of mass of the torso subtree (3,)."""
        return self._sensor("torso_subtreecom").copy()

    def state_vector(self) -> np.ndarray:
        """rllab's 20-d observation: qpos[1:], qvel, torso subtree centre of mass."""
        return np.concatenate([self.data.qpos[1:], self.data.qvel, self.torso_com()])


class HalfCheetah(base.Task):
    """Run forward as fast as possible for 100 steps."""

    expert_keys = ("state",)
    novice_keys = ("novice_state",)
    frame_skip = 1
    """Physics steps per control step (set by the task's factory; the expert depends on it)."""

    def __init__(self, novice_noise: float = 0.0, random: object = None) -> None:
        if not _is_number(novice_noise) or novice_noise < 0:
            raise ValueError(f"novice_noise must be a finite number >= 0, got {novice_noise!r}")
        super().__init__(random=random)
        self.novice_noise = float(novice_noise)
        self._last_action = np.zeros(6)
        self._noise_random = np.random.RandomState(0)

    def initialize_episode(self, physics: Physics) -> None:
        physics.data.qpos[:] = physics.model.qpos0 + self.random.normal(
            0.0, QPOS_NOISE, physics.model.nq
        )
        physics.data.qvel[:] = self.random.normal(0.0, QVEL_NOISE, physics.model.nv)
        # The novice's noise has its own stream, so `run` and `run_noisy` with one seed have
        # the same physics; only what the novice sees differs.
        self._noise_random = np.random.RandomState(self.random.randint(2**31 - 1))
        self._last_action = np.zeros(physics.model.nu)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics):
        if getattr(self, "_action_spec", None) is None:
            self._action_spec = super().action_spec(physics)
        return self._action_spec

    def before_step(self, action: object, physics: Physics) -> None:
        self._last_action = validate_action(action, self.action_spec(physics))
        physics.set_control(self._last_action)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        state = physics.state_vector()
        novice = state.copy()
        if self.novice_noise > 0:
            novice += self._noise_random.normal(0.0, self.novice_noise, state.shape)
        return collections.OrderedDict(state=state, novice_state=novice)

    def get_reward(self, physics: Physics) -> float:
        return physics.forward_velocity() - CONTROL_COST * float(np.sum(self._last_action**2))

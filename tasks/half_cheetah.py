"""HalfCheetah as in the DropoutDAgger paper, as a dm_control domain.

The paper names gym's HalfCheetah-v1, which steps the physics 5 times per control step, so
``frame_skip`` (physics steps of 0.01 s per control step) defaults to 5: a 100-step episode
is 5 s of simulated time, long enough for the cheetah to reach the paper's speeds.
``frame_skip=1`` (rllab's timing, 100 steps = 1 s) remains a parameter with its own expert.

Two conventions for observation, reward and reset noise (the model XML is the same):

  * ``convention="rllab"`` (default), rllab's HalfCheetah:
      - observation: qpos[1:] (8), qvel (9), centre of mass of the torso subtree (3); 20 floats;
      - reward: forward velocity of the torso subtree's centre of mass minus 0.05 * |a|^2
        (rllab's ``1e-1 * 0.5 * sum(a^2)``);
      - reset: qpos + N(0, 0.01^2), qvel + N(0, 0.1^2).
  * ``convention="gym"``, gym's HalfCheetah-v1 as rllab's TRPO ran it in the reproducibility
    study the paper cites:
      - observation: qpos[1:] (8), qvel (9); 17 floats;
      - reward: (x_after - x_before) / control dt of the root's x position minus 0.1 * |a|^2;
      - reset: qpos + U(-0.1, 0.1), qvel + 0.1 * N(0, 1).

Observation keys (both conventions):
  * ``state`` - the expert's view, always clean.
  * ``novice_state`` - the novice's view of the same numbers: a clean copy in ``run``,
    plus N(0, ``novice_noise``^2) per dimension, drawn afresh each step, in ``run_noisy``.

Episodes last 100 control steps. Actions in [-1, 1]^6; out-of-range actions are clipped
(the control cost is that of the clipped action), malformed ones raise `ValueError`.
"""

from __future__ import annotations

import collections
import ctypes
import functools
import glob
import os
from pathlib import Path
from typing import ClassVar

import mujoco as _mujoco
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.utils import containers
from dm_env import specs

from . import checks
from .actions import validate_action
from .base import Environment, ImitationTask, control_steps, environment_settings
from .rendering import ensure_backend

_MODEL_PATH = os.path.join(os.path.dirname(__file__), "half_cheetah.xml")
EPISODE_STEPS = 100
PHYSICS_TIMESTEP = 0.01
FRAME_SKIP = 5
CONTROL_COST = 0.05
QPOS_NOISE = 0.01
QVEL_NOISE = 0.1
NOVICE_NOISE = 0.1
OBSERVATION_SIZE = 20
# gym's HalfCheetah-v1 (gym/envs/mujoco/half_cheetah.py)
GYM_CONTROL_COST = 0.1
GYM_QPOS_NOISE = 0.1
"""Half-width of the uniform noise on qpos at reset."""
GYM_QVEL_NOISE = 0.1
CONVENTIONS = ("rllab", "gym")
OBSERVATION_SIZES = {"rllab": OBSERVATION_SIZE, "gym": 17}

_RK4 = int(_mujoco.mjtIntegrator.mjINT_RK4)  # compared as an int: pybind's enum comparison costs microseconds

SUITE = containers.TaggedTasks()


def get_model_and_assets() -> tuple[str, dict]:
    """Returns the model XML string and its (empty) asset dict."""
    with open(_MODEL_PATH) as f:
        return f.read(), {}


def _make(
    novice_noise: float,
    time_limit: float | None,
    frame_skip: int,
    convention: str,
    random: object,
    environment_kwargs: dict | None,
) -> control.Environment:
    task = HalfCheetah(novice_noise=novice_noise, frame_skip=frame_skip, convention=convention, random=random)
    if time_limit is None:
        time_limit = EPISODE_STEPS * PHYSICS_TIMESTEP * task.frame_skip
    control_steps(time_limit, PHYSICS_TIMESTEP * task.frame_skip)  # refuses a part of a step
    environment_kwargs = environment_settings(environment_kwargs, "set the control step with task_kwargs="
                                              f"{{'frame_skip': k}} instead (k physics steps of {PHYSICS_TIMESTEP} s)")
    physics = Physics.from_xml_string(*get_model_and_assets())
    return Environment(physics, task, time_limit=time_limit, n_sub_steps=task.frame_skip, **environment_kwargs)


@SUITE.add("paper")
def run(
    time_limit: float | None = None,
    frame_skip: int = FRAME_SKIP,
    convention: str = "rllab",
    random: object = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """The novice sees the expert's clean state (paper Figure 3). `time_limit` defaults to
    100 control steps; `frame_skip` physics steps of 0.01 s make one control step;
    `convention` is "rllab" or "gym" (see the module docstring)."""
    return _make(0.0, time_limit, frame_skip, convention, random, environment_kwargs)


@SUITE.add("paper")
def run_noisy(
    novice_noise: float = NOVICE_NOISE,
    time_limit: float | None = None,
    frame_skip: int = FRAME_SKIP,
    convention: str = "rllab",
    random: object = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """The novice sees the state plus Gaussian noise of std `novice_noise` (paper Figure 4)."""
    return _make(novice_noise, time_limit, frame_skip, convention, random, environment_kwargs)


class Physics(mujoco.Physics):
    """MuJoCo physics with named accessors for the quantities rllab's HalfCheetah reads."""

    _raw_for: object = None

    def _make_rendering_contexts(self) -> None:
        """dm_control's, after `rendering.ensure_backend` (a render in any import order)."""
        ensure_backend()
        super()._make_rendering_contexts()

    def raw(self) -> tuple:
        """MuJoCo's own (MjModel, MjData, MjOption) under dm_control's wrappers, whose per-access
        cost is a fifth of a HalfCheetah step; read again after a reload or a copy."""
        if self._raw_for is not self.data:
            self._raw = (self.model.ptr, self.data.ptr, self.model.ptr.opt)
            self._sensor_slices: dict[str, slice] = {}
            self._raw_for = self.data
        return self._raw

    def step(self, nstep: int = 1) -> None:
        """dm_control's step: the same MuJoCo calls in the same order (its legacy step,
        mj_step2, mj_step(nstep - 1), mj_step1) and its invalid-state check, on the raw
        structs; an RK4 model takes dm_control's own step."""
        if not self.steps_legacy():
            super().step(nstep)
            return
        model, data, _ = self.raw()
        before = self._warnings.tobytes()  # MuJoCo's warning counters; a step only raises them
        _mujoco.mj_step2(model, data)
        if nstep > 1:
            _mujoco.mj_step(model, data, nstep - 1)
        _mujoco.mj_step1(model, data)
        if self._warnings.tobytes() != before:
            self.report_warnings(np.frombuffer(before, dtype=self._warnings.dtype))

    def report_warnings(self, before: np.ndarray) -> None:
        """Reports the warning counters risen since `before` as dm_control's own check does (a
        `control.PhysicsError`, or a log line where warnings are off): the counters rolled back,
        then raised again inside its context."""
        after = self._warnings.copy()
        self._warnings[:] = before
        with self.check_invalid_state():
            np.copyto(self._warnings, after)

    def _sensor(self, name: str) -> np.ndarray:
        return self.raw()[1].sensordata[self.sensor_slice(name)]

    def sensor_slice(self, name: str) -> slice:
        """Where sensor `name` lies in sensordata (plain slices: dm_control's `named` indexing
        costs more than a step)."""
        model, _, _ = self.raw()
        if name not in self._sensor_slices:
            index = self.model.name2id(name, "sensor")
            start = model.sensor_adr[index]
            self._sensor_slices[name] = slice(start, start + model.sensor_dim[index])
        return self._sensor_slices[name]

    @property
    def warning_counters(self) -> np.ndarray:
        """MuJoCo's warning counters of this data (a step only raises them)."""
        return self._warnings

    def steps_legacy(self) -> bool:
        """Whether `step` is dm_control's legacy step on the raw structs (not RK4), the one a
        batch's compiled step repeats."""
        return bool(self.legacy_step) and self.raw()[2].integrator != _RK4

    def kernel_addresses(self) -> tuple[int, ...]:
        """tasks/half_cheetah.cpp's addresses of this model: MjModel, MjData, ctrl, qpos, qvel,
        sensordata and the warning counters (buffers MuJoCo keeps for the data's lifetime)."""
        model, data, _ = self.raw()
        return (model._address, data._address, data.ctrl.ctypes.data, data.qpos.ctypes.data, data.qvel.ctypes.data,
                data.sensordata.ctypes.data, self._warnings.ctypes.data)

    def forward_velocity(self) -> float:
        """Forward velocity of the torso subtree's centre of mass."""
        return float(self._sensor("torso_subtreelinvel")[0])

    def torso_com(self) -> np.ndarray:
        """Centre of mass of the torso subtree (3,)."""
        return self._sensor("torso_subtreecom").copy()

    def root_x(self) -> float:
        """The root's x position (the slide joint qpos[0]), whose rate is gym's reward."""
        return float(self.raw()[1].qpos[0])

    def state_vector(self) -> np.ndarray:
        """rllab's 20-d observation: qpos[1:], qvel, torso subtree centre of mass."""
        data = self.raw()[1]
        return np.concatenate([data.qpos[1:], data.qvel, self.torso_com()])

    def gym_state_vector(self) -> np.ndarray:
        """gym's 17-d observation: qpos[1:], qvel."""
        data = self.raw()[1]
        return np.concatenate([data.qpos[1:], data.qvel])


@functools.cache
def batch_kernel() -> tuple[ctypes.CDLL, np.ndarray] | None:
    """The compiled step of many models (tasks/half_cheetah.cpp) and MuJoCo's mj_step, mj_step1
    and mj_step2 from the library the bindings load; None where either is missing (the batch
    then steps each model through `Physics.step`)."""
    from . import compiled

    found = sorted(glob.glob(os.path.join(os.path.dirname(_mujoco.__file__), "*mujoco*.so*")))
    library = compiled.optional(Path(__file__).with_suffix(".cpp"), compiled.OPTIMISE, "HalfCheetah's batched step")
    if library is None or not found or not hasattr(_mujoco.MjData, "_address"):
        return None
    mujoco_library = ctypes.CDLL(found[0])
    functions = np.array([ctypes.cast(getattr(mujoco_library, name), ctypes.c_void_p).value
                          for name in ("mj_step", "mj_step1", "mj_step2")], dtype=np.uintp)
    pointer = ctypes.c_void_p
    library.dd_cheetahs_step.argtypes = [ctypes.c_int] + [pointer] * 10
    library.dd_cheetahs_step.restype = ctypes.c_int
    return library, functions


class HalfCheetah(ImitationTask):
    """Run forward as fast as possible for 100 steps; the expert reads ``state``, the novice
    ``novice_state``; no episode counts as a crash."""

    expert: ClassVar[str | None] = "half_cheetah"

    def __init__(
        self,
        novice_noise: float = 0.0,
        frame_skip: int = FRAME_SKIP,
        convention: str = "rllab",
        random: object = None,
    ) -> None:
        checks.real("novice_noise", novice_noise, lambda v: v >= 0, "a finite number >= 0")
        if convention not in CONVENTIONS:
            raise ValueError(f"convention must be one of {list(CONVENTIONS)}, got {convention!r}")
        super().__init__(expert_keys=("state",), novice_keys=("novice_state",), frame_skip=frame_skip, random=random)
        self.novice_noise = float(novice_noise)
        self.convention = convention
        """"rllab" or "gym": observation, reward and reset noise (the expert depends on it)."""
        self.observation_size = OBSERVATION_SIZES[convention]
        self._last_action = np.zeros(6)
        self._x_before = 0.0
        self.noise_random = np.random.RandomState(0)

    def initialize_episode(self, physics: Physics) -> None:
        nq, nv = physics.model.nq, physics.model.nv
        if self.convention == "gym":
            physics.data.qpos[:] = physics.model.qpos0 + self.random.uniform(-GYM_QPOS_NOISE, GYM_QPOS_NOISE, nq)
            physics.data.qvel[:] = GYM_QVEL_NOISE * self.random.standard_normal(nv)
        else:
            physics.data.qpos[:] = physics.model.qpos0 + self.random.normal(0.0, QPOS_NOISE, nq)
            physics.data.qvel[:] = self.random.normal(0.0, QVEL_NOISE, nv)
        # The novice's noise has its own stream, so `run` and `run_noisy` with one seed have
        # the same physics; only what the novice sees differs.
        self.noise_random.seed(self.random.randint(2**31 - 1))  # as a fresh RandomState of that seed, cheaper
        self._last_action = np.zeros(physics.model.nu)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        """dm_control's spec of the six motors, named (as every task's action spec is)."""
        if getattr(self, "_action_spec", None) is None:
            self._action_spec = super().action_spec(physics).replace(name="torques")
        return self._action_spec

    def before_step(self, action: object, physics: Physics) -> None:
        self._last_action = validate_action(action, self.action_spec(physics))
        self._x_before = physics.root_x()
        physics.set_control(self._last_action)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        state = physics.gym_state_vector() if self.convention == "gym" else physics.state_vector()
        novice = state.copy()
        if self.novice_noise > 0:
            novice += self.noise_random.normal(0.0, self.novice_noise, state.shape)
        return collections.OrderedDict(state=state, novice_state=novice)

    def get_reward(self, physics: Physics) -> float:
        if self.convention == "gym":
            control_dt = physics.timestep() * self.frame_skip
            return float(self.reward((physics.root_x() - self._x_before) / control_dt, self._last_action))
        return float(self.reward(physics.forward_velocity(), self._last_action))

    def reward(self, progress: float | np.ndarray, actions: np.ndarray) -> float | np.ndarray:
        """The reward of forward velocity `progress` (the torso subtree's, rllab; the root's, gym)
        under the clipped `actions`, one per row: the one formula of an environment and a batch."""
        control_cost = np.add.reduce(actions**2, axis=-1)  # np.sum's reduction, without its wrapper
        return progress - (GYM_CONTROL_COST if self.convention == "gym" else CONTROL_COST) * control_cost

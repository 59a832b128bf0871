"""Many environments of one task stepped together: `load_batch`, the batched twin of `load`.

A `BatchEnvironment` holds ``num_envs`` slots, each a single environment of the task, and
steps them as one: ``step(actions)`` takes ``(num_envs, *action_spec().shape)`` actions and
returns one `dm_env.TimeStep` of arrays (``step_type``, ``reward``, ``discount`` of shape
``(num_envs,)``, each observation key ``(num_envs, ...)``). The room steps every live car in one
compiled call and HalfCheetah every MuJoCo model in one loop over the raw structs, so a step
costs about what its physics costs; other tasks are stepped one environment after another.

Conventions, as gymnasium's vector environments with "next-step" autoreset:

* **Autoreset.** A slot whose episode ended (LAST) starts its next episode at the following
  `step` call, which returns FIRST for that slot and ignores that slot's action. `reset`
  starts a new episode in every slot; a `step` before any `reset` does the same.
* **FIRST rows** have reward 0 and discount 1 (a single environment's are None).
* **Seeds.** Slot i's k-th episode (counted from construction, `reset` included) is seeded
  ``(seeds[i] + k * num_envs) % 2**32``: with ``seeds = s + arange(num_envs)`` the batch runs
  the episodes of seeds s, s + 1, s + 2, ... each once. That episode equals, bit for bit, the
  first episode of ``load(domain, task, task_kwargs={..., "random": that seed})`` stepped alone
  with the same actions: observations, rewards, discounts and step types.
"""

from __future__ import annotations

import collections
import ctypes
from collections.abc import Mapping, Sequence

import dm_env
import numpy as np
from dm_control.rl import control
from dm_env import specs

from . import half_cheetah, room
from .actions import validate_action
from .dubins_room import DubinsExit, DubinsExitDiscrete

FIRST, MID, LAST = (int(t) for t in (dm_env.StepType.FIRST, dm_env.StepType.MID, dm_env.StepType.LAST))
_SEEDS = 2**32


class BatchEnvironment(dm_env.Environment):
    """`num_envs` environments of one task in lockstep, with next-step autoreset (module docstring).

    This class steps its slots one after another through their own `step`; `RoomBatch` and
    `CheetahBatch` replace that loop by one pass over the physics of every live slot.
    """

    def __init__(self, envs: Sequence[control.Environment], seeds: Sequence[int], flat_observation: bool,
                 spec_env: control.Environment) -> None:
        self.envs = list(envs)
        """The slots' environments (unflattened); a batch's `step` bypasses their own."""
        self.num_envs = len(self.envs)
        self._seeds = np.asarray(seeds, dtype=np.int64)
        self._episodes = np.zeros(self.num_envs, dtype=np.int64)  # episodes each slot has started
        self._steps = np.zeros(self.num_envs, dtype=np.int64)  # control steps into each slot's episode
        self._starting = np.ones(self.num_envs, dtype=bool)  # slots whose next step starts an episode
        self._flat = flat_observation
        self._observation_spec = spec_env.observation_spec()
        self._action_spec = spec_env.action_spec()
        self._step_limit = self.envs[0]._step_limit  # dm_control's: step count >= this ends an episode
        self._layout: dict[str, tuple[tuple[int, ...], np.dtype]] | None = None  # the observations' shapes
        self._ordered = True  # flattened in key order (an OrderedDict) or sorted, as dm_control does

    # --- dm_env --------------------------------------------------------------------------
    def reset(self) -> dm_env.TimeStep:
        """Starts the next episode of every slot (each with its slot's next seed); all rows FIRST."""
        self._starting[:] = True
        return self._advance(None)

    def step(self, actions: np.ndarray) -> dm_env.TimeStep:
        """Steps every live slot with its row of `actions` and starts the next episode of every
        slot whose episode ended at the previous step (its action is ignored).

        Raises:
          ValueError: for actions not of shape (num_envs, *action_spec().shape), or bad values.
        """
        return self._advance(self._checked(actions))

    def observation_spec(self):
        """One environment's observation spec (each observation array adds a leading num_envs axis)."""
        return self._observation_spec

    def action_spec(self):
        """One environment's action spec (`step` takes one action per slot)."""
        return self._action_spec

    def close(self) -> None:
        for env in self.envs:
            env.close()

    # --- the lockstep ----------------------------------------------------------------------
    def _advance(self, actions: np.ndarray | None) -> dm_env.TimeStep:
        n = self.num_envs
        starting, live = np.flatnonzero(self._starting), np.flatnonzero(~self._starting)
        reward, discount = np.zeros(n), np.ones(n)
        step_type = np.full(n, MID, dtype=np.int8)
        first = [self._start(slot) for slot in starting]
        if self._layout is None:
            self._layout = {k: (np.shape(v), np.asarray(v).dtype) for k, v in first[0].items()}
            self._ordered = isinstance(first[0], collections.OrderedDict)
        observation = {k: np.empty((n, *shape), dtype) for k, (shape, dtype) in self._layout.items()}
        for slot, values in zip(starting, first):
            for key, value in values.items():
                observation[key][slot] = value
        step_type[starting] = FIRST
        if len(live):
            ended = self._step_live(live, actions, observation, reward, discount)
            self._steps[live] += 1
            truncated = self._steps[live] >= self._step_limit
            discount[live[truncated]] = 1.0  # dm_control: the time limit wins over a termination
            step_type[live[ended | truncated]] = LAST
        self._starting = step_type == LAST
        if self._flat:
            keys = list(observation) if self._ordered else sorted(observation)
            observation = {control.FLAT_OBSERVATION_KEY: np.concatenate(
                [observation[k].reshape(n, -1) for k in keys], axis=1)}
        return dm_env.TimeStep(step_type, reward, discount, observation)

    def _start(self, slot: int) -> Mapping[str, np.ndarray]:
        """Starts slot `slot`'s next episode from its next seed; its first observation."""
        seed = (int(self._seeds[slot]) + int(self._episodes[slot]) * self.num_envs) % _SEEDS
        self._episodes[slot] += 1
        self._steps[slot] = 0
        env = self.envs[slot]
        env.task.random.seed(seed)  # the stream of a fresh `load(..., random=seed)`
        return env.reset().observation

    def _step_live(self, live: np.ndarray, actions: np.ndarray, observation: dict, reward: np.ndarray,
                   discount: np.ndarray) -> np.ndarray:
        """Steps the slots `live`, writing their rows of `observation`, `reward` and `discount`
        (that of a termination; the time limit is applied after); whether each one's task ended
        its episode."""
        ended = np.zeros(len(live), dtype=bool)
        for row, slot in enumerate(live):
            timestep = self.envs[slot].step(actions[slot])  # its own time limit: the batch's
            for key, value in timestep.observation.items():
                observation[key][slot] = value
            reward[slot] = timestep.reward
            ended[row] = timestep.last()
            discount[slot] = timestep.discount
        return ended

    def _checked(self, actions: object) -> np.ndarray:
        """`actions` as an array of (num_envs, *action_spec().shape), or ValueError."""
        shape = (self.num_envs, *self._action_spec.shape)
        array = np.asarray(actions)
        if array.shape != shape:
            raise ValueError(f"actions must have shape {shape} (num_envs={self.num_envs} rows of the action spec's "
                             f"{self._action_spec.shape}), got shape {array.shape}")
        return array


class RoomBatch(BatchEnvironment):
    """The Dubins room: every live car's arc, chipmunk step, swept crash test, lidar and noise
    in one compiled call (tasks/room.cpp's dd_rooms_step), each the single room's own calls."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._tasks = [env.task for env in self.envs]
        first = self.envs[0].physics
        self._config = first.config
        # Per room: handles, params, state, and its noise stream (set at each episode start; 0: draws from Python).
        self._rooms = np.array([(*env.physics._addresses, 0, 0) for env in self.envs], dtype=np.uintp)
        self._ray_angles = first._ray_angles
        self._flags = np.zeros(self.num_envs, dtype=np.int32)  # room.cpp's bits: 1 crashed, 2 exited
        self._z = np.zeros((self.num_envs, 2, self._config.n_rays))
        task = self._tasks[0]
        self._sigmas = (task.sigma_1, task.sigma_2)
        # room.cpp draws numpy's normals only in even counts (a fresh stream's has no cached normal left over).
        self._draws_in_c = self._config.n_rays * ((task.sigma_1 > 0) + (task.sigma_2 > 0)) % 2 == 0
        self._levels = task.action_values if isinstance(task, DubinsExitDiscrete) else None
        limit = self._config.max_angular_velocity
        self._bounds = specs.BoundedArray((self.num_envs, 1), np.float64, -limit, limit)

    def _start(self, slot: int) -> Mapping[str, np.ndarray]:
        self._flags[slot] = 0
        first = super()._start(slot)
        if self._draws_in_c:  # the episode's fresh noise stream, which room.cpp draws from
            self._rooms[slot, 3:] = _stream_addresses(self._tasks[slot]._noise)
        return first

    def _checked(self, actions: object) -> np.ndarray:
        array = super()._checked(actions)
        if self._levels is None:
            return validate_action(array, self._bounds)[:, 0]
        return self._levels[_indices(array, len(self._levels))]

    def _step_live(self, live, omegas, observation, reward, discount) -> np.ndarray:
        limit = self._config.max_angular_velocity
        omegas = np.minimum(np.maximum(omegas, -limit), limit)  # Physics.set_control's clip
        if not self._draws_in_c:
            for slot in live:  # each car's noise from its own stream, as its task draws it
                self._z[slot] = room._standard_normals(self._tasks[slot]._noise, (self._config.n_rays,), *self._sigmas)
        mask = np.zeros(self.num_envs, dtype=np.uint8)
        mask[live] = 1
        lidar, pose = observation["lidar"], observation["pose"]
        room._room_kernel().dd_rooms_step(self.num_envs, self._rooms.ctypes.data, mask.ctypes.data, omegas.ctypes.data,
                                          self._flags.ctypes.data, self._ray_angles.ctypes.data, self._z.ctypes.data,
                                          *self._sigmas, lidar.ctypes.data, pose.ctypes.data)
        flags = self._flags[live]
        crashed, exited = (flags & 1).astype(bool), (flags & 2).astype(bool)
        reward[live] = np.where(crashed, -1.0, np.where(exited, 1.0, 0.0))
        ended = crashed | exited
        discount[live[ended]] = 0.0
        for slot, crash, exit_ in zip(live[ended], crashed[ended], exited[ended]):  # the slot's physics, as alone
            physics = self.envs[slot].physics
            physics._crashed, physics._exited = bool(crash), bool(exit_)
        return ended


class CheetahBatch(BatchEnvironment):
    """HalfCheetah: every live model stepped in one loop over MuJoCo's raw structs (the single
    environment's `Physics.step`), controls, rewards and the control cost in numpy."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._tasks = [env.task for env in self.envs]
        self._physics = [env.physics for env in self.envs]
        self._bounds = specs.BoundedArray((self.num_envs, *self._action_spec.shape), np.float64,
                                          self._action_spec.minimum, self._action_spec.maximum)
        self._frame_skip = self.envs[0]._n_sub_steps

    def _checked(self, actions: object) -> np.ndarray:
        return validate_action(super()._checked(actions), self._bounds)

    def _step_live(self, live, actions, observation, reward, discount) -> np.ndarray:
        x_before, progress = np.empty(len(live)), np.empty(len(live))
        gym = self._tasks[0].convention == "gym"
        for row, slot in enumerate(live):
            physics = self._physics[slot]
            data = physics._mj()[1]
            x_before[row] = data.qpos[0]
            np.copyto(data.ctrl, actions[slot])  # dm_control's set_control
            physics.step(self._frame_skip)
            progress[row] = data.qpos[0] if gym else physics.forward_velocity()
            for key, value in self._tasks[slot].get_observation(physics).items():
                observation[key][slot] = value
        if gym:
            progress = (progress - x_before) / (self._physics[0].timestep() * self._frame_skip)
        reward[live] = self._tasks[0].reward(progress, actions[live])
        return np.zeros(len(live), dtype=bool)


def _stream_addresses(random: np.random.RandomState) -> tuple[int, int]:
    """The MT19937 state and next_double function of `random`, which room.cpp draws numpy's normals from."""
    interface = random._bit_generator.ctypes
    return interface.state_address, ctypes.cast(interface.next_double, ctypes.c_void_p).value


def _indices(actions: np.ndarray, levels: int) -> np.ndarray:
    """Discrete actions as indices in [0, levels), or ValueError (indices are never rounded or clipped)."""
    kind = actions.dtype.kind
    if kind == "f" and not np.isfinite(actions).all():
        raise ValueError(f"actions must be finite, got {actions.tolist()}")
    if kind not in "iuf" or (kind == "f" and not (actions == np.round(actions)).all()):
        raise ValueError(f"actions must be integer indices in [0, {levels}), got dtype {actions.dtype}: "
                         f"{actions.tolist()}")
    if ((actions < 0) | (actions >= levels)).any():
        raise ValueError(f"actions must be indices in [0, {levels}), got {actions.tolist()}")
    return actions.astype(np.int64)


def batch_class(env: control.Environment) -> type[BatchEnvironment]:
    """The batch that steps environments like `env` fastest with the same numbers."""
    if isinstance(env.task, DubinsExit) and isinstance(env.physics, room.Physics) and room._room_kernel() is not None:
        return RoomBatch
    if isinstance(env.task, half_cheetah.HalfCheetah) and isinstance(env.physics, half_cheetah.Physics):
        return CheetahBatch
    return BatchEnvironment


def checked_seeds(seeds: Sequence[int] | None, num_envs: int) -> np.ndarray:
    """`seeds` as num_envs integers in [0, 2**32); None: a random s and s + arange(num_envs)."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    if seeds is None:
        start = int(np.random.SeedSequence().generate_state(1)[0])
        return (start + np.arange(num_envs, dtype=np.int64)) % _SEEDS
    values = list(seeds)
    if len(values) != num_envs:
        raise ValueError(f"seeds must hold num_envs={num_envs} seeds, got {len(values)}")
    for seed in values:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < _SEEDS:
            raise ValueError(f"seeds must be integers in [0, 2**32), got {seed!r}")
    return np.array(values, dtype=np.int64)

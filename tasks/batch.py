"""Many environments of one task stepped together: `load_batch`, the batched twin of `load`.

A `BatchEnvironment` holds ``num_envs`` slots, each a single environment of the task, and
steps them as one: ``step(actions)`` takes ``(num_envs, *action_spec().shape)`` actions and
returns one `dm_env.TimeStep` of arrays (``step_type``, ``reward``, ``discount`` of shape
``(num_envs,)``, each observation key ``(num_envs, ...)``). The room steps every live car, and
HalfCheetah every MuJoCo model, in compiled calls over the whole batch, so a step costs about
what its physics costs; other tasks are stepped one environment after another.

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
import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import dm_env
import numpy as np
from dm_control.rl import control
from dm_env import specs

from . import checks, half_cheetah, room
from .actions import validate_action
from .base import Environment
from .dubins_room import DubinsExit, DubinsExitDiscrete

FIRST, MID, LAST = (int(t) for t in (dm_env.StepType.FIRST, dm_env.StepType.MID, dm_env.StepType.LAST))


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
        return self._advance(self._checked(actions, self.num_envs))

    def observation_spec(self) -> Mapping[str, specs.Array]:
        """One environment's observation spec (each observation array adds a leading num_envs axis)."""
        return self._observation_spec

    def action_spec(self) -> specs.Array:
        """One environment's action spec (`step` takes one action per slot)."""
        return self._action_spec

    def close(self) -> None:
        for env in self.envs:
            env.close()

    # --- slots driven by the caller (the imitation loop's episodes) ---------------------
    def start(self, slot: int, seed: int | None) -> dm_env.TimeStep:
        """Starts an episode in `slot` from `seed` (None: the slot's stream goes on), outside the
        autoreset order: the first time step of `load(..., random=seed)`, that slot's alone."""
        timestep = self._begin(slot, seed)
        if self._flat:
            return timestep._replace(observation=control.flatten_observation(timestep.observation))
        return timestep

    def step_slots(self, slots: Sequence[int], actions: np.ndarray) -> dm_env.TimeStep:
        """Steps only `slots` (started, not ended), one row of `actions` each, without autoreset;
        a time step of arrays with one row per slot, in the order of `slots`.

        Raises:
          ValueError: for slots not started, ended or repeated, or actions not of shape
            (len(slots), *action_spec().shape).
        """
        slots = np.asarray(slots, dtype=np.int64).reshape(-1)
        if len(np.unique(slots)) != len(slots) or ((slots < 0) | (slots >= self.num_envs)).any() or \
                self._starting[slots].any():
            raise ValueError(f"slots must be distinct slots in [0, {self.num_envs}) whose episodes are under way, "
                             f"got {slots.tolist()}")
        checked = self._checked(actions, len(slots), slots)
        full = np.zeros((self.num_envs, *checked.shape[1:]), checked.dtype)
        full[slots] = checked
        n = self.num_envs
        reward, discount, step_type = np.zeros(n), np.ones(n), np.full(n, MID, dtype=np.int8)
        observation = self._empty_observation()
        self._step_rows(slots, full, observation, reward, discount, step_type)
        return dm_env.TimeStep(step_type[slots], reward[slots], discount[slots],
                               self._flatten({k: v[slots] for k, v in observation.items()}))

    # --- the lockstep ----------------------------------------------------------------------
    def _advance(self, actions: np.ndarray | None) -> dm_env.TimeStep:
        n = self.num_envs
        starting, live = np.flatnonzero(self._starting), np.flatnonzero(~self._starting)
        reward, discount, step_type = np.zeros(n), np.ones(n), np.full(n, MID, dtype=np.int8)
        first = [self._begin(slot, self._next_seed(slot)).observation for slot in starting]
        observation = self._empty_observation()
        for slot, values in zip(starting, first):
            for key, value in values.items():
                observation[key][slot] = value
        step_type[starting] = FIRST
        if len(live):
            self._step_rows(live, actions, observation, reward, discount, step_type)
        return dm_env.TimeStep(step_type, reward, discount, self._flatten(observation))

    def _step_rows(self, live: np.ndarray, actions: np.ndarray, observation: dict, reward: np.ndarray,
                   discount: np.ndarray, step_type: np.ndarray) -> None:
        """Steps the slots `live` and writes their rows, the time limit included."""
        ended = self._step_live(live, actions, observation, reward, discount)
        self._steps[live] += 1
        truncated = self._steps[live] >= self._step_limit
        discount[live[truncated]] = 1.0  # dm_control: the time limit wins over a termination
        step_type[live[ended | truncated]] = LAST
        self._starting[live] = ended | truncated

    def _next_seed(self, slot: int) -> int:
        """Slot `slot`'s next episode seed, (seeds[slot] + k * num_envs) % 2**32 for its k-th."""
        seed = (int(self._seeds[slot]) + int(self._episodes[slot]) * self.num_envs) % checks.SEEDS
        self._episodes[slot] += 1
        return seed

    def _begin(self, slot: int, seed: int | None) -> dm_env.TimeStep:
        """Starts slot `slot`'s episode from `seed` (None: its stream goes on); its own first time step."""
        env = self.envs[slot]
        if seed is not None:
            env.task.random.seed(seed)  # the stream of a fresh `load(..., random=seed)`
        self._steps[slot] = 0
        self._starting[slot] = False
        timestep = env.reset()
        if self._layout is None:
            self._layout = {k: (np.shape(v), np.asarray(v).dtype) for k, v in timestep.observation.items()}
            self._ordered = isinstance(timestep.observation, collections.OrderedDict)
        self._started(slot)
        return timestep

    def _started(self, slot: int) -> None:
        """Called when slot `slot` has started an episode (a subclass reads its fresh state)."""

    def _empty_observation(self) -> dict[str, np.ndarray]:
        return {k: np.empty((self.num_envs, *shape), dtype) for k, (shape, dtype) in self._layout.items()}

    def _flatten(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """`observation` as one environment's ``flat_observation`` would have each row, if it is set."""
        if not self._flat:
            return observation
        keys = list(observation) if self._ordered else sorted(observation)
        rows = len(next(iter(observation.values())))
        return {control.FLAT_OBSERVATION_KEY: np.concatenate([observation[k].reshape(rows, -1) for k in keys], axis=1)}

    def _step_live(self, live: np.ndarray, actions: np.ndarray, observation: dict, reward: np.ndarray,
                   discount: np.ndarray) -> np.ndarray:
        """Steps the slots `live` with their rows of `actions` (num_envs rows), writing their rows
        of `observation`, `reward` and `discount` (that of a termination; the time limit is
        applied after); whether each one's task ended its episode."""
        ended = np.zeros(len(live), dtype=bool)
        for row, slot in enumerate(live):
            timestep = self.envs[slot].step(actions[slot])  # its own time limit: the batch's
            for key, value in timestep.observation.items():
                observation[key][slot] = value
            reward[slot] = timestep.reward
            ended[row] = timestep.last()
            discount[slot] = timestep.discount
        return ended

    def _checked(self, actions: object, rows: int, slots: Sequence[int] | None = None) -> np.ndarray:
        """`actions` as an array of (rows, *action_spec().shape), checked as a whole (every batch
        refuses the same actions with the same message, compiled or not): float64 clipped to the
        spec, or a discrete task's int64 indices. ValueError otherwise, naming the first bad
        row's slot (`slots[row]`, default the row)."""
        shape = (rows, *self._action_spec.shape)
        array = np.asarray(actions)
        if array.shape != shape:
            raise ValueError(f"actions must have shape {shape} ({rows} rows of the action spec's "
                             f"{self._action_spec.shape}), got shape {array.shape}")
        if isinstance(self._action_spec, specs.DiscreteArray):
            return _indices(array, self._action_spec.num_values)
        return validate_action(array, self._action_spec, rows, slots)


class NoiseStreams:
    """The slots' noise streams (each task's RandomState, fresh every episode): `count` standard
    normals per live slot and step, all drawn in one compiled call (tasks/normals.cpp) where
    that is exact (an even count), else one numpy call per slot."""

    def __init__(self, num_envs: int, count: int, compiled_out: np.ndarray, python_out: np.ndarray,
                 draw: Callable[[np.random.RandomState], np.ndarray]) -> None:
        """`compiled_out`: (num_envs, count) rows the compiled draws fill; `python_out[slot]`
        takes `draw(stream)` otherwise (the same numbers)."""
        self._count, self._compiled_out, self._python_out, self._draw = count, compiled_out, python_out, draw
        self._kernel = _normals_kernel() if count % 2 == 0 else None
        self._streams: list[np.random.RandomState | None] = [None] * num_envs
        self._addresses = np.zeros((num_envs, 2), dtype=np.uintp)

    @property
    def compiled(self) -> bool:
        return self._kernel is not None

    def start(self, slot: int, stream: np.random.RandomState) -> None:
        """Slot `slot`'s episode draws from `stream` from now on."""
        self._streams[slot] = stream
        if self._kernel is not None:
            self._addresses[slot] = _stream_addresses(stream)

    def draw(self, live: np.ndarray, mask: np.ndarray) -> None:
        """The draws of the slots `live` (`mask`: the same as num_envs bytes)."""
        if self._count == 0:
            return
        if self._kernel is None:
            for slot in live:
                self._python_out[slot] = self._draw(self._streams[slot])
            return
        out = self._compiled_out
        self._kernel.dd_many_legacy_normals(len(mask), self._addresses.ctypes.data, mask.ctypes.data, self._count,
                                            out.ctypes.data, out.strides[0] // out.itemsize)


class RoomBatch(BatchEnvironment):
    """The Dubins room: every live car's arc, chipmunk step, swept crash test, lidar and noise
    in two compiled calls (the noise's draws, tasks/normals.cpp; the rest, tasks/room.cpp's
    dd_rooms_step), each the single room's own operations."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        self._tasks = [env.task for env in self.envs]
        first, task = self.envs[0].physics, self._tasks[0]
        self._config = first.config
        self._kernel = room.room_kernel()
        self._rooms = np.array([env.physics.kernel_addresses for env in self.envs], dtype=np.uintp)
        self._ray_angles = first.ray_angles
        self._flags = np.zeros(self.num_envs, dtype=np.int32)  # room.cpp's bits: 1 crashed, 2 exited
        self._sigmas = (task.sigma_1, task.sigma_2)
        rays = self._config.n_rays
        self._z = np.zeros((self.num_envs, 2, rays))  # room.standard_normals' rows: z1, z2 (0 for a zero sigma)
        # Drawn per ray into _z, or (noise_draw "scan") one pair per car into _pairs, spread to its rays.
        drawn = rays if task.noise_draw == "ray" else 1
        self._pairs = self._z if drawn == rays else np.zeros((self.num_envs, 2, 1))
        offset = 0 if task.sigma_1 > 0 else drawn
        count = drawn * ((task.sigma_1 > 0) + (task.sigma_2 > 0))
        self._noise = NoiseStreams(self.num_envs, count, self._pairs.reshape(self.num_envs, 2 * drawn)[:, offset:],
                                   self._pairs, lambda stream: room.standard_normals(stream, (drawn,), *self._sigmas))
        self._levels = task.action_values if isinstance(task, DubinsExitDiscrete) else None

    def _started(self, slot: int) -> None:
        self._flags[slot] = 0
        self._noise.start(slot, self._tasks[slot].noise_random)

    def _checked(self, actions: object, rows: int, slots: Sequence[int] | None = None) -> np.ndarray:
        array = super()._checked(actions, rows, slots)
        return array[:, 0] if self._levels is None else self._levels[array]

    def _step_live(self, live: np.ndarray, omegas: np.ndarray, observation: dict, reward: np.ndarray,
                   discount: np.ndarray) -> np.ndarray:
        limit = self._config.max_angular_velocity
        omegas = np.minimum(np.maximum(omegas, -limit), limit)  # Physics.set_control's clip
        mask = np.zeros(self.num_envs, dtype=np.uint8)
        mask[live] = 1
        self._noise.draw(live, mask)
        if self._pairs is not self._z:
            self._z[live] = self._pairs[live]
        lidar, pose = observation["lidar"], observation["pose"]
        self._kernel.dd_rooms_step(self.num_envs, self._rooms.ctypes.data, mask.ctypes.data, omegas.ctypes.data,
                                   self._flags.ctypes.data, self._ray_angles.ctypes.data, self._z.ctypes.data,
                                   *self._sigmas, lidar.ctypes.data, pose.ctypes.data)
        flags = self._flags[live]
        crashed, exited = (flags & 1).astype(bool), (flags & 2).astype(bool)
        reward[live] = np.where(crashed, -1.0, np.where(exited, 1.0, 0.0))
        ended = crashed | exited
        discount[live[ended]] = 0.0
        for slot, crash, exit_ in zip(live[ended], crashed[ended], exited[ended]):  # the slot's physics, as alone
            self.envs[slot].physics.set_outcome(crash, exit_)
        return ended


class CheetahBatch(BatchEnvironment):
    """HalfCheetah: every live model's control step in one compiled call (tasks/half_cheetah.cpp:
    MuJoCo's own mj_step2, mj_step, mj_step1 on each model's raw structs), or, without it, one
    loop over `Physics.step`; rewards, control costs and the novice's noise in numpy."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        self._tasks = [env.task for env in self.envs]
        self._physics = [env.physics for env in self.envs]
        self._frame_skip = self.envs[0]._n_sub_steps
        task, first = self._tasks[0], self._physics[0]
        self._gym = task.convention == "gym"
        size = task.observation_size
        self._normals = np.zeros((self.num_envs, size))
        self._noise = NoiseStreams(self.num_envs, size if task.novice_noise > 0 else 0, self._normals,
                                   self._normals, lambda stream: stream.standard_normal(size))
        kernel = half_cheetah.batch_kernel()
        legacy = all(p.steps_legacy() for p in self._physics)
        self._kernel = kernel if legacy else None
        if self._kernel is not None:
            self._addresses = np.array([p.kernel_addresses() for p in self._physics], dtype=np.uintp)
            model = first.raw()[0]
            warnings = first.warning_counters
            self._sizes = np.array([model.nq, model.nv, model.nu, self._frame_skip, len(warnings),
                                    warnings.strides[0] // warnings.itemsize,
                                    first.sensor_slice("torso_subtreelinvel").start,
                                    first.sensor_slice("torso_subtreecom").start, self._gym, size],
                                   dtype=np.dtype(f"i{ctypes.sizeof(ctypes.c_long)}"))
            self._before = np.zeros((self.num_envs, len(warnings)), dtype=np.int32)

    def _started(self, slot: int) -> None:
        self._noise.start(slot, self._tasks[slot].noise_random)

    def _step_live(self, live: np.ndarray, actions: np.ndarray, observation: dict, reward: np.ndarray,
                   discount: np.ndarray) -> np.ndarray:
        n = self.num_envs
        x_before, progress = np.zeros(n), np.zeros(n)
        state = observation["state"]
        mask = np.zeros(n, dtype=np.uint8)
        mask[live] = 1
        if self._kernel is not None:
            library, functions = self._kernel
            warned = np.zeros(n, dtype=np.uint8)
            if library.dd_cheetahs_step(n, functions.ctypes.data, self._addresses.ctypes.data, mask.ctypes.data,
                                        self._sizes.ctypes.data, actions.ctypes.data, x_before.ctypes.data,
                                        progress.ctypes.data, state.ctypes.data, self._before.ctypes.data,
                                        warned.ctypes.data):
                for slot in np.flatnonzero(warned):  # as the slot's own step reports them
                    self._physics[slot].report_warnings(self._before[slot])
        else:
            for slot in live:
                physics = self._physics[slot]
                data = physics.raw()[1]
                x_before[slot] = data.qpos[0]
                np.copyto(data.ctrl, actions[slot])  # dm_control's set_control
                physics.step(self._frame_skip)
                progress[slot] = data.qpos[0] if self._gym else physics.forward_velocity()
                state[slot] = physics.gym_state_vector() if self._gym else physics.state_vector()
        self._noise.draw(live, mask)
        novice = self._tasks[0].novice_noise
        # HalfCheetah.get_observation's state + normal(0, novice_noise), normal's 0 + scale * z included
        observation["novice_state"][live] = state[live] + (0.0 + novice * self._normals[live]) if novice > 0 \
            else state[live]
        if self._gym:
            progress = (progress - x_before) / (self._physics[0].timestep() * self._frame_skip)
        reward[live] = self._tasks[0].reward(progress[live], actions[live])
        return np.zeros(len(live), dtype=bool)


@functools.cache
def _normals_kernel() -> ctypes.CDLL | None:
    """tasks/normals.cpp (numpy's legacy normals for many streams), or None: numpy draws them."""
    from . import compiled

    library = compiled.optional(Path(__file__).with_name("normals.cpp"), (*compiled.OPTIMISE, "-ffp-contract=off"),
                                "the batches' noise draws")
    if library is None:
        return None
    pointer = ctypes.c_void_p
    library.dd_legacy_normals.argtypes = [pointer, pointer, ctypes.c_long, pointer]
    library.dd_legacy_normals.restype = None
    library.dd_many_legacy_normals.argtypes = [ctypes.c_int, pointer, pointer, ctypes.c_long, pointer, ctypes.c_long]
    library.dd_many_legacy_normals.restype = None
    return library


def _stream_addresses(random: np.random.RandomState) -> tuple[int, int]:
    """The MT19937 state and next_double function of `random`, which tasks/normals.cpp draws from."""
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
    """The batch that steps environments like `env` fastest with the same numbers: the exact
    classes only (a subclass may step, observe or reward otherwise, so it gets the loop)."""
    if type(env) is not Environment:
        return BatchEnvironment
    if type(env.task) in (DubinsExit, DubinsExitDiscrete) and type(env.physics) is room.Physics and \
            room.room_kernel() is not None:
        return RoomBatch
    if type(env.task) is half_cheetah.HalfCheetah and type(env.physics) is half_cheetah.Physics:
        return CheetahBatch
    return BatchEnvironment

"""`load_batch`: many environments stepped as one, each slot's episodes bit for bit those of
`load` stepped alone, under next-step autoreset and the documented seeds."""

from __future__ import annotations

import re
from pathlib import Path

import dm_env
import numpy as np
import pytest

from dropdagger.tasks import compiled as compiled_code
from dropdagger import experts, tasks
from dropdagger.loop import rollout
from dropdagger.tasks import batch, dubins_room, half_cheetah, room

# A small room so that random steering crashes, exits and runs out of time within a few steps.
SMALL_ROOM = {"room_size": 30.0, "exit_width": 10.0, "time_limit": 2.0, "n_rays": 16}


def _reference(domain: str, task: str, kwargs: dict, seeds: np.ndarray, actions: np.ndarray) -> list[list]:
    """Per slot, the time steps of single environments given the batch's actions, with the
    batch's conventions: an ended episode starts the next one (seed + k * num_envs) at the next step."""
    n = len(seeds)
    slots = []
    for slot in range(n):
        episode, env = 0, None
        steps = []
        for t in range(len(actions) + 1):
            if env is None or steps[-1].last():
                env = tasks.load(domain, task, task_kwargs={**kwargs, "random": int(seeds[slot] + episode * n) % 2**32})
                episode += 1
                steps.append(env.reset())
            else:
                steps.append(env.step(actions[t - 1][slot]))
        slots.append(steps)
    return slots


def _assert_equal(batched: list[dm_env.TimeStep], reference: list[list]) -> None:
    for t, timestep in enumerate(batched):
        for slot, alone in enumerate(r[t] for r in reference):
            assert timestep.step_type[slot] == alone.step_type, (t, slot)
            assert timestep.reward[slot] == (0.0 if alone.first() else alone.reward), (t, slot)
            assert timestep.discount[slot] == (1.0 if alone.first() else alone.discount), (t, slot)
            assert set(timestep.observation) == set(alone.observation)
            for key, value in alone.observation.items():
                row = timestep.observation[key][slot]
                assert row.dtype == value.dtype and row.tobytes() == np.asarray(value).tobytes(), (t, slot, key)


def _run(env: batch.BatchEnvironment, actions: np.ndarray) -> list[dm_env.TimeStep]:
    return [env.reset(), *(env.step(a) for a in actions)]


def _random_actions(env: batch.BatchEnvironment, steps: int, seed: int = 0) -> np.ndarray:
    spec, rng = env.action_spec(), np.random.default_rng(seed)
    if isinstance(spec, dm_env.specs.DiscreteArray):
        return rng.integers(0, spec.num_values, (steps, env.num_envs))
    return rng.uniform(1.5 * spec.minimum, 1.5 * spec.maximum, (steps, env.num_envs, *spec.shape))  # some clipped


@pytest.mark.parametrize("noise", [{}, {"sigma_1": 0.0}, {"sigma_2": 0.0}, {"noise_draw": "scan"},
                                   {"noise_draw": "scan", "sigma_1": 0.0}])
def test_rooms_equal_single_rooms_bit_for_bit_through_crashes_exits_and_time_limits(noise: dict) -> None:
    seeds, kwargs = np.array([3, 10, 2**32 - 1, 7, 0, 5]), {**SMALL_ROOM, **noise}
    env = tasks.load_batch("dubins_room", "exit", 6, task_kwargs=kwargs, seeds=seeds)
    assert not compiled_code.enabled() or (isinstance(env, batch.RoomBatch) and env._noise.compiled == (
        noise != {"noise_draw": "scan", "sigma_1": 0.0}))  # one normal per step: drawn in Python
    actions = _random_actions(env, 120)
    batched = _run(env, actions)
    reference = _reference("dubins_room", "exit", kwargs, seeds, actions)
    _assert_equal(batched, reference)
    ends = [(s.reward, s.discount) for steps in reference for s in steps if s.last()]
    assert {(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)} <= set(ends), "crashes, exits and time limits all covered"
    env.reset()
    for a in actions:  # an ended slot's physics reports its crash as it would alone
        timestep = env.step(a)
        for slot in np.flatnonzero(timestep.step_type == dm_env.StepType.LAST):
            assert env.envs[slot].physics.crashed() == (timestep.reward[slot] == -1.0)


def test_discrete_rooms_equal_single_rooms() -> None:
    kwargs = {**SMALL_ROOM, "levels": 5}
    env = tasks.load_batch("dubins_room", "exit_discrete", 4, task_kwargs=kwargs, seeds=range(4))
    actions = _random_actions(env, 60)
    _assert_equal(_run(env, actions), _reference("dubins_room", "exit_discrete", kwargs, np.arange(4), actions))


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("task, kwargs", [("run_noisy", {"time_limit": 0.4}),
                                          ("run_noisy", {"time_limit": 0.3, "convention": "gym", "frame_skip": 2}),
                                          ("run", {"time_limit": 0.2, "frame_skip": 1})])
def test_cheetahs_equal_single_cheetahs_through_the_time_limit(task: str, kwargs: dict, compiled: bool,
                                                               monkeypatch) -> None:
    if not compiled:  # every model through Physics.step, and numpy's own noise draws
        monkeypatch.setattr(half_cheetah, "batch_kernel", lambda: None)
        monkeypatch.setattr(batch, "_normals_kernel", lambda: None)
    env = tasks.load_batch("half_cheetah", task, 3, task_kwargs=kwargs, seeds=[4, 1, 9])
    assert isinstance(env, batch.CheetahBatch) and (env._kernel is not None) == (compiled and compiled_code.enabled())
    actions = _random_actions(env, 25)
    batched = _run(env, actions)
    assert (np.stack([t.step_type for t in batched]) == dm_env.StepType.LAST).sum() >= 3
    _assert_equal(batched, _reference("half_cheetah", task, kwargs, np.array([4, 1, 9]), actions))


def test_the_python_loop_batch_gives_the_same_numbers(monkeypatch) -> None:
    fast = tasks.load_batch("dubins_room", "exit", 3, task_kwargs=SMALL_ROOM, seeds=[1, 2, 3])
    monkeypatch.setattr(batch, "batch_class", lambda env: batch.BatchEnvironment)
    slow = tasks.load_batch("dubins_room", "exit", 3, task_kwargs=SMALL_ROOM, seeds=[1, 2, 3])
    assert type(slow) is batch.BatchEnvironment
    actions = _random_actions(fast, 60)
    for a, b in zip(_run(fast, actions), _run(slow, actions)):
        assert a.step_type.tobytes() == b.step_type.tobytes() and a.reward.tobytes() == b.reward.tobytes()
        assert a.discount.tobytes() == b.discount.tobytes()
        assert all(a.observation[k].tobytes() == b.observation[k].tobytes() for k in a.observation)


def test_specs_are_one_environments_and_flat_observations_flatten_each_row() -> None:
    for domain, task in (("dubins_room", "exit"), ("half_cheetah", "run_noisy")):
        env = tasks.load_batch(domain, task, 2, seeds=[0, 1])
        alone = tasks.load(domain, task, task_kwargs={"random": 0})
        assert env.observation_spec() == alone.observation_spec() and env.action_spec() == alone.action_spec()
        assert env.num_envs == 2
        flat = tasks.load_batch(domain, task, 2, seeds=[0, 1], environment_kwargs={"flat_observation": True})
        flat_alone = tasks.load(domain, task, task_kwargs={"random": 1}, environment_kwargs={"flat_observation": True})
        assert flat.observation_spec() == flat_alone.observation_spec()
        first = flat.reset().observation["observations"]
        assert first[1].tobytes() == flat_alone.reset().observation["observations"].tobytes()
        inside = tasks.load_batch(domain, task, 2, seeds=[0, 1],
                                  task_kwargs={"environment_kwargs": {"flat_observation": True}})
        assert inside.reset().observation["observations"].tobytes() == first.tobytes()  # as load takes them too


def test_reset_takes_each_slots_next_seed_and_step_before_reset_starts_episodes() -> None:
    env = tasks.load_batch("dubins_room", "exit", 2, seeds=[5, 8])
    first = env.step(np.zeros((2, 1)))  # dm_control's convention: a step before any reset resets
    assert (first.step_type == dm_env.StepType.FIRST).all()
    second = env.reset()  # the next episode of each slot: seeds 5 + 2 and 8 + 2
    alone = tasks.load("dubins_room", "exit", task_kwargs={"random": 10}).reset()
    assert second.observation["pose"][1].tobytes() == alone.observation["pose"].tobytes()


@pytest.mark.parametrize("call, match", [
    (lambda: tasks.load_batch("dubins_room", "exit", 0), r"num_envs must be an integer in \[1, 65536\], got 0"),
    (lambda: tasks.load_batch("dubins_room", "exit", 2, seeds=[1]), "seeds must hold num_envs=2 seeds, got 1"),
    (lambda: tasks.load_batch("dubins_room", "exit", 1, seeds=[-1]), r"seeds must be integers in \[0, 2\*\*32\)"),
    (lambda: tasks.load_batch("dubins_room", "exit", 1, task_kwargs={"random": 3}), "task_kwargs\\['random'\\] = 3"),
    (lambda: tasks.load_batch("dubins_room", "nope", 1), "unknown task 'nope'"),
    (lambda: tasks.load_batch("dubins_room", "exit", 3, seeds=5), "seeds must be a sequence of num_envs=3 integers"),
    (lambda: tasks.load_batch("dubins_room", "exit", 10**9), r"num_envs must be an integer in \[1, 65536\]"),
])
def test_bad_arguments_name_the_value(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("task, actions, match", [
    ("exit", np.zeros((3, 1)), r"actions must have shape \(2, 1\).*got shape \(3, 1\)"),
    ("exit", np.array([[0.0], [np.nan]]), r"actions must be finite: slot 1 got \[nan\]"),
    ("exit_discrete", np.array([0, 3]), r"indices in \[0, 3\), got \[0, 3\]"),
    ("exit_discrete", np.array([0.5, 1.0]), "integer indices"),
])
def test_bad_actions_name_the_value(task: str, actions: np.ndarray, match: str) -> None:
    env = tasks.load_batch("dubins_room", task, 2, seeds=[0, 1])
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(actions)


@pytest.mark.compiled
def test_compiled_normals_are_numpys_legacy_standard_normal() -> None:
    for seed in (0, 12345):
        ours, theirs = np.random.RandomState(seed), np.random.RandomState(seed)
        out = np.empty(20_000)
        batch._normals_kernel().dd_legacy_normals(*batch._stream_addresses(ours), len(out), out.ctypes.data)
        assert out.tobytes() == theirs.standard_normal(len(out)).tobytes()
        assert ours.standard_normal(3).tobytes() == theirs.standard_normal(3).tobytes()  # the streams moved alike


@pytest.mark.compiled
def test_rooms_with_an_odd_number_of_normals_draw_them_in_python() -> None:
    kwargs = {**SMALL_ROOM, "n_rays": 7, "sigma_1": 0.0}
    env = tasks.load_batch("dubins_room", "exit", 3, task_kwargs=kwargs, seeds=[0, 1, 2])
    assert not env._noise.compiled
    actions = _random_actions(env, 30)
    _assert_equal(_run(env, actions), _reference("dubins_room", "exit", kwargs, np.arange(3), actions))


@pytest.mark.parametrize("compiled", [True, False])
def test_an_invalid_cheetah_state_raises_dm_controls_physics_error(compiled: bool, monkeypatch) -> None:
    from dm_control.rl import control

    if not compiled:
        monkeypatch.setattr(half_cheetah, "batch_kernel", lambda: None)
    env = tasks.load_batch("half_cheetah", "run", 2, seeds=[0, 1])
    env.reset()
    env.envs[1].physics.data.qpos[2] = np.nan
    with pytest.raises(control.PhysicsError, match="mjWARN_BADQPOS"):
        env.step(np.zeros((2, 6)))


@pytest.mark.parametrize("domain, task", [("dubins_room", "exit"), ("half_cheetah", "run_noisy")])
def test_slots_started_and_stepped_by_the_caller_equal_single_environments(domain: str, task: str) -> None:
    kwargs = SMALL_ROOM if domain == "dubins_room" else {"time_limit": 0.3}
    env = tasks.load_batch(domain, task, 3, task_kwargs=kwargs, seeds=[0, 0, 0])
    alone = {slot: tasks.load(domain, task, task_kwargs={**kwargs, "random": seed}) for slot, seed in ((2, 11), (0, 5))}
    for slot, seed in ((2, 11), (0, 5)):
        first, reference = env.start(slot, seed), alone[slot].reset()
        assert first.observation.keys() == reference.observation.keys()
        assert all(first.observation[k].tobytes() == reference.observation[k].tobytes() for k in first.observation)
    with pytest.raises(ValueError, match=r"slots must be distinct slots in \[0, 3\).*got \[1\]"):
        env.step_slots([1], np.zeros((1, *env.action_spec().shape)))
    rng, slots = np.random.default_rng(1), [2, 0]
    while slots:
        actions = rng.uniform(-1, 1, (len(slots), *env.action_spec().shape))
        batched = env.step_slots(slots, actions)
        for row, slot in enumerate(slots):
            reference = alone[slot].step(actions[row])
            assert (batched.step_type[row], batched.reward[row], batched.discount[row]) == \
                (reference.step_type, reference.reward, reference.discount)
            assert all(batched.observation[k][row].tobytes() == v.tobytes() for k, v in reference.observation.items())
        slots = [s for row, s in enumerate(slots) if batched.step_type[row] != dm_env.StepType.LAST]


class _RandomActions(rollout.Controller):
    """Seeded random actions (continuous tasks), the same sequence for the same calls."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.rng, self.shape = np.random.default_rng(0), shape

    def __call__(self, novice_obs, expert_obs, episodes) -> rollout.Step:
        n = len(novice_obs)
        return rollout.Step(self.rng.uniform(-1.2, 1.2, (n, *self.shape)), np.ones(n, bool), np.zeros(n, bool))


@pytest.mark.parametrize("task, kwargs, controller", [
    ("dubins_room/exit", SMALL_ROOM, lambda: _RandomActions((1,))),
    ("dubins_room/exit", {}, lambda: rollout.ExpertController(experts.load("dubins_room"))),
    ("half_cheetah/run_noisy", {"time_limit": 0.5}, lambda: _RandomActions((6,))),
])
def test_the_loops_rollouts_are_the_same_with_the_batched_physics(task: str, kwargs: dict, controller) -> None:
    factory = rollout.env_factory(task, kwargs)
    batched = rollout.EnvBatch(factory, 3)
    alone = rollout.EnvBatch(lambda random: factory(random=random), 3)  # not a TaskFactory: each environment steps itself
    assert (batched.stepper is not None or not compiled_code.enabled()) and alone.stepper is None
    seeds = rollout.episode_seeds(0, 0, 0, 7)
    a, b = (rollout.run_episodes(batch, seeds, controller()) for batch in (batched, alone))
    for field in ("returns", "crashed", "lengths", "observations", "labels"):
        assert getattr(a, field).tobytes() == getattr(b, field).tobytes(), field
    assert (a.steps, a.novice_steps, a.expert_queries) == (b.steps, b.novice_steps, b.expert_queries)


def test_the_docs_example_runs() -> None:
    text = (Path(__file__).resolve().parent.parent / "docs" / "tasks.md").read_text()
    section = text[text.index("## Many environments at once"):]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    scope: dict = {}
    exec(compile(code, "docs/tasks.md", "exec"), scope)  # noqa: S102
    assert len(scope["finished"]) > 64 and set(scope["finished"]) <= {-1.0, 0.0, 1.0}


@pytest.mark.compiled
def test_a_subclassed_task_is_stepped_by_its_own_step() -> None:
    class Mine(dubins_room.DubinsExit):
        def get_reward(self, physics) -> float:
            return 2.0

    env = dubins_room._environment(Mine(random=0), {}, 30.0, None)
    assert batch.batch_class(env) is batch.BatchEnvironment
    assert batch.batch_class(tasks.load("dubins_room", "exit")) is batch.RoomBatch


def _same_state(a: np.random.RandomState, b: np.random.RandomState) -> bool:
    x, y = a.get_state(), b.get_state()
    return x[0] == y[0] and (x[1] == y[1]).all() and x[2:] == y[2:]


@pytest.mark.parametrize("domain, task", [("dubins_room", "exit"), ("half_cheetah", "run_noisy")])
def test_each_episodes_noise_stream_is_a_fresh_randomstate_of_its_seed(domain: str, task: str) -> None:
    env = tasks.load(domain, task, task_kwargs={"random": 3})
    for _ in range(2):  # the second episode reseeds the first one's stream in place
        replay = np.random.RandomState()
        replay.set_state(env.task.random.get_state())
        env.reset()
        if domain == "dubins_room":  # initialize_episode's draws: the start, then the noise's seed
            replay.uniform(20.0, 80.0, 2), replay.uniform(-np.pi, np.pi)
        else:
            replay.normal(0.0, half_cheetah.QPOS_NOISE, 9), replay.normal(0.0, half_cheetah.QVEL_NOISE, 9)
        fresh = np.random.RandomState(replay.randint(2**31 - 1))
        assert _same_state(replay, env.task.random)
        if domain == "dubins_room":  # the first observation's noise
            fresh.standard_normal((2, 100))
            assert _same_state(fresh, env.task.noise_random)
        else:
            fresh.normal(0.0, 0.1, 20)
            assert _same_state(fresh, env.task.noise_random)


def test_without_compiled_code_batches_step_in_python_with_the_same_numbers(monkeypatch) -> None:
    kernels = (room.room_kernel, half_cheetah.batch_kernel, batch._normals_kernel)
    both = (("dubins_room", "exit"), ("half_cheetah", "run"))
    compiled = [tasks.load_batch(d, t, 2, seeds=[0, 1]) for d, t in both]
    monkeypatch.setenv("DROPDAGGER_COMPILED", "0")
    for kernel in kernels:
        kernel.cache_clear()
    try:
        python = [tasks.load_batch(d, t, 2, seeds=[0, 1]) for d, t in both]
        assert type(python[0]) is batch.BatchEnvironment and python[1]._kernel is None
        for a, b in zip(compiled, python):
            actions = _random_actions(a, 20)
            for x, y in zip(_run(a, actions), _run(b, actions)):
                assert x.reward.tobytes() == y.reward.tobytes()
                assert all(x.observation[k].tobytes() == y.observation[k].tobytes() for k in x.observation)
    finally:
        monkeypatch.delenv("DROPDAGGER_COMPILED")
        for kernel in kernels:
            kernel.cache_clear()

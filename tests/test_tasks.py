"""Checks every registered task, as dm_control's suite_test.py does for the suite."""

from __future__ import annotations

import unittest

import dm_env
import numpy as np
import pytest
from dm_env import specs, test_utils

from dropdagger import tasks

TASKS = [f"{d}/{t}" for d, t in tasks.ALL_TASKS]
CONTINUOUS = [name for name in TASKS if not name.endswith("_discrete")]


def _load(name: str, seed: int | None = 0) -> dm_env.Environment:
    domain, task = tasks.parse_task(name)
    return tasks.load(domain, task, task_kwargs={"random": seed})


def _random_actions(env: dm_env.Environment, n: int, seed: int = 0):
    spec = env.action_spec()
    rng = np.random.default_rng(seed)
    for _ in range(n):
        if isinstance(spec, specs.DiscreteArray):
            yield np.asarray(rng.integers(spec.num_values), dtype=spec.dtype)
        else:
            yield rng.uniform(spec.minimum, spec.maximum, spec.shape).astype(spec.dtype)


def _conformance_case(name: str) -> type:
    """A dm_env conformance TestCase for one task, with actions enough to end an episode."""

    def make_object_under_test(self):
        return _load(name)

    def make_action_sequence(self):
        # Several episodes' worth: every task ends (time limit, crash or exit) well before.
        yield from _random_actions(self.environment, 1200)

    cls_name = "TestConformance_" + name.replace("/", "_")
    return type(cls_name, (test_utils.EnvironmentTestMixin, unittest.TestCase),
                {"make_object_under_test": make_object_under_test, "make_action_sequence": make_action_sequence})


for _name in TASKS:
    globals()["TestConformance_" + _name.replace("/", "_")] = _conformance_case(_name)


def test_registry_lists_every_task() -> None:
    assert ("half_cheetah", "run") in tasks.ALL_TASKS
    assert ("half_cheetah", "run_noisy") in tasks.ALL_TASKS
    assert ("dubins_room", "exit") in tasks.ALL_TASKS
    assert ("dubins_room", "exit_discrete") in tasks.ALL_TASKS
    assert set(tasks.TASKS_BY_DOMAIN) == {d for d, _ in tasks.ALL_TASKS}


@pytest.mark.parametrize("name", TASKS)
def test_observations_match_specs_and_are_finite(name: str) -> None:
    env = _load(name)
    spec = env.observation_spec()
    timestep = env.reset()
    for action in _random_actions(env, 150):
        for key, value in timestep.observation.items():
            spec[key].validate(value)
            assert np.all(np.isfinite(value)), key
        if timestep.last():
            timestep = env.reset()
        else:
            timestep = env.step(action)


@pytest.mark.parametrize("name", TASKS)
def test_same_seed_same_episode(name: str) -> None:
    def trajectory(seed: int) -> list:
        env = _load(name, seed)
        steps = [env.reset()]
        for action in _random_actions(env, 120, seed=seed):
            if steps[-1].last():
                break
            steps.append(env.step(action))
        return steps

    a, b = trajectory(3), trajectory(3)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.reward == y.reward and x.discount == y.discount
        for key in x.observation:
            np.testing.assert_array_equal(x.observation[key], y.observation[key])


@pytest.mark.parametrize("name", TASKS)
def test_initial_states_are_randomised(name: str) -> None:
    env = _load(name, 0)
    first = [env.reset().observation for _ in range(3)]
    for key in first[0]:
        assert not np.array_equal(first[0][key], first[1][key]), key
        assert not np.array_equal(first[1][key], first[2][key]), key


@pytest.mark.parametrize("name", TASKS)
def test_observations_share_no_memory(name: str) -> None:
    env = _load(name)
    a = env.reset().observation
    b = env.step(np.zeros(env.action_spec().shape)).observation
    for key in a:
        assert not np.may_share_memory(a[key], b[key]), key
    for k1 in a:
        for k2 in a:
            if k1 != k2:
                assert not np.may_share_memory(a[k1], a[k2]), (k1, k2)


@pytest.mark.parametrize("name", TASKS)
@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda shape: np.zeros(shape + (2,)), "shape"),
        (lambda shape: np.full(shape, np.nan), "finite"),
        (lambda shape: np.full(shape, np.inf), "finite"),
        (lambda shape: np.array(["a"] * int(np.prod(shape))).reshape(shape), "dtype"),
        (lambda shape: np.zeros(shape, dtype=complex), "dtype"),
    ],
)
def test_bad_actions_are_refused(name: str, bad, match: str) -> None:
    env = _load(name)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(bad(env.action_spec().shape))


@pytest.mark.parametrize("name", CONTINUOUS)
def test_out_of_range_actions_are_clipped(name: str) -> None:
    a, b = _load(name, 5), _load(name, 5)
    a.reset(), b.reset()
    spec = a.action_spec()
    big = a.step(np.full(spec.shape, 7.0))
    edge = b.step(np.asarray(spec.maximum, dtype=float))
    assert big.reward == edge.reward
    for key in big.observation:
        np.testing.assert_array_equal(big.observation[key], edge.observation[key])


@pytest.mark.parametrize("name", TASKS)
def test_render_gives_an_rgb_image(name: str) -> None:
    env = _load(name)
    env.reset()
    frame = env.physics.render(height=48, width=64, camera_id=0)
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0  # not blank


RENDER_AFTER = """
import sys
if sys.argv[1] == "dm_control first":
    from dm_control import suite  # noqa: F401 - picks its GL backend with MUJOCO_GL unset
    from dm_control.suite.wrappers import pixels
    from dropdagger import tasks
else:
    from dropdagger import tasks
    from dm_control import suite  # noqa: F401
    from dm_control.suite.wrappers import pixels
env = tasks.load("half_cheetah", "run", task_kwargs={"random": 0})
env.reset()
frame = env.physics.render(height=48, width=64, camera_id=0)
seen = pixels.Wrapper(tasks.load("half_cheetah", "run"), render_kwargs={"height": 24, "width": 32}).reset()
print(frame.shape, frame.std() > 0, seen.observation["pixels"].shape)
"""


@pytest.mark.parametrize("order", ["dm_control first", "dropdagger first"])
def test_half_cheetah_renders_in_either_import_order(order: str) -> None:
    """With MUJOCO_GL unset, dm_control imported first picks its backend itself (GLFW, which finds
    no display here); the task's first render still gets a context."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    result = subprocess.run([sys.executable, "-c", RENDER_AFTER, order], capture_output=True, text=True, timeout=300,
                            env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split("\n")[0] == "(48, 64, 3) True (24, 32, 3)", result.stdout


@pytest.mark.parametrize("name", TASKS)
def test_every_action_spec_is_named(name: str) -> None:
    spec = _load(name).action_spec()
    assert isinstance(spec.name, str) and spec.name, f"{name}: action spec {spec!r} has no name"


@pytest.mark.parametrize("name", TASKS)
def test_tasks_name_their_views(name: str) -> None:
    env = _load(name)
    keys = set(env.observation_spec())
    assert set(env.task.expert_keys) <= keys and set(env.task.novice_keys) <= keys


def test_unknown_names_list_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="valid domains.*half_cheetah"):
        tasks.load("cheetah_room", "run")
    with pytest.raises(ValueError, match="valid tasks.*run_noisy"):
        tasks.load("half_cheetah", "walk")
    with pytest.raises(ValueError, match="valid: "):
        tasks.load("half_cheetah", "run", task_kwargs={"noise": 1})
    with pytest.raises(ValueError, match="valid tasks"):
        tasks.parse_task("half_cheetah")


@pytest.mark.parametrize("domain, task", [("dubins_room", "exit"), ("half_cheetah", "run")])
@pytest.mark.parametrize("task_kwargs, environment_kwargs, match", [
    ({}, {"time_limit": 1.0}, r"environment_kwargs\['time_limit'\] = 1.0: set the episode's length with task_kwargs"),
    ({}, {"foo": 1}, r"unknown environment_kwargs \['foo'\]; valid: \['flat_observation', 'legacy_step'\]"),
    ({"time_limit": 0.07}, None, r"time_limit must be a whole number of control steps of 0.\d+ s, got 0.07"),
    ({"time_limit": -1.0}, None, "time_limit must be a positive number of seconds, got -1.0"),
])
def test_episode_settings_are_the_tasks_and_checked(domain: str, task: str, task_kwargs: dict,
                                                   environment_kwargs: dict | None, match: str) -> None:
    """Both tasks take the episode's length and control step from their own parameters and
    refuse the same wrong settings the same way."""
    with pytest.raises(ValueError, match=match):
        tasks.load(domain, task, task_kwargs=task_kwargs, environment_kwargs=environment_kwargs)


@pytest.mark.parametrize("seed", [1.5, "abc", -1, 2**40, True])
def test_bad_seeds_are_refused_with_the_name(seed: object) -> None:
    with pytest.raises(ValueError, match=r"task_kwargs\['random'\]"):
        tasks.load("dubins_room", "exit", task_kwargs={"random": seed})


def test_a_users_own_tasks_module_breaks_nothing_of_dropdagger(tmp_path) -> None:
    """A `tasks.py` of the user's, first on the path and imported first: experts, the loop and the CLI still work."""
    import subprocess
    import sys

    (tmp_path / "tasks.py").write_text("WHOSE = 'mine'\n")
    script = """
import tasks
assert tasks.WHOSE == 'mine'
from dropdagger import experts, rules
from dropdagger.loop import dagger
from dropdagger import tasks as dd_tasks
from dropdagger.loop.dagger import DaggerConfig
from dropdagger.novice import NoviceConfig
env = dd_tasks.load("dubins_room", "exit", task_kwargs={"random": 0})
expert = experts.load("dubins_room", env=env)
config = DaggerConfig(epochs=1, episodes=1, eval_episodes=1, novice=NoviceConfig(train_steps=2))
records = dagger.run("dubins_room/exit", expert, rules.BehaviorCloning(), config, seed=0)
assert len(records) == 1, records
import sys
assert sys.modules["tasks"].WHOSE == 'mine'
print("ok")
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr
    cli = subprocess.run([sys.executable, "-m", "dropdagger.cli", "run", "--task", "dubins_room/exit", "--rule",
                          "behavior_cloning", "--epochs", "1", "--episodes", "1", "--train-epochs", "1",
                          "--out", str(tmp_path / "out"), "--quiet"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert cli.returncode == 0, cli.stderr
    assert list((tmp_path / "out").rglob("results.csv"))


def test_import_tasks_is_an_alias_of_dropdagger_tasks() -> None:
    import importlib

    import dropdagger.tasks
    import dropdagger.tasks.room

    alias = importlib.import_module("tasks")
    assert alias is dropdagger.tasks and alias.__name__ == "dropdagger.tasks"
    assert importlib.import_module("tasks.room") is dropdagger.tasks.room

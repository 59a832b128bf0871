"""HalfCheetah: the model equals rllab's/gymnasium's; observation, reward and reset follow rllab's
convention by default and gym's HalfCheetah-v1 with ``convention="gym"``; 5 physics steps per control step."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from dropdagger import tasks
from dropdagger.tasks import half_cheetah
from dropdagger.tasks.base import ImitationTask


def test_model_matches_gymnasiums_half_cheetah() -> None:
    gymnasium = pytest.importorskip("gymnasium")
    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs/mujoco/assets/half_cheetah.xml")
    reference = mujoco.MjModel.from_xml_path(path)
    ours = mujoco.MjModel.from_xml_path(half_cheetah._MODEL_PATH)
    np.testing.assert_allclose(ours.body_mass, reference.body_mass, rtol=1e-12)
    np.testing.assert_allclose(ours.body_inertia, reference.body_inertia, rtol=1e-12)
    np.testing.assert_array_equal(ours.actuator_gear[:, 0], [120, 90, 60, 120, 60, 30])
    assert ours.opt.timestep == reference.opt.timestep == 0.01
    a, b = mujoco.MjData(reference), mujoco.MjData(ours)
    rng = np.random.default_rng(0)
    a.qpos[:] = b.qpos[:] = rng.normal(0, 0.01, ours.nq)
    a.qvel[:] = b.qvel[:] = rng.normal(0, 0.1, ours.nv)
    for _ in range(100):  # one episode of rllab's HalfCheetah
        a.ctrl[:] = b.ctrl[:] = rng.uniform(-1, 1, ours.nu)
        mujoco.mj_step(reference, a)
        mujoco.mj_step(ours, b)
    np.testing.assert_allclose(b.qpos, a.qpos, atol=1e-10)
    np.testing.assert_allclose(b.qvel, a.qvel, atol=1e-9)


def test_observation_and_reward_from_mujoco_data() -> None:
    env = tasks.load("half_cheetah", "run", task_kwargs={"random": 1})
    timestep = env.reset()
    rng = np.random.default_rng(1)
    model, data = env.physics.model.ptr, env.physics.data.ptr
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    for _ in range(30):
        action = rng.uniform(-1.5, 1.5, 6)
        timestep = env.step(action)
        mujoco.mj_subtreeVel(model, data)
        expected_obs = np.concatenate([data.qpos[1:], data.qvel, data.subtree_com[torso]])
        np.testing.assert_allclose(timestep.observation["state"], expected_obs, atol=1e-12)
        np.testing.assert_array_equal(timestep.observation["novice_state"], timestep.observation["state"])
        clipped = np.clip(action, -1, 1)
        expected_reward = data.subtree_linvel[torso][0] - 0.05 * np.sum(clipped**2)
        assert timestep.reward == pytest.approx(expected_reward, abs=1e-10)


def test_episode_is_100_steps_and_truncated() -> None:
    env = tasks.load("half_cheetah", "run", task_kwargs={"random": 0})
    timestep, steps = env.reset(), 0
    while not timestep.last():
        timestep = env.step(np.zeros(6))
        steps += 1
    assert steps == 100 and timestep.discount == 1.0


def test_reset_noise_is_rllabs() -> None:
    env = tasks.load("half_cheetah", "run", task_kwargs={"random": 0})
    qpos, qvel = [], []
    for _ in range(300):
        env.reset()
        qpos.append(env.physics.data.qpos.copy())
        qvel.append(env.physics.data.qvel.copy())
    assert np.std(qpos) == pytest.approx(0.01, rel=0.1)
    assert np.std(qvel) == pytest.approx(0.1, rel=0.1)
    assert abs(np.mean(qpos)) < 0.002 and abs(np.mean(qvel)) < 0.02


def test_noisy_task_adds_novice_noise_only() -> None:
    env = tasks.load("half_cheetah", "run_noisy", task_kwargs={"random": 0})
    diffs = []
    timestep = env.reset()
    while not timestep.last():
        diffs.append(timestep.observation["novice_state"] - timestep.observation["state"])
        timestep = env.step(np.zeros(6))
    diffs = np.array(diffs)
    assert diffs.std() == pytest.approx(0.1, rel=0.05)
    assert abs(diffs.mean()) < 0.01


def test_noise_changes_only_the_novices_view() -> None:
    noisy = tasks.load("half_cheetah", "run_noisy", task_kwargs={"random": 4})
    clean = tasks.load("half_cheetah", "run", task_kwargs={"random": 4})
    rng = np.random.default_rng(0)
    for _ in range(2):  # two episodes: the streams stay aligned across resets
        a, b = noisy.reset(), clean.reset()
        while not a.last():
            np.testing.assert_array_equal(a.observation["state"], b.observation["state"])
            assert not np.array_equal(a.observation["novice_state"], a.observation["state"])
            action = rng.uniform(-1, 1, 6)
            a, b = noisy.step(action), clean.step(action)
            assert a.reward == b.reward


@pytest.mark.parametrize("kwargs, match", [
    ({"novice_noise": -0.1}, "novice_noise"),
    ({"novice_noise": float("nan")}, "novice_noise"),
    ({"time_limit": 0}, "time_limit"),
    ({"time_limit": "long"}, "time_limit"),
    ({"novice_noise": "a"}, "novice_noise"),
    ({"frame_skip": 0}, "frame_skip"),
    ({"frame_skip": 2.5}, "frame_skip"),
    ({"convention": "mujoco"}, r"convention must be one of \['rllab', 'gym'\], got 'mujoco'"),
    ({"convention": None}, "convention"),
])
def test_bad_parameters(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        tasks.load("half_cheetah", "run_noisy", task_kwargs=kwargs)


@pytest.mark.parametrize("key", ["control_timestep", "n_sub_steps"])
def test_control_step_is_set_by_frame_skip(key: str) -> None:
    with pytest.raises(ValueError, match=f"{key}.*frame_skip"):
        tasks.load("half_cheetah", "run", environment_kwargs={key: 0.05})


@pytest.mark.parametrize("task", ["run", "run_noisy"])
def test_frame_skip_defaults_to_gyms_5(task: str) -> None:
    env = tasks.load("half_cheetah", task, task_kwargs={"random": 0})
    assert env.task.frame_skip == 5 and env.task.convention == "rllab"
    timestep, steps = env.reset(), 0
    while not timestep.last():
        timestep = env.step(np.zeros(6))
        steps += 1
    assert steps == 100 and env.physics.data.time == pytest.approx(5.0)  # 5 physics steps of 0.01 s each
    slow = tasks.load("half_cheetah", task, task_kwargs={"random": 0, "frame_skip": 1})
    assert slow.task.frame_skip == 1 and slow.control_timestep() == pytest.approx(0.01)


def _gym_env(frame_skip: int = 5, task: str = "run", seed: int = 0):
    return tasks.load("half_cheetah", task, task_kwargs={"random": seed, "frame_skip": frame_skip, "convention": "gym"})


def test_gym_observation_is_qpos_1_on_and_qvel() -> None:
    env = _gym_env()
    assert env.task.convention == "gym"
    assert env.observation_spec()["state"].shape == env.observation_spec()["novice_state"].shape == (17,)
    timestep = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        data = env.physics.data
        np.testing.assert_array_equal(timestep.observation["state"], np.concatenate([data.qpos[1:], data.qvel]))
        np.testing.assert_array_equal(timestep.observation["novice_state"], timestep.observation["state"])
        timestep = env.step(rng.uniform(-1, 1, 6))
    noisy = _gym_env(task="run_noisy").reset().observation
    assert noisy["novice_state"].shape == (17,) and not np.array_equal(noisy["novice_state"], noisy["state"])


@pytest.mark.parametrize("frame_skip", [1, 5])
def test_gym_reward_is_root_x_velocity_minus_control_cost(frame_skip: int) -> None:
    env = _gym_env(frame_skip, seed=3)
    env.reset()
    model = mujoco.MjModel.from_xml_path(half_cheetah._MODEL_PATH)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(20):
        # Replay the step on raw MuJoCo: `frame_skip` steps of 0.01 s from the env's state.
        data.qpos[:], data.qvel[:] = env.physics.data.qpos, env.physics.data.qvel
        data.qacc_warmstart[:] = env.physics.data.qacc_warmstart
        action = rng.uniform(-1.5, 1.5, 6)
        clipped = np.clip(action, -1, 1)
        x_before = data.qpos[0]
        data.ctrl[:] = clipped
        for _ in range(frame_skip):
            mujoco.mj_step(model, data)
        expected = (data.qpos[0] - x_before) / (0.01 * frame_skip) - 0.1 * np.sum(clipped**2)
        timestep = env.step(action)
        np.testing.assert_allclose(env.physics.data.qpos, data.qpos, atol=1e-9)
        assert timestep.reward == pytest.approx(expected, abs=1e-6)


def test_gym_reset_is_uniform_qpos_and_gaussian_qvel() -> None:
    env = _gym_env()
    qpos0 = env.physics.model.qpos0.copy()
    dq, qvel = [], []
    for _ in range(300):
        env.reset()
        dq.append(env.physics.data.qpos - qpos0)
        qvel.append(env.physics.data.qvel.copy())
    dq, qvel = np.array(dq), np.array(qvel)
    assert np.all(np.abs(dq) <= 0.1) and np.abs(dq).max() > 0.099  # U(-0.1, 0.1): bounded, fills the range
    assert np.std(dq) == pytest.approx(0.1 / np.sqrt(3), rel=0.05)
    assert np.std(qvel) == pytest.approx(0.1, rel=0.1) and np.abs(qvel).max() > 0.25  # Gaussian tails
    assert abs(np.mean(dq)) < 0.005 and abs(np.mean(qvel)) < 0.02


def test_gym_convention_is_reproducible_from_the_seed() -> None:
    """Reset noise and the novice's noise stream both derive from the task's seed."""
    a, b = _gym_env(task="run_noisy", seed=5), _gym_env(task="run_noisy", seed=5)
    np.testing.assert_array_equal(a.reset().observation["novice_state"], b.reset().observation["novice_state"])


@pytest.mark.parametrize("convention, size", [("rllab", 20), ("gym", 17)])
def test_task_declares_the_views_the_loop_reads(convention: str, size: int) -> None:
    env = tasks.load("half_cheetah", "run_noisy", task_kwargs={"convention": convention, "frame_skip": 1})
    task = env.task
    assert isinstance(task, ImitationTask) and task.convention == convention and task.frame_skip == 1
    assert task.expert_keys == ("state",) and task.novice_keys == ("novice_state",)
    assert task.action_values is None and not task.crashed(env.physics)
    assert {k: s.shape for k, s in env.observation_spec().items()} == {"state": (size,), "novice_state": (size,)}


def test_physics_step_equals_dm_controls_bit_for_bit() -> None:
    """The lean step makes dm_control's MuJoCo calls: whole episodes equal dm_control's own
    `Physics.step` in every field of the state, at frame skips 1 and 5."""
    from dm_control.mujoco import Physics as DmControlPhysics

    for frame_skip in (1, 5):
        ours, theirs = (tasks.load("half_cheetah", "run", task_kwargs={"random": 3, "frame_skip": frame_skip})
                        for _ in range(2))
        ours.reset(), theirs.reset()
        rng = np.random.default_rng(frame_skip)
        for _ in range(100):
            ours.physics.set_control(control := rng.uniform(-1, 1, 6))
            theirs.physics.set_control(control)
            ours.physics.step(frame_skip)
            DmControlPhysics.step(theirs.physics, frame_skip)
            np.testing.assert_array_equal(ours.physics.get_state(), theirs.physics.get_state())
            np.testing.assert_array_equal(ours.physics.data.sensordata, theirs.physics.data.sensordata)


def test_an_invalid_state_is_reported_as_dm_control_does(caplog) -> None:
    """A NaN in the state raises dm_control's PhysicsError naming MuJoCo's warning, or logs
    it inside `suppress_physics_errors`, as dm_control's own step does."""
    from dm_control.rl import control

    def broken() -> half_cheetah.Physics:
        env = tasks.load("half_cheetah", "run", task_kwargs={"random": 0})
        env.reset()
        env.physics.data.qpos[2] = np.nan
        return env.physics

    with pytest.raises(control.PhysicsError, match="mjWARN_BADQPOS"):
        broken().step(5)
    physics = broken()
    with physics.suppress_physics_errors():
        physics.step(5)
    assert "Physics state is invalid. Warning(s) raised: mjWARN_BADQPOS" in caplog.text
    assert np.isfinite(physics.data.qpos).all()  # MuJoCo reset the state

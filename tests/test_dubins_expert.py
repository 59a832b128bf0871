"""The Dubins room expert: its parameters, its labels, and that it gets out."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tasks
from dropdagger import dubins_paths
from dropdagger.experts.dubins import DubinsExpert, drive
from tasks.dubins_room import RoomConfig


def _env(seed: int = 0, **kwargs):
    return tasks.load("dubins_room", "exit", task_kwargs={"random": seed, **kwargs})


@pytest.fixture(scope="module")
def expert() -> DubinsExpert:
    return DubinsExpert.for_task(_env())


def _label(expert: DubinsExpert, *pose: float) -> float:
    return float(expert({"pose": np.array(pose)})[0])


def test_for_task_reads_the_task_parameters() -> None:
    env = _env(speed=5.0, exit_width=30.0)
    expert = DubinsExpert.for_task(env)
    assert expert.config is env.physics.config
    assert expert.radius == 5.0 and expert.config.exit_span == (35.0, 65.0)
    assert DubinsExpert().config == RoomConfig()  # the task's defaults
    with pytest.raises(ValueError, match="dubins_room"):
        DubinsExpert.for_task(object())


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError, match="clearance"):
        DubinsExpert(clearance=-1.0)
    with pytest.raises(ValueError, match="n_goals"):
        DubinsExpert(n_goals=0)
    with pytest.raises(ValueError, match="sample_step"):
        DubinsExpert(sample_step=0.0)


@pytest.mark.parametrize(
    "observation, match",
    [
        ({}, "missing"),
        ({"pose": np.zeros(2)}, "shape"),
        ({"pose": np.array([1.0, np.nan, 0.0])}, "finite"),
        (np.zeros(3), "observation dict"),
    ],
)
def test_bad_observations_raise(expert: DubinsExpert, observation, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        expert(observation)


def test_reads_only_the_pose(expert: DubinsExpert) -> None:
    observation = _env().reset().observation
    assert expert.observation_shapes == {"pose": (3,)} and expert.domain == "dubins_room"
    lidar_only = dict(observation, lidar=np.zeros(3))
    np.testing.assert_array_equal(expert(observation), expert(lidar_only))


def test_batch_equals_one_at_a_time_and_is_deterministic(expert: DubinsExpert) -> None:
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(2, 98, (40, 2)), rng.uniform(-math.pi, math.pi, 40)])
    labels = expert.batch({"pose": poses})
    assert labels.shape == (40, 1) and labels.dtype == np.float64
    assert np.all(np.abs(labels) <= 1.0)
    np.testing.assert_array_equal(labels, expert.batch({"pose": poses}))
    np.testing.assert_array_equal(labels[:, 0], [_label(expert, *p) for p in poses])


def test_finite_state_controls(expert: DubinsExpert) -> None:
    assert _label(expert, 50.0, 70.0, math.pi / 2) == 0.0  # straight out of the exit
    assert _label(expert, 50.0, 50.0, 0.0) == 1.0  # facing right: turn left
    assert _label(expert, 50.0, 50.0, math.pi) == -1.0  # facing left: turn right


def test_a_turn_ending_inside_the_step_is_blended(expert: DubinsExpert) -> None:
    # Put the car 0.3 m before the end of its path's first turn: the label turns 0.03 rad
    # over the step (0.3 rad/s) and goes straight for the rest, instead of overshooting.
    plan = expert.plan(np.array([[30.0, 40.0, 0.0]]))
    signs = dubins_paths.word_signs(dubins_paths.WORDS[plan["word"][0]])
    segments = plan["segments"][0]
    assert signs[0] == 1.0 and signs[1] == 0.0 and segments[1] * expert.radius > 1.0
    near_end = dubins_paths.poses_along(
        signs, segments, np.array([30.0, 40.0, 0.0]), expert.radius,
        np.array([segments[0] * expert.radius - 0.3]),
    )[0]
    assert _label(expert, *near_end) == pytest.approx(0.3, abs=1e-6)


def _episodes(expert: DubinsExpert, seeds: range, **env_kwargs) -> tuple:
    """Returns, steps, planned length to the exit at the start, and left-right switches."""
    envs = [_env(s, **env_kwargs) for s in seeds]
    returns, steps = np.zeros(len(envs)), np.zeros(len(envs), dtype=int)
    planned = np.zeros(len(envs))
    switches = np.zeros(len(envs), dtype=int)
    for i, env in enumerate(envs):
        observation = env.reset().observation
        planned[i] = expert.plan(observation["pose"][None])["exit_length"][0]
        last_turn = 0.0
        while True:
            action = expert(observation)
            turn = np.sign(action[0]) if abs(action[0]) > 1e-3 else 0.0
            switches[i] += bool(turn and last_turn and turn != last_turn)
            last_turn = turn or last_turn
            timestep = env.step(action)
            observation = timestep.observation
            returns[i] += timestep.reward
            steps[i] += 1
            if timestep.last():
                break
    return returns, steps, planned, switches


def test_gets_out_from_50_starts_without_circling_or_chattering(expert: DubinsExpert) -> None:
    returns, steps, planned, switches = _episodes(expert, range(50), n_rays=1)
    assert np.all(returns == 1.0)
    # It follows its first plan: one step of travel per metre, nothing added.
    assert np.all(steps <= planned + 1.0)
    assert switches.max() <= 2  # a Dubins path turns at most L-R-L


@pytest.mark.parametrize(
    "pose, detour",
    [
        ((4.0, 50.0, math.pi / 2), False),  # along the left wall
        ((96.0, 30.0, math.pi / 2 + 0.3), False),  # along the right wall, towards the room
        ((50.0, 4.0, 0.0), False),  # along the bottom wall
        ((3.05, 93.15, -0.27), True),  # top left corner: every direct path hits the top wall
        ((50.0, 30.0, -math.pi / 2), False),  # facing away from the exit
    ],
)
def test_gets_out_from_hard_but_savable_poses(
    expert: DubinsExpert, pose: tuple, detour: bool
) -> None:
    assert expert.plan(np.array([pose]))["detour"][0] == detour
    returns, _ = drive(expert, [_env(n_rays=1)], np.array([pose]))
    assert returns[0] == 1.0


def test_a_doomed_pose_is_labelled_anyway(expert: DubinsExpert) -> None:
    # 4 m from the wall facing it: any turn (radius 10 m) still reaches it.
    plan = expert.plan(np.array([[4.0, 50.0, math.pi]]))
    assert not plan["clear"][0]
    returns, _ = drive(expert, [_env(n_rays=1)], np.array([[4.0, 50.0, math.pi]]))
    assert returns[0] == -1.0


@pytest.mark.slow
def test_gets_out_from_1000_starts(expert: DubinsExpert) -> None:
    envs = [_env(s) for s in range(1000)]
    returns, steps = drive(expert, envs)
    assert np.all(returns == 1.0)
    assert steps.max() < 0.5 * 300  # less than half the 30 s time limit



def test_discrete_expert_leaves_through_the_exit() -> None:
    from dropdagger import experts
    from dropdagger.experts.dubins import DiscreteDubinsExpert, drive

    envs = [tasks.load("dubins_room", "exit_discrete", task_kwargs={"random": seed}) for seed in range(40)]
    expert = experts.load("dubins_room", env=envs[0])
    assert isinstance(expert, DiscreteDubinsExpert)
    returns, steps = drive(expert, envs)
    assert (returns == 1.0).all() and steps.max() < 150
    labels = expert.batch({"pose": np.array([[50.0, 50.0, np.pi / 2], [50.0, 50.0, 0.0]])})
    assert labels.dtype.kind == "i" and set(labels.tolist()) <= {0, 1, 2}


def test_empty_batches_and_no_waypoints() -> None:
    """An empty batch labels to an empty array; no waypoints disables detours, not the expert."""
    expert = DubinsExpert(waypoints=np.zeros((0, 3)))
    assert expert.batch({"pose": np.zeros((0, 3))}).shape == (0, 1)
    assert expert({"pose": np.array([0.0, 0.0, np.pi / 2])}).shape == (1,)

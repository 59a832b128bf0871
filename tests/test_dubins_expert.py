"""The Dubins room expert: its parameters, its labels, and that it gets out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dropdagger import tasks
from dropdagger.experts import dubins_paths
from dropdagger.experts.dubins import DubinsExpert
from dropdagger.loop.rollout import drive
from dropdagger.tasks.dubins_room import RoomConfig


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
    from dropdagger.loop.rollout import drive
    from dropdagger.experts.dubins_discrete import DiscreteDubinsExpert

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


# --- following the plan (replan_distance > 0) ------------------------------------------------


def _follower(distance: float) -> DubinsExpert:
    return DubinsExpert.for_task(_env(), replan_distance=distance)


def _planned(expert: DubinsExpert, start: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Signs, segments and steps to the exit line of the plan from `start` (3,)."""
    chosen = expert.plan(start[None])
    step_length = expert.config.speed * expert.config.control_timestep
    steps = int(math.ceil(chosen["exit_length"][0] / step_length))
    return dubins_paths.word_signs(dubins_paths.WORDS[chosen["word"][0]]), chosen["segments"][0], steps


def _counting_plans(expert: DubinsExpert) -> list[int]:
    """Wraps expert.plan to record the batch size of each call."""
    calls, plan = [], expert.plan
    expert.plan = lambda poses: calls.append(len(poses)) or plan(poses)
    return calls


@pytest.fixture(scope="module")
def replan_0_steps(expert: DubinsExpert) -> np.ndarray:
    return drive(expert, [_env(s, n_rays=1) for s in range(30)])[1]


@pytest.mark.parametrize("distance", [0.0, 2.0, math.inf])
def test_following_the_plan_gets_out(distance: float, replan_0_steps: np.ndarray) -> None:
    expert = _follower(distance)
    calls = _counting_plans(expert)
    returns, steps = drive(expert, [_env(s, n_rays=1) for s in range(30)])
    assert np.all(returns == 1.0)
    if distance > 0:
        # One plan per episode, at its start: the car stays on its predicted poses.
        assert calls == [30]
    # Re-planning at every step sometimes switches to a path a step or two shorter on the way
    # (its score is not time-consistent, see test_labels_equal_the_replanning_experts).
    # Measured over these 30 starts: 0 to 2 steps longer, 4 more in all.
    assert 0 <= (steps - replan_0_steps).min() and (steps - replan_0_steps).max() <= 2


def test_replan_0_is_todays_expert(expert: DubinsExpert) -> None:
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(2, 98, (40, 2)), rng.uniform(-math.pi, math.pi, 40)])
    today = expert.batch({"pose": poses})
    cfg = expert.config  # the label as it was computed before plans were followed
    chosen = expert.plan(poses)
    signs = np.stack([dubins_paths.word_signs(dubins_paths.WORDS[w]) for w in chosen["word"]])
    turn = dubins_paths.turn_over(signs, chosen["segments"], expert.radius, cfg.speed * cfg.control_timestep)
    np.testing.assert_array_equal(today[:, 0], np.clip(turn / cfg.control_timestep, -1, 1))
    ids = np.arange(40)
    zero = _follower(0.0)
    zero.begin_episodes(ids, {"pose": poses[::-1]})  # ignored: it plans from the queried poses
    np.testing.assert_array_equal(zero.batch({"pose": poses}, ids), today)
    np.testing.assert_array_equal(DubinsExpert.for_task(_env()).batch({"pose": poses}, ids), today)
    # Without ids, any bound labels as today.
    np.testing.assert_array_equal(_follower(math.inf).batch({"pose": poses}), today)


def test_labels_equal_the_replanning_experts(expert: DubinsExpert) -> None:
    follower = _follower(1.0)
    starts = np.stack([_env(s).reset().observation["pose"] for s in range(30)])
    follower.begin_episodes(np.arange(30), {"pose": starts})
    first = follower.batch({"pose": starts}, np.arange(30))
    np.testing.assert_array_equal(first, expert.batch({"pose": starts}))
    # Along the exact path (each pose a few cm from the car's blended steps): the time-indexed
    # label is the re-planned one wherever the re-plan is the rest of the same path.
    rest_of_path = total = 0
    for seed in range(10):
        signs, segments, n = _planned(expert, starts[seed])
        on_path = dubins_paths.poses_along(signs, segments, starts[seed], expert.radius, np.arange(n) * 1.0)
        follower.begin_episodes(np.array([seed]), {"pose": starts[seed][None]})
        labels = np.concatenate([follower.batch({"pose": p[None]}, np.array([seed])) for p in on_path])
        replanned = expert.plan(on_path)
        remaining = segments.sum() * expert.radius - np.arange(n)  # 1 m per step
        same = np.abs(replanned["segments"].sum(axis=1) * expert.radius - remaining) < 1e-6
        np.testing.assert_allclose(labels[same], expert.batch({"pose": on_path[same]}), atol=1e-9)
        rest_of_path, total = rest_of_path + same.sum(), total + n
    # The rest: near the exit, re-planning switches to another goal that crosses the line
    # sooner (a different label, which following the plan does not copy); measured: 461 of 544.
    assert rest_of_path >= 0.8 * total


def test_off_the_plan_within_the_bound_follows_beyond_it_replans(expert: DubinsExpert) -> None:
    start = np.array([30.0, 40.0, 0.0])
    signs, segments, _ = _planned(expert, start)
    assert signs[0] == 1.0 and segments[0] * expert.radius > 3.0  # a left turn first
    one = np.array([1])
    pushed = dubins_paths.poses_along(signs, segments, start, expert.radius, np.array([1.0]))[0]
    pushed += np.array([0.0, 3.0, 1.4])  # the novice swerved left: 3 m off, heading +1.4 rad
    labels = {}
    for distance in (10.0, 2.0):
        follower = _follower(distance)
        follower.begin_episodes(one, {"pose": start[None]})
        assert follower.batch({"pose": start[None]}, one)[0, 0] == 1.0
        labels[distance] = follower.batch({"pose": pushed[None]}, one)[0, 0]
    assert labels[10.0] == 1.0  # the plan's second step: still turning left
    replanned = expert({"pose": pushed})[0]
    assert labels[2.0] == replanned == -1.0  # facing past the exit: now it turns right
    # After a re-plan, the new plan is followed: its second step, from its own prediction.
    follower = _follower(2.0)
    follower.begin_episodes(one, {"pose": start[None]})
    follower.batch({"pose": start[None]}, one)
    follower.batch({"pose": pushed[None]}, one)
    signs, segments, _ = _planned(expert, pushed)
    ahead = dubins_paths.poses_along(signs, segments, pushed, expert.radius, np.array([1.0]))[0]
    time_indexed = follower._turn_rates(signs[None], segments[None], np.array([1]))
    np.testing.assert_array_equal(follower.batch({"pose": ahead[None]}, one), time_indexed)


def test_unannounced_and_restarted_episodes_plan_from_the_query(expert: DubinsExpert) -> None:
    follower = _follower(math.inf)
    a, b = np.array([[30.0, 40.0, 0.0]]), np.array([[70.0, 40.0, math.pi]])
    calls = _counting_plans(follower)
    np.testing.assert_array_equal(follower.batch({"pose": a}, np.array([7])), expert.batch({"pose": a}))
    follower.begin_episodes(np.array([7]), {"pose": b})  # a known id starts again: a new plan
    np.testing.assert_array_equal(follower.batch({"pose": b}, np.array([7])), expert.batch({"pose": b}))
    follower.end_episodes(np.array([7]))
    np.testing.assert_array_equal(follower.batch({"pose": a}, np.array([7])), expert.batch({"pose": a}))
    assert calls == [1, 1, 1]
    with pytest.raises(ValueError, match="repeat"):
        follower.batch({"pose": np.concatenate([a, b])}, np.array([3, 3]))
    with pytest.raises(ValueError, match="episodes"):
        follower.batch({"pose": a}, np.array([0.5]))


@pytest.mark.parametrize("value, shown", [(-1, "-1"), (math.nan, "nan"), ("x", "'x'"), (True, "True")])
def test_bad_replan_distances_raise(value: object, shown: str) -> None:
    with pytest.raises(ValueError, match=f"replan_distance.*got {shown}"):
        DubinsExpert(replan_distance=value)


def test_the_option_reaches_both_experts_through_load() -> None:
    from dropdagger import experts
    from dropdagger.experts.dubins_discrete import DiscreteDubinsExpert

    assert experts.load("dubins_room", env=_env(), replan_distance=5.0).replan_distance == 5.0
    envs = [tasks.load("dubins_room", "exit_discrete", task_kwargs={"random": s, "n_rays": 1})
            for s in range(20)]
    discrete = experts.load("dubins_room", env=envs[0], replan_distance=0.5)
    assert isinstance(discrete, DiscreteDubinsExpert) and discrete.continuous.replan_distance == 0.5
    calls = _counting_plans(discrete.continuous)
    returns, steps = drive(discrete, envs)
    # The discrete car cannot steer the blended steps: it drifts off and re-plans now and then.
    assert np.all(returns == 1.0) and sum(calls) < 0.1 * steps.sum()


@pytest.mark.compiled
def test_the_compiled_wall_check_answers_as_numpy(expert: DubinsExpert) -> None:
    from dropdagger.experts import dubins

    assert dubins._clearance_kernel() is not None, "the compiled check should build where the tests run"
    rng = np.random.default_rng(11)
    n = 3000
    starts = np.stack([rng.uniform(0.5, 99.5, n), rng.uniform(0.5, 99.5, n), rng.uniform(-math.pi, math.pi, n)], -1)
    segments = rng.uniform(0.0, 3.0, (n, 3))
    signs = dubins._SIGNS[rng.integers(0, 6, n)]
    lengths = segments.sum(axis=1) * expert.radius * rng.uniform(0.3, 1.2, n)
    required = rng.uniform(1.0, 1.3, n)
    compiled = expert._path_clear(starts, segments, signs, lengths, required)
    assert 0.3 < compiled.mean() < 0.9  # both answers occur
    np.testing.assert_array_equal(compiled, expert._path_clear_numpy(starts, segments, signs, lengths, required))


def test_labels_without_the_compiled_check_are_the_same(expert: DubinsExpert, monkeypatch) -> None:
    from dropdagger.experts import dubins

    rng = np.random.default_rng(12)
    poses = np.stack([rng.uniform(1.5, 98.5, 300), rng.uniform(1.5, 98.5, 300), rng.uniform(-math.pi, math.pi, 300)], -1)
    labels = expert.batch({"pose": poses})
    monkeypatch.setattr(dubins, "_clearance_kernel", lambda: None)
    np.testing.assert_array_equal(expert.batch({"pose": poses}), labels)

"""The Dubins room: exact lidar geometry, the noise model, kinematics, crash and exit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dropdagger import tasks
from dropdagger.tasks import dubins_room, room


def _env(**kwargs):
    kwargs.setdefault("random", 0)
    return tasks.load("dubins_room", "exit", task_kwargs=kwargs)


def _clean_env(**kwargs):
    return _env(sigma_1=0.0, sigma_2=0.0, **kwargs)


def _placed(pose, **kwargs):
    env = _clean_env(**kwargs)
    env.reset()
    env.physics.set_pose(*pose)
    return env


def _drive(env, omega: float = 0.0, limit: int = 1000):
    """Steps with a constant action until the episode ends; returns the steps taken."""
    steps = []
    for _ in range(limit):
        steps.append(env.step(np.array([omega])))
        if steps[-1].last():
            return steps
    raise AssertionError("episode did not end")


# --- lidar ---------------------------------------------------------------------------------
def test_rays_perpendicular_to_walls_give_exact_distances() -> None:
    env = _placed((30.0, 20.0, 0.0))  # 100 rays: ray 25 points up, 50 back, 75 down
    lidar = env.physics.lidar()
    np.testing.assert_allclose(lidar[[0, 25, 50, 75]], [70.0, 80.0, 30.0, 20.0], atol=1e-9)
    # The clean scan is what the novice sees with the noise off.
    observation = env.task.get_observation(env.physics)
    np.testing.assert_array_equal(observation["lidar"], lidar)


def test_rays_are_relative_to_the_heading_and_counter_clockwise() -> None:
    lidar = _placed((30.0, 20.0, math.pi / 2)).physics.lidar()
    np.testing.assert_allclose(lidar[[0, 25, 50, 75]], [80.0, 30.0, 20.0, 70.0], atol=1e-9)


def test_oblique_ray_distance() -> None:
    lidar = _placed((50.0, 20.0, 0.0), n_rays=8).physics.lidar()  # ray 7 at -45 degrees
    assert lidar[7] == pytest.approx(20.0 * math.sqrt(2), abs=1e-9)


def test_ray_through_the_exit_sees_nothing() -> None:
    env = _placed((50.0, 50.0, math.pi / 2))
    assert env.physics.lidar()[0] == 100.0
    short = _placed((50.0, 50.0, 0.0), lidar_range=20.0).physics.lidar()
    np.testing.assert_array_equal(short, np.full(100, 20.0))  # every wall out of range


def test_the_car_does_not_see_itself() -> None:
    lidar = _placed((50.0, 50.0, 0.3)).physics.lidar()
    assert lidar.min() >= 50.0 - 1e-9


@pytest.mark.compiled
def test_lidar_equals_space_segment_query_first() -> None:
    env = _clean_env()
    physics = env.physics
    assert room.room_kernel() is not None, "the compiled lidar should build where the tests run"
    rng = np.random.default_rng(7)
    for _ in range(50):
        physics.set_pose(*rng.uniform(1.5, 98.5, 2), rng.uniform(-math.pi, math.pi))
        x, y, heading = physics.pose()
        angles = physics.ray_angles + heading
        loop = physics.lidar_loop(x, y, x + 100.0 * np.cos(angles), y + 100.0 * np.sin(angles))
        np.testing.assert_array_equal(physics.lidar(), physics.lidar_reference())
        np.testing.assert_array_equal(loop, physics.lidar_reference())


def test_the_room_falls_back_to_python_without_the_compiled_kernel(monkeypatch) -> None:
    env = _clean_env()
    compiled_scan = env.physics.lidar()
    monkeypatch.setenv("DROPDAGGER_COMPILED", "0")
    room.room_kernel.cache_clear()
    try:
        assert room.room_kernel() is None
        python = _clean_env()
        assert python.physics._kernel is None
        np.testing.assert_array_equal(python.physics.lidar(), compiled_scan)
    finally:
        monkeypatch.delenv("DROPDAGGER_COMPILED")
        room.room_kernel.cache_clear()


@pytest.mark.compiled
def test_compiled_steps_equal_python_steps_bit_for_bit() -> None:
    """Random steering from random starts until a crash or an exit: poses, flags and scans
    of the compiled step (tasks/room.cpp) equal those of the Python step at every step."""
    from dropdagger.tasks.room import Physics

    rng = np.random.default_rng(11)
    fast, slow = Physics(), Physics()
    assert fast._kernel is not None, "the compiled room should build where the tests run"
    slow._kernel = None
    ends = {"crashed": 0, "exited": 0}
    for _ in range(60):
        pose = (*rng.uniform(20, 80, 2), rng.uniform(-np.pi, np.pi))
        for physics in (fast, slow):
            physics.set_pose(*pose)
        for _ in range(300):
            omega = rng.choice([rng.uniform(-1.5, 1.5), 0.0, 1.0, -1.0])  # straights and clipped turns too
            for physics in (fast, slow):
                physics.set_control(np.array([omega]))
                physics.step()
            np.testing.assert_array_equal(fast.get_state(), slow.get_state())
            np.testing.assert_array_equal(fast.lidar(), slow.lidar())
            if fast.crashed() or fast.exited():
                ends["crashed" if fast.crashed() else "exited"] += 1
                break
    assert ends["crashed"] > 10 and ends["exited"] > 0, ends


def _normal_cdf(z: float) -> float:
    return 0.5 * (1 + math.erf(z / math.sqrt(2)))


def test_noise_moments_before_clipping() -> None:
    random = np.random.RandomState(0)
    clean = np.full(200_000, 50.0)
    noisy = dubins_room.noisy_lidar(clean, 10.0, 0.1, np.inf, random)
    assert noisy.mean() == pytest.approx(50.0, abs=0.1)
    assert noisy.std() == pytest.approx(math.hypot(10.0, 0.1 * 50.0), rel=0.01)
    only_scale = dubins_room.noisy_lidar(clean, 0.0, 0.1, np.inf, random)
    assert only_scale.std() == pytest.approx(5.0, rel=0.01)
    only_offset = dubins_room.noisy_lidar(clean, 10.0, 0.0, np.inf, random)
    assert only_offset.std() == pytest.approx(10.0, rel=0.01)


def test_noise_is_clipped_to_the_range() -> None:
    random = np.random.RandomState(1)
    clean = np.full(200_000, 50.0)
    noisy = dubins_room.noisy_lidar(clean, 10.0, 10.0, 100.0, random)  # Table II's sigma_2
    assert noisy.min() == 0.0 and noisy.max() == 100.0
    std = math.hypot(10.0, 10.0 * 50.0)
    assert np.mean(noisy == 0.0) == pytest.approx(_normal_cdf(-50.0 / std), abs=0.005)
    assert np.mean(noisy == 100.0) == pytest.approx(_normal_cdf(-50.0 / std), abs=0.005)


def test_noise_is_fresh_per_ray_and_step_and_in_spec() -> None:
    env = _env(random=3, sigma_2=0.1)  # little clipping, so nearly every reading is distinct
    spec = env.observation_spec()["lidar"]
    first = env.reset().observation["lidar"]
    second = env.step(np.zeros(1)).observation["lidar"]
    for scan in (first, second):
        spec.validate(scan)
        assert len(np.unique(scan)) > 90
    assert not np.allclose(first, second, atol=1.0)
    saturated = _env(random=3).reset().observation["lidar"]  # Table II's sigma_2 = 10: clipped often
    spec.validate(saturated)
    assert 0.2 < np.mean((saturated == 0) | (saturated == 100)) < 0.95


def test_noise_drawn_per_scan_is_one_pair_shared_by_the_rays() -> None:
    """noise_draw="scan": x~ = z1 + (1 + z2) x with one (z1, z2) per step, so unclipped readings
    lie on one line against the clean ones; the next step draws a new pair."""
    clean_env, noisy_env = _env(random=4, sigma_1=0.0, sigma_2=0.0), _env(random=4, sigma_2=0.05,
                                                                          noise_draw="scan")
    lines = []
    for t in range(3):
        step = (lambda e: e.reset()) if t == 0 else (lambda e: e.step(np.zeros(1)))
        clean, noisy = step(clean_env).observation["lidar"], step(noisy_env).observation["lidar"]
        inside = (noisy > 0) & (noisy < 100)
        assert inside.sum() > 50
        slope, intercept = np.polyfit(clean[inside], noisy[inside], 1)
        np.testing.assert_allclose(noisy[inside], intercept + slope * clean[inside], atol=1e-9)
        lines.append((slope, intercept))
    assert len({round(s, 9) for s, _ in lines}) == 3


# --- kinematics and time -------------------------------------------------------------------
@pytest.mark.parametrize("omega", [0.7, -1.0, 1e-9, 0.0])
def test_a_step_ends_on_the_exact_arc(omega: float) -> None:
    x, y, heading = 40.0, 30.0, 0.4
    physics = _placed((x, y, heading)).physics
    physics.set_control(np.array([omega]))
    for k in range(1, 6):
        physics.step()
        turn = omega * 0.1 * k
        if omega == 0.0:
            expected = (x + k * math.cos(heading), y + k * math.sin(heading))
        else:
            r = 10.0 / omega
            expected = (
                x + r * (math.sin(heading + turn) - math.sin(heading)),
                y - r * (math.cos(heading + turn) - math.cos(heading)),
            )
        np.testing.assert_allclose(physics.pose()[:2], expected, atol=1e-9)
        assert physics.pose()[2] == pytest.approx(dubins_room.wrap_angle(heading + turn), abs=1e-12)
        body = physics._body
        np.testing.assert_allclose([*body.position, body.angle], physics.pose(), atol=1e-12)


def test_time_is_a_step_count_and_the_limit_exact() -> None:
    # 1.1 / 0.1 = 11.000000000000002: dm_control's own test would run a 12th step.
    env = _placed((50.0, 50.0, 0.0), time_limit=1.1)
    steps = _drive(env, omega=1.0)  # circling in the middle: neither crash nor exit
    assert len(steps) == 11 and steps[-1].discount == 1.0 and steps[-1].reward == 0.0
    assert env.physics.time() == 11 * 0.1


def test_time_limit_must_be_whole_steps() -> None:
    with pytest.raises(ValueError, match="time_limit.*1.05"):
        _env(time_limit=1.05)


def test_state_round_trip() -> None:
    env = _env(random=2)
    env.reset()
    env.step(np.array([0.3]))
    state = env.physics.get_state()
    after = [env.step(np.array([0.5])).observation["pose"] for _ in range(3)]
    env.physics.set_state(state)
    again = [env.step(np.array([0.5])).observation["pose"] for _ in range(3)]
    np.testing.assert_array_equal(after, again)


# --- crash and exit ------------------------------------------------------------------------
def test_driving_into_a_wall_crashes() -> None:
    env = _placed((50.5, 50.0, 0.0))
    steps = _drive(env)
    assert len(steps) == 49  # centre at 99.5: the disc overlaps the wall at x = 100
    assert steps[-1].reward == -1.0 and steps[-1].discount == 0.0
    assert all(s.reward == 0.0 for s in steps[:-1])
    assert env.physics.crashed() and not env.physics.exited()


def test_touching_is_not_overlapping() -> None:
    env = _placed((50.0, 50.0, 0.0))  # centre ends exactly 1 m (one radius) from the wall
    assert len(_drive(env)) == 50


def test_driving_out_of_the_exit_wins() -> None:
    env = _placed((50.0, 99.5, math.pi / 2))
    step = env.step(np.zeros(1))
    assert step.last() and step.reward == 1.0 and step.discount == 0.0
    assert env.physics.exited() and not env.physics.crashed()
    assert step.observation["pose"][1] == pytest.approx(100.5)


def test_grazing_the_gap_edge_is_a_crash() -> None:
    env = _placed((40.5, 99.5, math.pi / 2))  # through the gap, but 0.5 m from its edge
    step = env.step(np.zeros(1))
    assert step.reward == -1.0 and step.discount == 0.0 and not env.physics.exited()


def test_a_touch_in_mid_step_counts() -> None:
    # A straight step passing the gap's corner (40, 100) at 0.95 m, both ends 1.07 m away:
    # only the swept test sees it, an overlap test of the end pose does not.
    direction = np.array([-1.0, 1.0]) / math.sqrt(2)
    middle = np.array([40.0, 100.0]) + 0.95 * np.array([1.0, 1.0]) / math.sqrt(2)
    start = middle - 0.5 * direction
    env = _placed((*start, 3 * math.pi / 4))
    env.step(np.zeros(1))
    assert env.physics.crashed()
    assert env.physics._space.shape_query(env.physics._car) == []


def test_a_touch_in_mid_arc_counts() -> None:
    # Turning right from heading just left of north, 1.01 m from the left wall: both ends of
    # the step are 1.01 m away, the middle of the arc 10 (1 - cos 0.05) = 1.25 cm closer.
    env = _placed((1.01, 50.0, math.pi / 2 + 0.05))
    step = env.step(np.array([-1.0]))
    assert step.observation["pose"][0] == pytest.approx(1.01, abs=1e-9)
    assert step.reward == -1.0 and step.last()
    assert env.physics._space.shape_query(env.physics._car) == []


# --- episodes, seeding, validation ----------------------------------------------------------
def test_start_poses_fill_the_inner_square() -> None:
    env = _env(random=0)
    poses = np.array([env.reset().observation["pose"] for _ in range(300)])
    assert poses[:, :2].min() >= 20.0 and poses[:, :2].max() <= 80.0
    assert poses[:, :2].min() < 22.0 and poses[:, :2].max() > 78.0
    assert poses[:, 2].min() >= -math.pi and poses[:, 2].max() < math.pi
    assert poses[:, 2].min() < -3.0 and poses[:, 2].max() > 3.0


def test_same_seed_same_episode_bit_for_bit() -> None:
    def run(seed: int) -> list:
        env = _env(random=seed)
        out = [env.reset().observation]
        rng = np.random.default_rng(0)
        for _ in range(30):
            out.append(env.step(rng.uniform(-1, 1, 1)).observation)
        return out

    a, b, c = run(7), run(7), run(8)
    for x, y in zip(a, b):
        for key in x:
            np.testing.assert_array_equal(x[key], y[key])
    assert not np.array_equal(a[0]["pose"], c[0]["pose"])


def test_specs_and_views() -> None:
    env = _env()
    observation_spec, action_spec = env.observation_spec(), env.action_spec()
    assert list(observation_spec) == ["lidar", "pose"]
    lidar_spec = observation_spec["lidar"]
    assert lidar_spec.shape == (100,) and lidar_spec.dtype == np.float64
    np.testing.assert_array_equal(lidar_spec.minimum, np.zeros(100))
    np.testing.assert_array_equal(lidar_spec.maximum, np.full(100, 100.0))
    assert action_spec.shape == (1,) and action_spec.dtype == np.float64
    np.testing.assert_array_equal([action_spec.minimum, action_spec.maximum], [[-1.0], [1.0]])
    assert env.task.expert_keys == ("pose",) and env.task.novice_keys == ("lidar",)
    observation = env.reset().observation
    for key, spec in observation_spec.items():
        spec.validate(observation[key])


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(2), "shape"),
        (np.array(1.0), "shape"),
        (np.array([np.nan]), "finite"),
        (np.array(["left"]), "dtype"),
    ],
)
def test_malformed_actions_raise(action, match: str) -> None:
    env = _env()
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_out_of_range_actions_are_clipped() -> None:
    a, b = _placed((50.0, 50.0, 0.0)), _placed((50.0, 50.0, 0.0))
    np.testing.assert_array_equal(
        a.step(np.array([5.0])).observation["pose"], b.step(np.array([1.0])).observation["pose"]
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sigma_1": -1.0}, "sigma_1.*-1.0"),
        ({"sigma_2": float("nan")}, "sigma_2"),
        ({"noise_draw": "beam"}, "noise_draw.*beam"),
        ({"exit_width": 150.0}, "exit_width.*150.0"),
        ({"exit_width": 1.5}, "exit_width.*1.5"),
        ({"exit_width": 0.0}, "exit_width"),
        ({"n_rays": 0}, "n_rays.*0"),
        ({"n_rays": 2.5}, "n_rays.*2.5"),
        ({"lidar_range": 0.0}, "lidar_range"),
        ({"speed": -10.0}, "speed.*-10.0"),
        ({"car_radius": 25.0}, "car_radius.*25.0"),
        ({"time_limit": 0.0}, "time_limit"),
    ],
)
def test_invalid_parameters_name_the_value(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _env(**kwargs)


# --- rendering -------------------------------------------------------------------------------
def test_render_takes_dm_controls_signature() -> None:
    """Generic dm_control render code (keyword arguments, the pixels wrapper) works on the room."""
    from dm_control.suite.wrappers import pixels

    env = tasks.load("dubins_room", "exit", task_kwargs={"random": 0})
    env.reset()
    image = env.physics.render(height=48, width=64, camera_id="top", overlays=(), depth=False,
                               segmentation=False, scene_option=None, render_flag_overrides={})
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    for bad in ({"depth": True}, {"segmentation": True}, {"overlays": ("text",)}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            env.physics.render(**bad)
    wrapped = pixels.Wrapper(env, pixels_only=False, render_kwargs={"height": 32, "width": 32, "camera_id": 0})
    assert wrapped.reset().observation["pixels"].shape == (32, 32, 3)


def test_render_draws_the_room() -> None:
    env = _env()
    env.reset()
    frame = env.physics.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 4  # background, walls, rays, car
    assert env.physics.render(height=100, width=100, camera_id=0).shape == (100, 100, 3)
    with pytest.raises(ValueError, match="camera_id"):
        env.physics.render(camera_id=1)
    for height, width in ((0, 5), (2.5, 4)):
        with pytest.raises(ValueError, match="integers >= 1"):
            env.physics.render(height=height, width=width)


# --- the discrete variant --------------------------------------------------------------------
def test_discrete_levels_drive_the_same_physics() -> None:
    discrete = tasks.load("dubins_room", "exit_discrete", task_kwargs={"random": 3, "levels": 5, "sigma_1": 0.0})
    continuous = tasks.load("dubins_room", "exit", task_kwargs={"random": 3, "sigma_1": 0.0})
    a, b = discrete.reset(), continuous.reset()
    np.testing.assert_array_equal(discrete.task.action_values, [-1.0, -0.5, 0.0, 0.5, 1.0])
    for index in [4, 4, 0, 2, 3, 1]:
        a, b = discrete.step(index), continuous.step(np.array([discrete.task.action_values[index]]))
        np.testing.assert_array_equal(a.observation["pose"], b.observation["pose"])


def test_discrete_levels_scale_with_the_turn_rate_before_any_reset() -> None:
    """Experts and rules read the levels from fresh environments, before their first reset."""
    from dropdagger import experts

    env = tasks.load("dubins_room", "exit_discrete", task_kwargs={"random": 0, "max_angular_velocity": 0.5})
    np.testing.assert_array_equal(env.task.action_values, [-0.5, 0.0, 0.5])
    expert = experts.load("dubins_room", env=env)
    step, exits = env.reset(), 0
    for _ in range(400):
        step = env.step(expert(step.observation))
        if step.last():
            exits += step.reward > 0
            break
    assert exits == 1


@pytest.mark.parametrize("action, match", [(3, r"\[0, 3\)"), (-1, r"\[0, 3\)"), (1.5, "integer"),
                                           (np.array([1]), "shape"), (float("nan"), "finite")])
def test_discrete_bad_actions_are_refused(action, match: str) -> None:
    env = tasks.load("dubins_room", "exit_discrete", task_kwargs={"random": 0})
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_discrete_levels_must_be_two_or_more() -> None:
    with pytest.raises(ValueError, match="levels"):
        tasks.load("dubins_room", "exit_discrete", task_kwargs={"levels": 1})


def test_skipping_the_sweep_far_from_walls_changes_no_step() -> None:
    """Steps that start farther from every wall than they can move are not swept; every
    crash verdict is the full sweep's."""
    from dropdagger.tasks.room import Physics

    rng = np.random.default_rng(0)
    fast, full = Physics(), Physics()
    full._kernel = None  # the Python step, made to sweep always; `fast` runs the compiled one
    full._wall_distance = lambda x, y: 0.0
    for _ in range(3000):
        pose = (*rng.uniform(-1, 101, 2), rng.uniform(-np.pi, np.pi))
        omega = rng.uniform(-1, 1)
        for physics in (fast, full):
            physics.set_pose(*pose)
            physics.set_control(np.array([omega]))
            physics.step()
        assert fast.crashed() == full.crashed()
        np.testing.assert_array_equal(fast.pose(), full.pose())


@pytest.mark.parametrize("draw", ["ray", "scan"])
@pytest.mark.parametrize("sigmas", [(10.0, 1.0), (10.0, 10.0), (0.0, 0.5), (3.0, 0.0), (0.0, 0.0)])
def test_the_compiled_noisy_scan_equals_noise_on_the_clean_scan(sigmas, draw: str) -> None:
    """Physics.noisy_lidar (scan and noise in one compiled call) draws the same numbers and
    gives the same ranges, bit for bit, as noisy_lidar applied to the clean scan."""
    physics = _clean_env().physics
    rng = np.random.default_rng(5)
    ours, theirs = np.random.RandomState(3), np.random.RandomState(3)
    for _ in range(200):
        physics.set_pose(*rng.uniform(1.5, 98.5, 2), rng.uniform(-math.pi, math.pi))
        expected = dubins_room.noisy_lidar(physics.lidar(), *sigmas, 100.0, theirs, draw)
        np.testing.assert_array_equal(physics.noisy_lidar(*sigmas, ours, draw), expected)
    assert ours.standard_normal() == theirs.standard_normal()  # the streams stayed in step

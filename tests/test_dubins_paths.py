"""Dubins path geometry: known cases, symmetry, the textbook table, and exact end poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dropdagger.experts import dubins_paths as dp

R = 10.0
_MIRROR = str.maketrans("LR", "RL")


def _random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-40, 40, (n, 2)), rng.uniform(-math.pi, math.pi, n)])


def _angle_gap(a: float, b: float) -> float:
    return abs(float(dp.wrap_angle(a - b)))


def test_goal_straight_ahead_is_one_straight() -> None:
    best = dp.shortest_path((0.0, 0.0, 0.3), (50 * math.cos(0.3), 50 * math.sin(0.3), 0.3), R)
    assert best.length == pytest.approx(50.0)
    assert best.segments[0] == pytest.approx(0.0, abs=1e-9)
    assert best.segments[2] == pytest.approx(0.0, abs=1e-9)
    assert best.segment_lengths[1] == pytest.approx(50.0)


@pytest.mark.parametrize("goal, turn", [((R, R, math.pi / 2), "L"), ((R, -R, -math.pi / 2), "R")])
def test_quarter_circle_is_one_turn(goal: tuple, turn: str) -> None:
    best = dp.shortest_path((0.0, 0.0, 0.0), goal, R)
    assert best.length == pytest.approx(R * math.pi / 2)
    moving = [c for c, v in zip(best.word, best.segments) if v > 1e-9]
    assert moving == [turn]


def test_turning_round_on_the_spot_needs_a_loop() -> None:
    # Same position, opposite heading: the shortest is CCC of length 7/3 pi r (LaValle 15.3).
    best = dp.shortest_path((0.0, 0.0, 0.0), (0.0, 0.0, math.pi), R)
    assert best.word in ("LRL", "RLR")
    assert best.length == pytest.approx(R * 7 * math.pi / 3)


def test_mirrored_poses_give_mirrored_words() -> None:
    mirror = np.array([1.0, -1.0, -1.0])
    for start, goal in zip(_random_poses(200, 0), _random_poses(200, 1)):
        for word in dp.WORDS:
            a = dp.path(word, start, goal, R)
            b = dp.path(word.translate(_MIRROR), start * mirror, goal * mirror, R)
            assert (a is None) == (b is None)
            if a is not None:
                assert a.length == pytest.approx(b.length, abs=1e-9)


def _textbook_csc(word: str, start: np.ndarray, goal: np.ndarray) -> tuple | None:
    """Normalised (t, p, q) from the closed-form table (Shkel & Lumelsky 2001)."""
    dx, dy = (goal[:2] - start[:2]) / R
    d, phi = math.hypot(dx, dy), math.atan2(dy, dx)
    a, b = (start[2] - phi) % (2 * math.pi), (goal[2] - phi) % (2 * math.pi)
    sa, sb, ca, cb, cab = math.sin(a), math.sin(b), math.cos(a), math.cos(b), math.cos(a - b)
    m = lambda v: v % (2 * math.pi)  # noqa: E731
    if word == "LSL":
        p2, tmp = 2 + d * d - 2 * cab + 2 * d * (sa - sb), math.atan2(cb - ca, d + sa - sb)
        return m(-a + tmp), math.sqrt(p2), m(b - tmp)
    if word == "RSR":
        p2, tmp = 2 + d * d - 2 * cab + 2 * d * (sb - sa), math.atan2(ca - cb, d - sa + sb)
        return m(a - tmp), math.sqrt(p2), m(-b + tmp)
    if word == "LSR":
        p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2, p)
        return m(-a + tmp), p, m(-b + tmp)
    p2 = d * d - 2 + 2 * cab - 2 * d * (sa + sb)  # RSL
    if p2 < 0:
        return None
    p = math.sqrt(p2)
    tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2, p)
    return m(a - tmp), p, m(b - tmp)


@pytest.mark.parametrize("word", ["LSL", "RSR", "LSR", "RSL"])
def test_csc_words_agree_with_the_textbook_table(word: str) -> None:
    for start, goal in zip(_random_poses(300, 2), _random_poses(300, 3)):
        ours, table = dp.path(word, start, goal, R), _textbook_csc(word, start, goal)
        assert (ours is None) == (table is None)
        if ours is not None:
            assert ours.segments[1] == pytest.approx(table[1], abs=1e-9)
            assert _angle_gap(ours.segments[0], table[0]) < 1e-9
            assert _angle_gap(ours.segments[2], table[2]) < 1e-9


def test_every_feasible_word_ends_on_the_goal() -> None:
    counts = dict.fromkeys(dp.WORDS, 0)
    for start, goal in zip(_random_poses(500, 4), _random_poses(500, 5)):
        goal[:2] = start[:2] + (goal[:2] - start[:2]) * 0.6  # near enough for CCC words too
        for p in dp.all_paths(start, goal, R):
            end = p.end_pose()
            np.testing.assert_allclose(end[:2], goal[:2], atol=1e-6)
            assert _angle_gap(end[2], goal[2]) < 1e-6
            counts[p.word] += 1
    assert min(counts.values()) > 50, counts


def test_shortest_is_shortest_and_bounded_by_the_distance() -> None:
    for start, goal in zip(_random_poses(200, 6), _random_poses(200, 7)):
        paths = dp.all_paths(start, goal, R)
        lengths = [p.length for p in paths]
        assert lengths == sorted(lengths)
        assert dp.shortest_path(start, goal, R) == paths[0]
        assert paths[0].length >= math.dist(start[:2], goal[:2]) - 1e-9


def test_ccc_words_need_close_circles() -> None:
    far = (200.0, 0.0, 0.0)
    assert dp.path("RLR", (0.0, 0.0, 0.0), far, R) is None
    assert dp.path("LRL", (0.0, 0.0, 0.0), far, R) is None
    assert len(dp.all_paths((0.0, 0.0, 0.0), far, R)) == 4


def test_sampling_walks_the_path() -> None:
    p = dp.path("LSR", (0.0, 0.0, 0.0), (30.0, 40.0, -1.0), R)
    samples = p.sample(0.5)
    np.testing.assert_allclose(samples[0], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(samples[-1], p.end_pose())
    steps = np.linalg.norm(np.diff(samples[:, :2], axis=0), axis=1)
    assert steps.max() <= 0.5 + 1e-12 and len(samples) == math.ceil(p.length / 0.5) + 1
    np.testing.assert_allclose(p.pose_at(np.array([3.0])), [p.pose_at(3.0)])
    np.testing.assert_allclose(p.pose_at(-1.0), p.pose_at(0.0))  # clipped to the path


def test_length_to_level() -> None:
    signs, straight = dp.word_signs("LSL"), np.array([0.0, 3.0, 0.0])
    north = np.array([5.0, 0.0, math.pi / 2])
    assert dp.length_to_level(signs, straight, north, R, 12.0) == pytest.approx(12.0)
    assert dp.length_to_level(signs, straight, north, R, 31.0) == np.inf
    assert dp.length_to_level(signs, straight, north + [0, 40, 0], R, 31.0) == 0.0
    quarter = np.array([math.pi / 2, 0.0, 0.0])
    east = np.array([0.0, 0.0, 0.0])
    # A left quarter circle from heading east rises 10 (1 - cos phi) after phi radians.
    assert dp.length_to_level(signs, quarter, east, R, 5.0) == pytest.approx(R * math.pi / 3)
    assert dp.length_to_level(signs, quarter, east, R, 10.0) == pytest.approx(R * math.pi / 2)


def test_turn_over() -> None:
    signs, segments = dp.word_signs("LSR"), np.array([0.05, 2.0, 1.0])
    assert dp.turn_over(signs, segments, R, 0.3) == pytest.approx(0.03)
    assert dp.turn_over(signs, segments, R, 1.0) == pytest.approx(0.05)
    assert dp.turn_over(signs, segments, R, 21.0) == pytest.approx(0.05 - 0.05)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: dp.path("LLL", (0, 0, 0), (1, 1, 1), R), "LLL"),
        (lambda: dp.path("LSL", (0, 0, 0), (1, 1, 1), 0.0), "radius"),
        (lambda: dp.path("LSL", (0, 0), (1, 1, 1), R), "start"),
        (lambda: dp.path("LSL", (0, 0, 0), (1, np.nan, 1), R), "goal"),
        (lambda: dp.path("LSL", (0, 0, 0), (9, 0, 0), R).sample(0.0), "step"),
    ],
)
def test_bad_input_raises(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


def test_all_word_segments_equal_each_words_own_bit_for_bit() -> None:
    """The expert's one-pass form of the six words gives word_segments' numbers exactly,
    degenerate cases (start = goal, axis-aligned headings) included."""
    rng = np.random.default_rng(4)
    starts = np.stack([rng.uniform(-5, 105, 40), rng.uniform(-5, 105, 40), rng.uniform(-np.pi, np.pi, 40)], -1)
    starts[:8, 2] = [0.0, np.pi / 2, -np.pi / 2, np.pi / 4, 0.0, np.pi / 2, -np.pi, 1.0]
    goals = np.stack([rng.uniform(0, 100, 9), rng.uniform(0, 130, 9), rng.choice([np.pi / 2, 0.0, -1.0], 9)], -1)
    goals[:3] = starts[:3]
    segments, exists = dp.all_word_segments(starts[:, None, :], goals[None], R)
    assert segments.shape == (40, 9, 6, 3) and exists.shape == (40, 9, 6)
    for w, word in enumerate(dp.WORDS):
        one, one_exists = dp.word_segments(word, starts[:, None, :], goals[None], R)
        np.testing.assert_array_equal(segments[:, :, w], one)
        np.testing.assert_array_equal(exists[:, :, w], one_exists)

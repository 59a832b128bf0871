"""Dubins paths: shortest curvature-bounded paths between two poses (numpy only).

A pose is ``(x, y, heading)``. A Dubins path is three segments, each a left turn (L), a
straight (S) or a right turn (R) at a fixed turning radius; the optimal path between any two
poses is one of the six words LSL, RSR, LSR, RSL, RLR, LRL (Dubins 1957; Shkel & Lumelsky
2001). Segments are kept in the standard normalised form: a turn by its angle in radians, a
straight by its length divided by the radius, so a path's length is ``radius * sum(segments)``.

The construction here is geometric rather than the closed-form table: each word is the pair
of turning circles at the start and the goal (centres one radius to the car's left for L, to
its right for R) joined by a common tangent (CSC) or by a third circle tangent to both (CCC);
the tests check it against the table. The vectorised core (`word_segments`, `poses_along`,
`turn_over`, `length_to_level`) takes batches of poses, because the Dubins expert labels
every visited state at once; `path`, `all_paths` and `shortest_path` wrap it for one pose.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from dropdagger.tasks.room import wrap_angle  # noqa: F401  (re-exported: paths and the task wrap angles alike)

WORDS: tuple[str, ...] = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
_TURN_SIGN = {"L": 1.0, "S": 0.0, "R": -1.0}
TWO_PI = 2.0 * np.pi
# Turn angles this close to a full circle are a rounding error of a zero turn, not a loop.
_ANGLE_SNAP = 1e-9


def word_signs(word: str) -> np.ndarray:
    """Curvature sign of each segment of `word`: +1 for L, 0 for S, -1 for R."""
    if word not in WORDS:
        raise ValueError(f"unknown Dubins word {word!r}; valid words: {WORDS}")
    return np.array([_TURN_SIGN[c] for c in word])


def _mod2pi(angle: np.ndarray) -> np.ndarray:
    """Angle in [0, 2pi), with a hair below 2pi read as 0 (a rounding error, not a loop)."""
    out = np.mod(angle, TWO_PI)
    return np.where(out > TWO_PI - _ANGLE_SNAP, 0.0, out)


def _centres(poses: np.ndarray, radius: float, sign: float | np.ndarray) -> np.ndarray:
    """Centres of the turning circles (sign +1: left, -1: right; or an array of signs that
    broadcasts with the poses' batch shape) of poses (..., 3)."""
    heading = poses[..., 2]
    return np.stack(
        [
            poses[..., 0] - sign * radius * np.sin(heading),
            poses[..., 1] + sign * radius * np.cos(heading),
        ],
        axis=-1,
    )


def _csc(
    starts: np.ndarray, goals: np.ndarray, radius: float, s1: float | np.ndarray, s2: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Turn-straight-turn: the tangent from the start circle to the goal circle.

    With the straight's direction u and its left normal u_perp, the centres satisfy
    c2 - c1 = l u + radius (s2 - s1) u_perp, which gives the straight's length l and heading.
    The signs may be arrays over a words axis (`all_word_segments`).
    """
    c1, c2 = _centres(starts, radius, s1), _centres(goals, radius, s2)
    v = c2 - c1
    dist = np.hypot(v[..., 0], v[..., 1])
    offset = radius * (np.asarray(s2) - s1)  # 0 for the outer tangent (LSL, RSR), +-2r for the inner one
    feasible = dist >= np.abs(offset)
    straight = np.sqrt(np.maximum(dist**2 - offset**2, 0.0))
    heading = np.arctan2(v[..., 1], v[..., 0]) - np.arctan2(offset, straight)
    # Same circle: a pure turn, the straight (of length 0) starts right away.
    heading = np.where((np.asarray(s1) == s2) & (dist < 1e-12 * radius), starts[..., 2], heading)
    t = _mod2pi(s1 * (heading - starts[..., 2]))
    q = _mod2pi(s2 * (goals[..., 2] - heading))
    return np.stack([t, straight / radius, q], axis=-1), feasible


def _ccc(
    starts: np.ndarray, goals: np.ndarray, radius: float, s: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Turn-turn-turn: a middle circle of opposite sense tangent to both end circles.

    The middle centre is 2r from both end centres; of its two places (either side of the line
    between them) the one giving the shorter path is kept. `s` may be an array over a words axis.
    """
    c1, c2 = _centres(starts, radius, s), _centres(goals, radius, s)
    v = c2 - c1
    dist = np.hypot(v[..., 0], v[..., 1])
    feasible = dist <= 4.0 * radius
    base = np.arctan2(v[..., 1], v[..., 0])
    spread = np.arccos(np.clip(dist / (4.0 * radius), -1.0, 1.0))
    best, best_len = None, None
    for side in (1.0, -1.0):
        angle = base + side * spread
        c3 = c1 + 2.0 * radius * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        # Headings at the two switching points (midpoints of the centre pairs), on the end circles.
        n1, n2 = (c3 - c1) / 2.0, (c3 - c2) / 2.0
        psi1 = np.arctan2(n1[..., 1], n1[..., 0]) + s * np.pi / 2
        psi2 = np.arctan2(n2[..., 1], n2[..., 0]) + s * np.pi / 2
        segs = np.stack(
            [
                _mod2pi(s * (psi1 - starts[..., 2])),
                _mod2pi(-s * (psi2 - psi1)),
                _mod2pi(s * (goals[..., 2] - psi2)),
            ],
            axis=-1,
        )
        length = segs.sum(axis=-1)
        if best is None:
            best, best_len = segs, length
        else:
            shorter = length < best_len
            best = np.where(shorter[..., None], segs, best)
            best_len = np.where(shorter, length, best_len)
    return best, feasible


def word_segments(
    word: str, starts: np.ndarray, goals: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised segments (..., 3) of `word` from `starts` to `goals`, and which exist (...,).

    `starts` and `goals` are pose arrays (..., 3) that broadcast together. Segments of an
    infeasible word are finite but meaningless.
    """
    signs = word_signs(word)
    starts = np.asarray(starts, dtype=np.float64)
    goals = np.asarray(goals, dtype=np.float64)
    starts, goals = np.broadcast_arrays(starts, goals)
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius!r}")
    if word[1] == "S":
        return _csc(starts, goals, radius, signs[0], signs[2])
    return _ccc(starts, goals, radius, signs[0])


_CSC_SIGNS = np.array([[_TURN_SIGN[w[0]], _TURN_SIGN[w[2]]] for w in WORDS if w[1] == "S"])  # (4, 2)
_CCC_SIGNS = np.array([_TURN_SIGN[w[0]] for w in WORDS if w[1] != "S"])  # (2,)


def all_word_segments(starts: np.ndarray, goals: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """`word_segments` of every word at once: segments (..., 6, 3) and existence (..., 6), words
    in `WORDS` order; one pass of numpy calls for the CSC words and one for the CCC words
    (a batch of the expert's is small, so the calls, not the arithmetic, are its cost)."""
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius!r}")
    starts, goals = np.broadcast_arrays(np.asarray(starts, dtype=np.float64), np.asarray(goals, dtype=np.float64))
    starts, goals = starts[..., None, :], goals[..., None, :]  # a words axis
    csc, csc_exists = _csc(starts, goals, radius, _CSC_SIGNS[:, 0], _CSC_SIGNS[:, 1])
    ccc, ccc_exists = _ccc(starts, goals, radius, _CCC_SIGNS)
    return np.concatenate([csc, ccc], axis=-2), np.concatenate([csc_exists, ccc_exists], axis=-1)


def poses_along(
    signs: np.ndarray,
    segments: np.ndarray,
    starts: np.ndarray,
    radius: float,
    s: np.ndarray,
) -> np.ndarray:
    """Poses at arc lengths `s` along paths; exact (closed-form arcs), vectorised.

    `signs` (..., 3) are the segments' curvature signs, `segments` (..., 3) their normalised
    lengths, `starts` (..., 3) the start poses; `s` (..., S) arc lengths in metres (clipped to
    [0, length]). Returns (..., S, 3) with headings wrapped to [-pi, pi).
    """
    signs, segments, starts = np.broadcast_arrays(
        np.asarray(signs, float), np.asarray(segments, float), np.asarray(starts, float)
    )
    s = np.asarray(s, dtype=np.float64)
    lengths = segments * radius
    ends = np.cumsum(lengths, axis=-1)
    begins = ends - lengths
    # The pose where each segment begins (..., 3 segments, 3), then one arc per sample from
    # the start of the segment it falls in.
    firsts = [starts]
    for j in range(2):
        dx, dy, dtheta = _advance(firsts[-1][..., 2], signs[..., j], lengths[..., j], radius)
        firsts.append(np.stack([firsts[-1][..., 0] + dx, firsts[-1][..., 1] + dy, firsts[-1][..., 2] + dtheta], -1))
    firsts = np.stack(firsts, axis=-2)
    s = np.clip(s, 0.0, ends[..., 2:3])
    index = (s >= begins[..., 1:2]).astype(np.intp) + (s >= begins[..., 2:3])
    pick = lambda a: np.take_along_axis(a, index, axis=-1)  # noqa: E731  (..., S) of a (..., 3)
    origin = [pick(firsts[..., k]) for k in range(3)]
    dx, dy, dtheta = _advance(origin[2], pick(signs), s - pick(begins), radius)
    return np.stack([origin[0] + dx, origin[1] + dy, wrap_angle(origin[2] + dtheta)], axis=-1)


def _advance(
    heading: np.ndarray, sign: np.ndarray, u: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Displacement (dx, dy) and heading change after `u` metres of a segment of curvature
    sign/radius from `heading`: the arc's chord, u * sin(a/2) / (a/2) long, at the mean heading."""
    dtheta = sign * u / radius
    chord = u * np.sinc(dtheta / TWO_PI)
    mid = heading + dtheta / 2.0
    return chord * np.cos(mid), chord * np.sin(mid), dtheta


def turn_over(
    signs: np.ndarray, segments: np.ndarray, radius: float, distance: float
) -> np.ndarray:
    """Signed heading change over the first `distance` metres of paths (...,)."""
    lengths = np.asarray(segments) * radius
    begins = np.cumsum(lengths, axis=-1) - lengths
    covered = np.clip(distance - begins, 0.0, lengths)
    return np.sum(np.asarray(signs) * covered, axis=-1) / radius


def length_to_level(
    signs: np.ndarray, segments: np.ndarray, starts: np.ndarray, radius: float, level: float
) -> np.ndarray:
    """Arc length (...,) at which paths from starts below `level` first reach y = level.

    0 where the start is already above it; inf where the path never reaches it. Closed form
    per segment: a straight's y is linear in s; an arc's y is a shifted cosine of its angle.
    """
    signs, segments, starts = np.broadcast_arrays(
        np.asarray(signs, float), np.asarray(segments, float), np.asarray(starts, float)
    )
    out = np.where(starts[..., 1] >= level, 0.0, np.inf)
    y, heading = starts[..., 1], starts[..., 2]
    begin = np.zeros(out.shape)
    for j in range(3):
        sign, seg = signs[..., j], segments[..., j]
        length = seg * radius
        rise = level - y
        sine = np.sin(heading)
        with np.errstate(divide="ignore", invalid="ignore"):
            along = np.where(sine > 0, rise / sine, np.inf)
        # Arc: y(phi) = y + sign r (cos h - cos(h + sign phi)); solve for the first phi >= 0.
        target = np.cos(heading) - sign * rise / radius
        root = np.arccos(np.clip(target, -1.0, 1.0))
        phi = np.minimum(
            np.mod(sign * (root - heading), TWO_PI), np.mod(sign * (-root - heading), TWO_PI)
        )
        arc = np.where(np.abs(target) <= 1.0, radius * phi, np.inf)
        u = np.where(sign == 0, along, arc)
        hit = np.isinf(out) & (u <= length)
        out = np.where(hit, begin + u, out)
        _, dy, dtheta = _advance(heading, sign, length, radius)
        y, heading = y + dy, heading + dtheta
        begin = begin + length
    return out


@dataclasses.dataclass(frozen=True)
class DubinsPath:
    """One Dubins path: `word`, normalised `segments`, turning `radius`, `start` pose."""

    word: str
    segments: tuple[float, float, float]
    radius: float
    start: tuple[float, float, float]

    def __post_init__(self) -> None:
        word_signs(self.word)
        if len(self.segments) != 3 or min(self.segments) < 0:
            raise ValueError(f"segments must be 3 numbers >= 0, got {self.segments!r}")

    @property
    def length(self) -> float:
        """Total length in metres."""
        return self.radius * float(sum(self.segments))

    @property
    def segment_lengths(self) -> tuple[float, float, float]:
        """Length of each segment in metres."""
        return tuple(self.radius * v for v in self.segments)

    def pose_at(self, s: float | np.ndarray) -> np.ndarray:
        """Pose (3,) at arc length `s` (or (N, 3) for an array of N arc lengths)."""
        s_arr = np.asarray(s, dtype=np.float64)
        poses = poses_along(
            word_signs(self.word), np.array(self.segments), np.array(self.start),
            self.radius, s_arr.reshape(-1),
        )
        return poses[0] if s_arr.ndim == 0 else poses

    def sample(self, step: float) -> np.ndarray:
        """Poses (N, 3) every `step` metres from the start, ending exactly at the end pose."""
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step!r}")
        s = np.append(np.arange(0.0, self.length, step), self.length)
        return self.pose_at(s)

    def end_pose(self) -> np.ndarray:
        """The pose at the end of the path (the goal, up to rounding)."""
        return self.pose_at(self.length)


def _pose(value: Sequence[float], name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be a finite pose (x, y, heading), got {value!r}")
    return array


def path(
    word: str, start: Sequence[float], goal: Sequence[float], radius: float
) -> DubinsPath | None:
    """The `word` path from `start` to `goal`, or None where that word does not exist."""
    start_arr, goal_arr = _pose(start, "start"), _pose(goal, "goal")
    segments, feasible = word_segments(word, start_arr, goal_arr, radius)
    if not feasible:
        return None
    return DubinsPath(
        word, tuple(float(v) for v in segments), float(radius),
        tuple(float(v) for v in start_arr),
    )


def all_paths(
    start: Sequence[float], goal: Sequence[float], radius: float
) -> list[DubinsPath]:
    """Every feasible word's path from `start` to `goal`, shortest first."""
    found = (path(word, start, goal, radius) for word in WORDS)
    return sorted((p for p in found if p is not None), key=lambda p: p.length)


def shortest_path(
    start: Sequence[float], goal: Sequence[float], radius: float
) -> DubinsPath:
    """The shortest Dubins path (some CSC word always exists, so there always is one)."""
    return all_paths(start, goal, radius)[0]


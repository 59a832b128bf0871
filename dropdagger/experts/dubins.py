"""The Dubins room expert: re-plan a Dubins path out of the exit at every step, follow it.

From the exact pose it plans the six Dubins words to each of a few goal poses beyond the exit
line, spread across the gap, pointing out of the room (heading +pi/2), and keeps the best
candidate whose samples keep the car's disc `clearance` metres clear of every wall until one
step after its centre crosses the exit line (where none does, the best candidate). A
candidate's score is its length up to the exit line, where the episode ends, plus a small
`post_exit_weight` times its length beyond.

Where no path to the exit is clear (near a wall, where a novice leads), it detours: whole
Dubins paths to waypoints in the room's middle, scored by their length plus the waypoint's
own score. Where nothing keeps the margin, a path that keeps 1 cm counts as clear; where
nothing does (the car must crash whatever it does), it takes the best-scored path anyway.

Its action is the chosen path's mean turn rate over the next control step: +max for an L
segment, 0 for S, -max for R (the paper's finite-state controller), and the blend that ends
the step on the next segment's heading where a segment ends inside the step, so the car
does not overshoot a turn.

Goals lie two turning radii beyond the line, and the part of a path beyond it counts a tenth:
a path that must end on a goal pose on the line would need an extra loop after a one-step blend
(docs: Experts explains it, with the measurements).
Deterministic; labels a whole batch at once.

Following its plan (`replan_distance` > 0): the paper's expert is "a finite-state controller
following a Dubins path from the initial state". With episode ids (`begin_episodes`, then
`batch(observations, episodes)`) the expert plans once per episode and labels step k with the
plan's turn rate over [k, k + 1] steps of travel, as long as the queried position is within
`replan_distance` of where the car would be after k steps of the plan's own labels; further
away (a novice steered it off) or past the plan's end, it re-plans from the queried pose.
Predicting the car's own steps, not the exact path, keeps it on its plan to rounding: a step
that crosses a segment boundary uses the blended rate and ends centimetres off the path.
Only the position counts: the bound is in metres, and a heading error becomes a position
error of speed * dt * error per step, so the bound catches it within a few steps; a heading
weight against metres would be one more arbitrary factor. 0 re-plans at every step.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from dropdagger.util import checks
from dropdagger.tasks import compiled
from dropdagger.experts.dubins_plans import Plans
from dropdagger.experts import dubins_paths
from dropdagger.experts.base import Expert
from dropdagger.tasks.dubins_room import RoomConfig

_SIGNS = np.stack([dubins_paths.word_signs(w) for w in dubins_paths.WORDS])  # (6, 3)
_CHUNK = 256  # poses per block of path samples, to bound memory
_TOUCH_MARGIN = 0.01  # metres: the last-resort margin, where no path keeps `clearance`


@functools.cache
def _clearance_kernel() -> ctypes.CDLL | None:
    """The compiled wall check (dubins_clearance.cpp), or None (no compiler, or
    $DROPDAGGER_COMPILED=0): then `_path_clear` runs in numpy, with the same answers."""
    library = compiled.optional(Path(__file__).with_name("dubins_clearance.cpp"),
                                (*compiled.OPTIMISE, "-ffp-contract=off"), "the Dubins expert's wall check")
    if library is None:
        return None
    pointer = ctypes.c_void_p
    library.dd_paths_clear.argtypes = [ctypes.c_int, pointer, pointer, pointer, pointer, pointer, ctypes.c_double,
                                       ctypes.c_double, ctypes.c_int, pointer, pointer]
    library.dd_paths_clear.restype = None
    return library


def _episode_ids(episodes: np.ndarray, batch: int) -> np.ndarray:
    """Episode ids as a (batch,) int array; refuses other shapes, non-integers and repeats
    (one query per episode and step: a repeat would advance its plan twice)."""
    ids = np.asarray(episodes)
    if ids.shape != (batch,) or (batch and ids.dtype.kind not in "iu"):
        raise ValueError(f"episodes must be ({batch},) integer ids, got {episodes!r}")
    ids = ids.astype(np.int64)
    if len(np.unique(ids)) != batch:
        raise ValueError(f"episodes must not repeat an id within a batch, got {ids.tolist()}")
    return ids


class DubinsExpert(Expert):
    """Dubins-path expert for ``dubins_room``; reads only ``pose``.

    Args:
      config: the task's room, car and control parameters (`for_task` reads them from an env).
      clearance: metres the planned path keeps between the car's disc and the walls. Where the
        car is already closer, paths that never get closer than it is now still count as clear;
        where no path keeps it, one that keeps 1 cm is taken.
      sample_step: spacing in metres of the path samples checked against the walls.
      goal_offset: how far beyond the exit line the goals lie (> 0; default two turning radii).
      n_goals: number of goal poses, evenly spread over the middle 60% of the gap (1: centre).
      post_exit_weight: weight of a path's length beyond the exit line in its score, against 1
        for the length up to the line; small, so it only breaks near-ties (see the module).
      waypoints: poses (K, 3) to detour through where no path to the exit is clear (default:
        a 3 x 3 grid over the room's middle half, 8 headings each); an empty array disables
        detours. Those without a clear way out themselves are dropped.
      replan_distance: metres (>= 0, may be inf) the queried position may stray from the
        plan's prediction before an episode's plan is replaced (see the module); 0 (default)
        re-plans at every step. Only `batch` calls with episode ids follow plans.
    """

    domain = "dubins_room"
    action_shape = (1,)
    observation_shapes = {"pose": (3,)}

    def __init__(
        self,
        config: RoomConfig | None = None,
        clearance: float = 0.25,
        sample_step: float = 0.25,
        goal_offset: float | None = None,
        n_goals: int = 3,
        post_exit_weight: float = 0.1,
        waypoints: np.ndarray | None = None,
        replan_distance: float = 0.0,
    ) -> None:
        self.replan_distance = checks.real("replan_distance", replan_distance, lambda v: v >= 0,
                                           "a number of metres >= 0 (inf: never re-plan off the plan)", finite=False)
        self._plans = Plans()
        self.config = cfg = config or RoomConfig()
        self._wall_boxes = np.array(cfg.wall_boxes, dtype=np.float64)
        self.radius = cfg.turning_radius
        goal_offset = 2 * self.radius if goal_offset is None else goal_offset
        for name, value, strict in (
            ("clearance", clearance, False),
            ("sample_step", sample_step, True),
            ("goal_offset", goal_offset, True),
            ("post_exit_weight", post_exit_weight, False),
        ):
            checks.real(name, value, (lambda v: v > 0) if strict else (lambda v: v >= 0),
                        f"a finite number {'>' if strict else '>='} 0")
        checks.integer("n_goals", n_goals, 1)
        self.clearance = float(clearance)
        self.post_exit_weight = float(post_exit_weight)
        self.sample_step = float(sample_step)
        spread = 0.3 * cfg.exit_width if n_goals > 1 else 0.0
        xs = cfg.room_size / 2 + np.linspace(-spread, spread, n_goals)
        self.goals = np.stack(
            [xs, np.full(n_goals, cfg.room_size + goal_offset), np.full(n_goals, np.pi / 2)],
            axis=-1,
        )
        self.waypoints = np.zeros((0, 3))
        if waypoints is None:
            ticks = cfg.room_size * np.array([0.25, 0.5, 0.75])
            headings = np.pi / 4 * np.arange(-4, 4)
            waypoints = np.array([(x, y, h) for x in ticks for y in ticks for h in headings])
        waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        # Keep the waypoints that have a clear way out; their score is that way's score.
        way_out = self.plan(waypoints)
        self.waypoints = waypoints[way_out["clear"]]
        self._waypoint_scores = way_out["score"][way_out["clear"]]

    def identity(self) -> dict:
        """Class and settings (the room's parameters come with the task's)."""
        return {"expert": type(self).__name__, "replan_distance": self.replan_distance, "clearance": self.clearance,
                "sample_step": self.sample_step, "post_exit_weight": self.post_exit_weight,
                "goals": len(self.goals), "waypoints": len(self.waypoints)}

    @classmethod
    def for_task(cls, env: object, **kwargs: object) -> DubinsExpert:
        """The expert for a ``dubins_room`` environment, with its parameters."""
        config = getattr(getattr(env, "physics", None), "config", None)
        if not isinstance(config, RoomConfig):
            raise ValueError(
                f"{cls.__name__}.for_task needs a dubins_room environment, got {env!r}"
            )
        return cls(config, **kwargs)

    def plan(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        """The chosen path for each of poses (B, 3).

        Returns arrays: ``word`` (B,) index into `dubins_paths.WORDS`, ``segments`` (B, 3)
        normalised, ``exit_length`` (B,) metres to the exit line (inf for a detour), ``score``
        (B,), ``detour`` (B,) whether it heads for a waypoint, ``clear`` (B,) whether it
        keeps clear of the walls.
        """
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if not len(poses):  # nothing to plan (an empty batch, or no waypoints)
            return {"word": np.zeros(0, dtype=int), "segments": np.zeros((0, 3)), "exit_length": np.zeros(0),
                    "score": np.zeros(0), "detour": np.zeros(0, dtype=bool), "clear": np.zeros(0, dtype=bool)}
        cfg = self.config
        current = self._clearance_of(poses[:, :2])
        out = None
        # Keep the margin if any path allows it, else only avoid touching (last: the best).
        for margin in sorted({self.clearance, min(self.clearance, _TOUCH_MARGIN)}, reverse=True):
            required = np.clip(current, cfg.car_radius, cfg.car_radius + margin)
            stuck = np.arange(len(poses)) if out is None else np.flatnonzero(~out["clear"])
            for detour, candidates in ((False, self._to_exit), (True, self._via_waypoints)):
                if not len(stuck) or (detour and not len(self.waypoints)):
                    continue
                found = self._choose(poses[stuck], required[stuck], *candidates(poses[stuck]))
                found["detour"] = np.full(len(stuck), detour)
                if out is None:
                    out = found
                else:
                    better = found["clear"]
                    for key, value in found.items():
                        out[key][stuck[better]] = value[better]
                stuck = stuck[~found["clear"]]
        return out

    def _paths_to(self, poses: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, ...]:
        """Every word to every target: segments (B, C, 3), words (C,), lengths (B, C) (inf
        where the word does not exist), for C = targets * words, target-major."""
        n_words = len(dubins_paths.WORDS)
        segments, exists = dubins_paths.all_word_segments(poses[:, None, :], targets[None], self.radius)
        segments = segments.reshape(len(poses), -1, 3)
        lengths = segments.sum(axis=-1) * self.radius
        lengths = np.where(exists.reshape(len(poses), -1), lengths, np.inf)
        return segments, np.arange(segments.shape[1]) % n_words, lengths

    def _to_exit(self, poses: np.ndarray) -> tuple[np.ndarray, ...]:
        """Direct candidates: segments, words, score, length to check, length to the exit."""
        segments, words, total = self._paths_to(poses, self.goals)
        to_exit = dubins_paths.length_to_level(
            _SIGNS[words], segments, poses[:, None, :], self.radius, self.config.room_size
        )
        to_exit = np.where(np.isfinite(total), to_exit, np.inf)
        with np.errstate(invalid="ignore"):  # inf - inf where a path never reaches the line
            score = np.where(
                np.isfinite(to_exit), to_exit + self.post_exit_weight * (total - to_exit), np.inf
            )
        # The episode ends at the first step that ends beyond the line: check that step too.
        step_length = self.config.speed * self.config.control_timestep
        return segments, words, score, np.minimum(to_exit + step_length, total), to_exit

    def _via_waypoints(self, poses: np.ndarray) -> tuple[np.ndarray, ...]:
        """Detour candidates: whole paths to a waypoint, scored with its own score."""
        segments, words, total = self._paths_to(poses, self.waypoints)
        score = total + np.repeat(self._waypoint_scores, len(dubins_paths.WORDS))
        return segments, words, score, total, np.full(total.shape, np.inf)

    def _choose(
        self,
        poses: np.ndarray,
        required: np.ndarray,
        segments: np.ndarray,
        words: np.ndarray,
        score: np.ndarray,
        checked: np.ndarray,
        to_exit: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """The best-scored candidate whose first `checked` metres are clear (else the best).

        Candidates are checked in rounds of growing size (1, 4, 16, ...), best first, so the
        usual case checks one path and a hard one does not take a round per candidate.
        """
        batch, n_candidates = score.shape
        order = np.argsort(score, axis=1, kind="stable")
        chosen, clear = order[:, 0].copy(), np.zeros(batch, dtype=bool)
        pending, lo, size = np.arange(batch), 0, 1
        while len(pending) and lo < n_candidates:
            cand = order[pending, lo : lo + size]  # (P, k)
            rows = np.repeat(pending, cand.shape[1])
            flat = cand.reshape(-1)
            finite = np.isfinite(score[rows, flat])
            ok = finite.copy()
            ok[finite] = self._path_clear(
                poses[rows[finite]], segments[rows[finite], flat[finite]],
                _SIGNS[words[flat[finite]]], checked[rows[finite], flat[finite]],
                required[rows[finite]],
            )
            ok = ok.reshape(cand.shape)
            found = ok.any(axis=1)
            chosen[pending[found]] = cand[found, np.argmax(ok[found], axis=1)]
            clear[pending[found]] = True
            # Sorted scores: a row whose last candidate here is inf has nothing left to try.
            pending = pending[~found & finite.reshape(cand.shape)[:, -1]]
            lo, size = lo + size, size * 4
        rows = np.arange(batch)
        return {
            "word": words[chosen],
            "segments": segments[rows, chosen],
            "exit_length": to_exit[rows, chosen],
            "score": score[rows, chosen],
            "clear": clear,
        }

    def act(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        chosen = self.plan(observations["pose"])
        return self._turn_rates(_SIGNS[chosen["word"]], chosen["segments"], np.zeros(len(chosen["word"])))

    def _turn_rates(self, signs: np.ndarray, segments: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """Labels (B, 1): each path's mean turn rate over its control step `steps` (B,), clipped."""
        cfg = self.config
        step_length = cfg.speed * cfg.control_timestep
        begin = step_length * np.asarray(steps, dtype=np.float64)[:, None]
        turn = (dubins_paths.turn_over(signs, segments, self.radius, begin + step_length)
                - dubins_paths.turn_over(signs, segments, self.radius, begin))
        limit = cfg.max_angular_velocity
        return np.clip(turn / cfg.control_timestep, -limit, limit)[:, None]

    def batch(self, observations: dict[str, np.ndarray], episodes: np.ndarray | None = None) -> np.ndarray:
        """Labels a batch; with episode ids and `replan_distance` > 0, follows their plans."""
        if episodes is None or self.replan_distance == 0:
            return super().batch(observations)
        poses = self._check(observations, batched=True)["pose"]
        ids = _episode_ids(episodes, len(poses))
        plans = self._plans
        slots = plans.slots(ids)
        # Re-plan where the episode is new, past its plan's end or too far off its prediction.
        step_length = self.config.speed * self.config.control_timestep
        fresh = slots < 0
        known = slots[~fresh]
        stray = np.hypot(*(poses[~fresh, :2] - plans.predicted[known, :2]).T)
        off = np.ones(len(ids), dtype=bool)
        off[~fresh] = ~((stray <= self.replan_distance)
                        & (plans.steps[known] * step_length < plans.lengths[known]))
        if off.any():
            self._store(ids[off], poses[off])
            slots = plans.slots(ids)
        labels = self._turn_rates(plans.signs[slots], plans.segments[slots], plans.steps[slots])
        plans.predicted[slots] = self._car_step(plans.predicted[slots], labels[:, 0])
        plans.steps[slots] += 1
        return labels

    def begin_episodes(self, episodes: np.ndarray, observations: dict[str, np.ndarray]) -> None:
        """Plans each starting episode's path from its first pose (when following plans)."""
        if self.replan_distance == 0:
            return
        poses = self._check(observations, batched=True)["pose"]
        self._store(_episode_ids(episodes, len(poses)), poses)

    def end_episodes(self, episodes: np.ndarray) -> None:
        """Forgets the ended episodes' plans."""
        self._plans.drop(np.asarray(episodes).reshape(-1))

    def _store(self, ids: np.ndarray, poses: np.ndarray) -> None:
        """Plans from poses (B, 3) and makes them the plans of episodes `ids`, at step 0."""
        chosen = self.plan(poses)
        self._plans.put(
            ids, _SIGNS[chosen["word"]], chosen["segments"],
            chosen["segments"].sum(axis=1) * self.radius, poses,
        )

    def _car_step(self, poses: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Poses (B, 3) after one control step at angular velocities omega (B,): the car's own
        kinematics (`tasks.dubins_room.arc_step`), as a one-segment path of curvature omega/speed."""
        cfg = self.config
        step_length = cfg.speed * cfg.control_timestep
        signs = np.zeros((len(poses), 3))
        signs[:, 0] = omega / cfg.max_angular_velocity  # curvature in units of 1 / radius
        segments = np.zeros((len(poses), 3))
        segments[:, 0] = step_length / self.radius
        return dubins_paths.poses_along(
            signs, segments, poses, self.radius, np.full((len(poses), 1), step_length)
        )[:, 0]

    def _clearance_of(self, points: np.ndarray) -> np.ndarray:
        """Distance (...,) from points (..., 2) to the nearest wall (all axis-aligned)."""
        x, y = points[..., 0], points[..., 1]
        nearest = np.full(x.shape, np.inf)
        for x0, y0, x1, y1 in self.config.wall_boxes:
            # Distance to an axis-aligned segment: the overshoot past its span, and the offset.
            dx = np.maximum(np.maximum(x0 - x, x - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - y, y - y1), 0.0)
            nearest = np.minimum(nearest, dx * dx + dy * dy)
        return np.sqrt(nearest)

    def _path_clear(
        self,
        starts: np.ndarray,
        segments: np.ndarray,
        signs: np.ndarray,
        lengths: np.ndarray,
        required: np.ndarray,
    ) -> np.ndarray:
        """Whether each path keeps `required` metres from the walls over its first `lengths`.

        Paths are sampled in windows of growing length and dropped at their first failing
        window, since a path into a wall usually fails within metres; the compiled loop
        (`_clearance_kernel`) takes the same samples and stops at the first failing one.
        """
        kernel = _clearance_kernel()
        if kernel is not None:
            arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (starts, segments, signs, lengths, required)]
            ok = np.zeros(len(starts), dtype=np.uint8)
            kernel.dd_paths_clear(len(starts), *(a.ctypes.data for a in arrays), self.radius, self.sample_step,
                                  len(self._wall_boxes), self._wall_boxes.ctypes.data, ok.ctypes.data)
            return ok.astype(bool)
        return self._path_clear_numpy(starts, segments, signs, lengths, required)

    def _path_clear_numpy(self, starts: np.ndarray, segments: np.ndarray, signs: np.ndarray, lengths: np.ndarray,
                          required: np.ndarray) -> np.ndarray:
        """`_path_clear` in numpy, window by window."""
        ok = np.ones(len(starts), dtype=bool)
        lo, width = 0.0, 16 * self.sample_step
        live = np.flatnonzero(lengths >= lo)
        while len(live):
            for first in range(0, len(live), _CHUNK):
                rows = live[first : first + _CHUNK]
                grid = np.arange(lo, lo + width, self.sample_step)
                s = np.minimum(grid[None, :], lengths[rows, None])
                poses = dubins_paths.poses_along(
                    signs[rows], segments[rows], starts[rows], self.radius, s
                )
                clearance = self._clearance_of(poses[..., :2])
                ok[rows] = np.all(clearance >= required[rows, None], axis=1)
            lo, width = lo + width, width * 4
            live = live[ok[live] & (lengths[live] >= lo)]
        return ok

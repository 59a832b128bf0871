"""Pictures of the tasks and of DropoutDAgger's test: the Dubins room with lidar and
trajectories coloured by who acted, the tau-ball of the paper's Figure 2, filmstrips and
videos of rollouts."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from dropdagger.rules import DropoutDAgger, distance
from dropdagger.tasks.room import RoomConfig

EXPERT_COLOR = "tab:blue"
NOVICE_COLOR = "tab:orange"


def filmstrip(frames: Sequence[np.ndarray], titles: Sequence[str] | None = None, height: float = 2.2) -> Figure:
    """The frames side by side, with optional titles."""
    if not len(frames):
        raise ValueError("filmstrip needs at least one frame")
    aspect = frames[0].shape[1] / frames[0].shape[0]
    fig, axes = plt.subplots(1, len(frames), figsize=(height * aspect * len(frames), height + 0.3), squeeze=False)
    for i, (ax, frame) in enumerate(zip(axes[0], frames)):
        ax.imshow(frame)
        ax.axis("off")
        if titles is not None:
            ax.set_title(titles[i], fontsize=8)
    fig.tight_layout()
    return fig


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """Writes RGB frames (H, W, 3) as an mp4 (H.264 via imageio-ffmpeg); returns the path."""
    from dropdagger.util import extras

    extras.require("notebooks", "writing an mp4", extras.VIDEO)
    import imageio.v2 as imageio

    if not len(frames):
        raise ValueError("write_video needs at least one frame")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # macro_block_size=1 keeps odd frame sizes as they are instead of resizing them.
    imageio.mimwrite(path, [np.asarray(f, dtype=np.uint8) for f in frames], fps=fps, macro_block_size=1)
    return path


def draw_room(ax: Axes | None = None, config: RoomConfig | None = None, start_box: bool = True) -> Axes:
    """The room in metres: walls (black), the exit (green), and the start square (dashed)."""
    ax = ax if ax is not None else plt.subplots(figsize=(4.5, 4.5))[1]
    cfg = config or RoomConfig()
    for (x0, y0), (x1, y1) in cfg.walls:
        ax.plot([x0, x1], [y0, y1], color="0.15", lw=2.5, solid_capstyle="butt", zorder=4)
    low, high = cfg.exit_span
    ax.plot([low, high], [cfg.room_size] * 2, color="tab:green", lw=4, zorder=4, label="exit")
    if start_box:
        a, b = cfg.start_box
        ax.add_patch(Rectangle((a, a), b - a, b - a, fill=False, ls="--", lw=0.8, ec="0.6", zorder=1))
    margin = 0.06 * cfg.room_size
    ax.set_xlim(-margin, cfg.room_size + margin)
    ax.set_ylim(-margin, cfg.room_size + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def draw_lidar(ax: Axes, pose: Sequence[float], ranges: np.ndarray, color: str = "tab:red",
               label: str | None = None, rays: bool = True) -> None:
    """A lidar scan from `pose` (x, y, heading) drawn in the room: ray 0 straight ahead,
    counter-clockwise over 360 degrees, as the task casts them; dots at the ranges."""
    x, y, heading = (float(v) for v in pose)
    ranges = np.asarray(ranges, dtype=float)
    angles = heading + 2 * np.pi * np.arange(len(ranges)) / len(ranges)
    ends = np.stack([x + ranges * np.cos(angles), y + ranges * np.sin(angles)], axis=-1)
    if rays:
        segments = np.stack([np.broadcast_to([x, y], ends.shape), ends], axis=1)
        ax.add_collection(LineCollection(segments, colors=color, linewidths=0.5, alpha=0.35, zorder=2))
    ax.scatter(ends[:, 0], ends[:, 1], s=6, color=color, label=label, zorder=3)
    ax.add_patch(Circle((x, y), 1.5, color="k", zorder=5))
    ax.plot([x, x + 5 * math.cos(heading)], [y, y + 5 * math.sin(heading)], color="k", lw=2, zorder=5)


def plot_trajectories(trajectories: Sequence[Sequence[tuple[Mapping[str, np.ndarray], bool]]],
                      ax: Axes | None = None, config: RoomConfig | None = None,
                      crashed: Sequence[bool] | None = None, title: str = "") -> Axes:
    """Dubins-room episodes (`dagger.rollout(...).trajectories`) drawn in the room, each step
    coloured by who acted: the expert (blue) or the novice (orange). Starts are circles;
    episodes that crashed (`crashed`, e.g. ``Rollouts.crashed``) end in a red cross."""
    ax = draw_room(ax, config)
    for i, episode in enumerate(trajectories):
        if not len(episode):
            continue
        poses = np.array([obs["pose"] for obs, _ in episode])
        acted = np.array([novice for _, novice in episode])
        if len(poses) > 1:
            segments = np.stack([poses[:-1, :2], poses[1:, :2]], axis=1)
            colors = np.where(acted[:-1], NOVICE_COLOR, EXPERT_COLOR)
            ax.add_collection(LineCollection(segments, colors=colors, linewidths=1.6, zorder=3))
        ax.plot(*poses[0, :2], "o", ms=4, mfc="white", mec="0.2", zorder=5)
        if crashed is not None and crashed[i]:
            ax.plot(*poses[-1, :2], "x", ms=8, mew=2, color="tab:red", zorder=6)
    handles = [Line2D([], [], color=EXPERT_COLOR, lw=2, label="expert acted"),
               Line2D([], [], color=NOVICE_COLOR, lw=2, label="novice acted")]
    if crashed is not None and any(crashed):
        handles.append(Line2D([], [], marker="x", ls="", color="tab:red", mew=2, label="crash"))
    ax.legend(handles=handles, loc="lower left", fontsize=7, framealpha=0.9)
    if title:
        ax.set_title(title, fontsize=10)
    return ax


def novice_share(trajectories: Sequence[Sequence[tuple[Mapping, bool]]]) -> float:
    """Fraction of all steps of the episodes on which the novice acted."""
    acted = [novice for episode in trajectories for _, novice in episode]
    return float(np.mean(acted)) if acted else 0.0


# --- the tau-ball test ------------------------------------------------------------------------
def p_hat_curve(samples: np.ndarray, expert_action: np.ndarray, taus: Sequence[float]) -> np.ndarray:
    """p_hat for each tau: the fraction of samples (N, A) within tau of the expert action (A,)
    (`DropoutDAgger.p_hat` over a range of tau: the empirical CDF of the samples' distances)."""
    samples, expert_action = np.asarray(samples)[:, None], np.asarray(expert_action)[None]
    return np.array([DropoutDAgger.p_hat(samples, expert_action, float(tau))[0] for tau in taus])


def plot_tau_ball(ax: Axes, samples: np.ndarray, expert_action: np.ndarray, tau: float,
                  p: float | None = None, title: str = "") -> float:
    """The paper's Figure 2 in a 2-D action space: MC-dropout samples (N, 2), their mean, the
    expert's action and the ball of radius tau around it. Returns p_hat; with `p`, the title
    says who acts."""
    samples, expert_action = np.asarray(samples, dtype=float), np.asarray(expert_action, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 2 or expert_action.shape != (2,):
        raise ValueError(f"need samples (N, 2) and an expert action (2,), got {samples.shape}, {expert_action.shape}")
    p_hat = float(DropoutDAgger.p_hat(samples[:, None], expert_action[None], tau)[0])
    inside = distance(samples, expert_action[None]) <= tau
    ax.scatter(*samples[inside].T, s=9, color=NOVICE_COLOR, alpha=0.7, label="samples inside")
    ax.scatter(*samples[~inside].T, s=9, color="0.55", alpha=0.7, label="samples outside")
    ax.add_patch(Circle(expert_action, tau, fill=False, ec=EXPERT_COLOR, lw=1.5, ls="--"))
    ax.plot(*expert_action, "*", ms=14, color=EXPERT_COLOR, mec="k", label="expert action")
    ax.plot(*samples.mean(0), "P", ms=10, color="tab:red", mec="k", label="mean of samples")
    points = np.concatenate([samples, expert_action[None] + [[tau, tau], [-tau, -tau]]])
    centre = (points.max(0) + points.min(0)) / 2
    half = 0.55 * max(float((points.max(0) - points.min(0)).max()), 4 * tau, 0.2)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("action 1")
    ax.set_ylabel("action 2")
    verdict = ""
    if p is not None:
        verdict = f" >= p={p:g}: novice acts" if p_hat >= p else f" < p={p:g}: expert acts"
    ax.set_title(f"{title}\n" * bool(title) + f"tau={tau:g}, p_hat={p_hat:.2f}{verdict}", fontsize=9)
    return p_hat

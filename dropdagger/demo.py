"""A first look at both tasks: expert rollouts drawn to PNG files (`dropdagger demo`)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import tasks
from dropdagger import experts


def rollout(env, policy, frames_every: int = 0, size: tuple[int, int] = (240, 320)) -> tuple[list, list, float]:
    """Runs one episode; returns (observations, frames, total return)."""
    timestep = env.reset()
    observations, frames, total, step = [timestep.observation], [], 0.0, 0
    while not timestep.last():
        if frames_every and step % frames_every == 0:
            frames.append(env.physics.render(*size, camera_id=0))
        timestep = env.step(policy(timestep.observation))
        observations.append(timestep.observation)
        total += timestep.reward
        step += 1
    if frames_every:
        frames.append(env.physics.render(*size, camera_id=0))
    return observations, frames, total


def demo(out: Path, seed: int = 0) -> list[Path]:
    """Draws a Dubins-room expert episode and a HalfCheetah filmstrip; returns the files."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    env = tasks.load("dubins_room", "exit", task_kwargs={"random": seed})
    expert = experts.load("dubins_room", env=env)
    observations, _, total = rollout(env, expert)
    poses = np.array([o["pose"] for o in observations])
    from dropdagger.tutorial import draw_room

    fig, (ax_img, ax_lidar) = plt.subplots(1, 2, figsize=(10, 4.4))
    draw_room(ax_img, env.physics.config)
    ax_img.plot(poses[:, 0], poses[:, 1], color="tab:blue", lw=1.5)
    ax_img.plot(*poses[0, :2], "o", color="tab:blue")
    ax_img.set_title(f"Dubins room: expert leaves in {len(poses) - 1} steps (return {total:+.0f})")
    ax_lidar.plot(observations[0]["lidar"], ".", ms=3, label="noisy lidar (novice's view)")
    ax_lidar.plot(env.physics.lidar() if len(poses) == 1 else _clean_lidar(env, poses[0]), lw=1, label="exact ranges")
    ax_lidar.set_xlabel("ray")
    ax_lidar.set_ylabel("range (m)")
    ax_lidar.legend(fontsize=8)
    ax_lidar.set_title("first observation")
    fig.tight_layout()
    written.append(out / "dubins_room.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    env = tasks.load("half_cheetah", "run", task_kwargs={"random": seed})
    try:
        policy = experts.load("half_cheetah")
        who = "expert"
    except (FileNotFoundError, ValueError):
        rng = np.random.default_rng(seed)
        policy, who = (lambda obs: rng.uniform(-1, 1, 6)), "random actions (no expert weights)"
    _, frames, total = rollout(env, policy, frames_every=20)
    fig, axes = plt.subplots(1, len(frames), figsize=(2.2 * len(frames), 2.2))
    for i, (ax, frame) in enumerate(zip(axes, frames)):
        ax.imshow(frame)
        ax.set_title(f"t = {0.2 * i:.1f} s", fontsize=8)
        ax.axis("off")
    fig.suptitle(f"HalfCheetah, {who}: return {total:.0f} in 100 steps", fontsize=10)
    fig.tight_layout()
    written.append(out / "half_cheetah.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    return written


def _clean_lidar(env, pose: np.ndarray) -> np.ndarray:
    """Exact ranges from `pose` (restores the car afterwards)."""
    current = env.physics.pose().copy()
    env.physics.set_pose(*pose)
    ranges = env.physics.lidar()
    env.physics.set_pose(*current)
    return ranges

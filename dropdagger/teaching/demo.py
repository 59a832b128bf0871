"""A first look at both tasks: expert rollouts drawn to PNG files (`dropdagger demo`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import dm_env
import matplotlib.pyplot as plt
import numpy as np

from dropdagger import experts
from dropdagger.util import extras
from dropdagger.results.animation import stamp
from dropdagger.results.drawing import draw_room
from dropdagger.util.files import atomic_savefig
from dropdagger.loop.rollout import Controller, EnvBatch, ExpertController, run_episodes
from dropdagger import tasks


def film(env: dm_env.Environment, controller: Controller, frames_every: int = 0,
         size: tuple[int, int] = (240, 320),
         caption: Callable[[dm_env.Environment], str] | None = None) -> tuple[list, list, float]:
    """Runs one episode of `env` (as it is seeded) under `controller`; returns (observations,
    frames every `frames_every` steps, the last one included, total return). `caption(env)`,
    where given, is written on each frame (say, how far a tracked body has gone)."""
    observations, frames = [], []

    def record(episode: int, env: dm_env.Environment, timestep: dm_env.TimeStep) -> None:
        step = len(observations)
        observations.append(timestep.observation)
        if frames_every and (step % frames_every == 0 or timestep.last()):
            frame = env.physics.render(*size, camera_id=0)
            frames.append(frame if caption is None else stamp(frame, caption(env)))

    result = run_episodes(EnvBatch.of([env]), [None], controller, on_step=record)
    return observations, frames, float(result.returns[0])


def _silent(text: str) -> None:
    """The default `say`: no status lines."""


def videos(out: Path, seed: int = 0, fmt: str = "mp4", say: Callable[[str], None] = _silent) -> list[Path]:
    """Animations of both tasks, who acted drawn on each frame: on the Dubins room a novice
    trained for two quick DAgger epochs under DropoutDAgger (its p_hat gauge beside the
    threshold p), on HalfCheetah the expert. Returns the files."""
    from dropdagger import rules
    from dropdagger.results import animation
    from dropdagger.loop import dagger
    from dropdagger.novice import NoviceConfig

    config = dagger.DaggerConfig(epochs=2, episodes=6, eval_episodes=2, novice=NoviceConfig(train_epochs=20))
    expert = experts.load("dubins_room")
    rule = rules.DropoutDAgger()
    say(f"training a quick DropoutDAgger novice in the room for the video ({config.epochs} epochs)")
    dagger.run("dubins_room/exit", expert, rule, config, seed=seed, out=out / "dubins_run")
    novice = dagger.load_run(out / "dubins_run")["novice"]
    say("filming the room and the HalfCheetah expert")
    room = animation.record("dubins_room/exit", expert, novice, rule, seed=seed, epoch=config.epochs)
    env = tasks.load("half_cheetah", "run")
    cheetah = animation.record("half_cheetah/run", experts.load("half_cheetah", env=env), seed=seed)
    return [animation.animate(out / f"dubins_room.{fmt}", room, fps=10),
            animation.animate(out / f"half_cheetah.{fmt}", cheetah, fps=int(round(1 / env.control_timestep())))]


def demo(out: Path, seed: int = 0, video: bool = False, say: Callable[[str], None] = _silent) -> list[Path]:
    """Draws a Dubins-room expert episode and a HalfCheetah filmstrip (and with `video`, both
    as animations); returns the files. `say` hears a line before each step that takes a while."""
    if video:
        extras.require("notebooks", "dropdagger demo --video", extras.VIDEO)
    out.mkdir(parents=True, exist_ok=True)
    written = videos(out, seed, say=say) if video else []
    say("drawing a Dubins-room expert episode")
    env = tasks.load("dubins_room", "exit", task_kwargs={"random": seed})
    observations, _, total = film(env, ExpertController(experts.load("dubins_room", env=env)))
    poses = np.array([o["pose"] for o in observations])
    fig, (ax_img, ax_lidar) = plt.subplots(1, 2, figsize=(10, 4.4))
    draw_room(ax_img, env.physics.config)
    ax_img.plot(poses[:, 0], poses[:, 1], color="tab:blue", lw=1.5)
    ax_img.plot(*poses[0, :2], "o", color="tab:blue")
    ax_img.set_title(f"Dubins room: expert leaves in {len(poses) - 1} steps (return {total:+.0f})")
    ax_lidar.plot(observations[0]["lidar"], ".", ms=3, label="noisy lidar (novice's view)")
    ax_lidar.plot(_clean_lidar(env, poses[0]), lw=1, label="exact ranges")
    ax_lidar.set_xlabel("ray")
    ax_lidar.set_ylabel("range (m)")
    ax_lidar.legend(fontsize=8)
    ax_lidar.set_title("first observation")
    fig.tight_layout()
    written.append(out / "dubins_room.png")
    atomic_savefig(fig, written[-1], dpi=110)
    plt.close(fig)

    say("filming the HalfCheetah expert")
    env = tasks.load("half_cheetah", "run", task_kwargs={"random": seed})
    _, frames, total = film(env, ExpertController(experts.load("half_cheetah", env=env)), frames_every=20,
                            caption=lambda env: f"x = {env.physics.root_x():.1f} m")
    dt = env.control_timestep()
    fig, axes = plt.subplots(1, len(frames), figsize=(2.2 * len(frames), 2.2))
    for i, (ax, frame) in enumerate(zip(axes, frames)):
        ax.imshow(frame)
        ax.set_title(f"t = {min(20 * i, 100) * dt:.1f} s", fontsize=8)
        ax.axis("off")
    fig.suptitle(f"HalfCheetah, the expert: return {total:.0f} in 100 steps (the camera follows the body; "
                 "x: its position, from 0 at the start)", fontsize=10)
    fig.tight_layout()
    written.append(out / "half_cheetah.png")
    atomic_savefig(fig, written[-1], dpi=110)
    plt.close(fig)
    return written


def _clean_lidar(env, pose: np.ndarray) -> np.ndarray:
    """Exact ranges from `pose` (restores the car afterwards)."""
    current = env.physics.pose().copy()
    env.physics.set_pose(*pose)
    ranges = env.physics.lidar()
    env.physics.set_pose(*current)
    return ranges

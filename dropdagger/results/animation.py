"""Rollouts as animations: every frame of an episode with who acted drawn on it.

`record` runs one episode of the combined system (expert, novice and rule), of the novice
alone or of the expert alone, rendering each step with a coloured band (blue: the expert
acted, orange: the novice), the step and return so far, and, for a rule that samples the
novice (DropoutDAgger), a gauge of p_hat against its threshold p. `write_video` (in
`dropdagger.results.drawing`) saves the frames as mp4 or GIF.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import dm_env
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from dropdagger.util import checks
from dropdagger.results.drawing import write_video
from dropdagger.experts.base import Expert
from dropdagger.loop.rollout import CombinedController, Controller, EnvBatch, EnvFactory, Step, env_factory, phase, run_episodes
from dropdagger.rules import DecisionRule, SamplingRule

EXPERT_RGB, NOVICE_RGB = (31, 119, 180), (255, 127, 14)


class Recorder(Controller):
    """Passes every call to `inner`, keeping who acted at the last step and, for a sampling
    rule with a ball of radius tau, its p_hat."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.acted, self.p_hat = "expert", None

    @property
    def expert_seconds(self) -> float:  # type: ignore[override]
        return self.inner.expert_seconds

    def begin(self, episodes: np.ndarray, expert_obs: dict) -> None:
        self.inner.begin(episodes, expert_obs)

    def end(self, episodes: np.ndarray) -> None:
        self.inner.end(episodes)

    def __call__(self, novice_obs: np.ndarray, expert_obs: dict, episodes: np.ndarray) -> Step:
        step = self.inner(novice_obs, expert_obs, episodes)
        self.acted = "novice" if bool(step.novice_acted[0]) else "expert"
        if isinstance(self.inner, CombinedController) and isinstance(self.inner.rule, SamplingRule):
            query, rule = self.inner.last_query, self.inner.rule
            confidence = None if query is None else rule.confidence(query)
            if confidence is not None:  # DropoutDAgger and the rules like it: p_hat
                self.p_hat = float(np.asarray(confidence).reshape(-1)[0])
        return step


def _fitting_caption(room: int, size: int, captions: list[str]) -> tuple[ImageFont.FreeTypeFont, str]:
    """The first of `captions` (longest first) that fits `room` pixels at `size` points or a
    little smaller (down to 11); else the last one at 9 points."""
    for caption in captions:
        for points in range(size, min(size, 11) - 1, -1):
            font = ImageFont.load_default(size=points)
            if font.getlength(caption) <= room:
                return font, caption
    return ImageFont.load_default(size=9), captions[-1]


def stamp(frame: np.ndarray, text: str) -> np.ndarray:
    """The frame with `text` in its lower-left corner, white on a dark box (readable on any
    background, sized to the frame)."""
    image = Image.fromarray(np.asarray(frame, dtype=np.uint8)).convert("RGB")
    draw = ImageDraw.Draw(image)
    width, height = image.size
    font, text = _fitting_caption(width - 12, min(18, max(10, height // 14)), [text])
    left, top, right, bottom = draw.textbbox((6, height - 6), text, font=font, anchor="ld")
    draw.rectangle([left - 4, top - 3, right + 4, bottom + 3], fill=(20, 20, 20))
    draw.text((6, height - 6), text, fill=(255, 255, 255), font=font, anchor="ld")
    return np.asarray(image)


def annotate(frame: np.ndarray, acted: str, step: int, total: float, p_hat: float | None, p: float | None,
             points: int | None = None) -> np.ndarray:
    """The frame with a band in the colour of who acted carrying the caption (white on the band,
    so it reads on any background, sized to the frame or at `points`), and below it the p_hat gauge."""
    image = Image.fromarray(np.asarray(frame, dtype=np.uint8)).convert("RGB")
    draw = ImageDraw.Draw(image)
    width, height = image.size
    colour = {"expert": EXPERT_RGB, "novice": NOVICE_RGB}.get(acted, (128, 128, 128))
    points = points or min(18, max(10, height // 16))
    font, caption = _fitting_caption(width - 12, points,
                                     [f"{acted} acts   step {step}   return {total:+.1f}", f"{acted}  {step}  {total:+.0f}",
                                      acted])
    band = font.getbbox(caption)[3] + 6
    draw.rectangle([0, 0, width, band], fill=colour)
    draw.rectangle([0, height - max(4, band // 4), width, height], fill=colour)
    draw.text((6, 3), caption, fill=(255, 255, 255), font=font)
    if p_hat is not None:
        labels = [f"p_hat {p_hat:.2f}" + (f"  (p = {p:.2f})" if p is not None else ""), f"p_hat {p_hat:.2f}",
                  f"{p_hat:.2f}"]
        font, label = _fitting_caption(width // 2, points, labels)
        text_width, text_height = font.getbbox(label)[2:]
        x0, y0 = width - text_width - 10, band + 4
        bar = max(6, text_height // 2)
        draw.rectangle([x0 - 4, y0 - 2, width - 2, y0 + bar + text_height + 8], fill=(255, 255, 255))
        x1 = width - 8
        draw.rectangle([x0, y0, x1, y0 + bar], outline=(60, 60, 60))
        draw.rectangle([x0, y0, x0 + (x1 - x0) * p_hat, y0 + bar], fill=NOVICE_RGB)
        if p is not None:
            xp = x0 + (x1 - x0) * p
            draw.line([xp, y0 - 2, xp, y0 + bar + 2], fill=(0, 0, 0), width=2)
        draw.text((x0, y0 + bar + 3), label, fill=(40, 40, 40), font=font)
    return np.asarray(image)


def captioned(frame: np.ndarray, acted: str, step: int, total: float, p_hat: float | None, p: float | None,
              gauge: bool) -> np.ndarray:
    """`frame` under a strip of its own width holding `annotate`'s band and, with `gauge`, the
    p_hat gauge: nothing is drawn over the picture (the room's exit in its top wall stays in
    view), and every frame of an episode has the same size (the strip's height depends only on
    the frame's and on `gauge`), rounded up to an even number of rows for H.264."""
    height, width = np.asarray(frame).shape[:2]
    points = min(18, max(10, height // 16))
    rows = points + 12 + (2 * points + 16 if gauge else 0)
    rows += (height + rows) % 2
    strip = annotate(np.full((rows, width, 3), 255, dtype=np.uint8), acted, step, total, p_hat, p, points=points)
    return np.concatenate([strip, np.asarray(frame, dtype=np.uint8)])


def record(
    task: str | EnvFactory,
    expert: Expert | None,
    novice=None,
    rule: DecisionRule | None = None,
    seed: int = 0,
    epoch: int = 0,
    task_kwargs: dict | None = None,
    size: tuple[int, int] = (240, 320),
    every: int = 1,
) -> list[np.ndarray]:
    """One episode's annotated frames: the combined system (expert, novice and rule), the
    novice alone (`rule=None`) or the expert alone (`novice=None`), from the loop's start for
    (seed, epoch); a frame every `every` steps (and the last). Each is the render of `size`
    under the caption's strip (`captioned`), so it is a little taller than `size`."""
    if expert is None and novice is None:
        raise ValueError("record needs an expert, a novice or both: who drives the episode")
    checks.integer("every", every, 1)
    batch = EnvBatch(env_factory(task, task_kwargs), 1)
    if not hasattr(getattr(batch.envs[0], "physics", None), "render"):
        raise ValueError(f"record draws the frames with the environment's physics.render (dm_control tasks); "
                         f"{type(batch.envs[0]).__name__} has none")
    step = phase(expert, novice, rule, seed, epoch, batch.view.space)
    p = rule.threshold_at(epoch) if isinstance(rule, SamplingRule) else None
    gauge = novice is not None and isinstance(rule, SamplingRule)  # its p_hat shown from the first decision
    recorder = Recorder(step.controller)
    frames: list[np.ndarray] = []
    progress = {"step": 0, "total": 0.0}

    def on_step(episode: int, env: dm_env.Environment, timestep: dm_env.TimeStep) -> None:
        if not timestep.first():
            progress["step"] += 1
            progress["total"] += timestep.reward or 0.0
        if progress["step"] % every == 0 or timestep.last():
            frame = env.physics.render(*size, camera_id=0)
            acted = recorder.acted if novice is not None else "expert"
            frames.append(captioned(frame, acted, progress["step"], progress["total"], recorder.p_hat, p, gauge))

    run_episodes(batch, step.seeds(seed, epoch, 1), recorder, on_step=on_step)
    return frames


def animate(path: str | Path, frames: Sequence[np.ndarray], fps: int = 10) -> Path:
    """Writes `frames` as an mp4 (``.mp4``, via imageio-ffmpeg) or an animated GIF (``.gif``)."""
    path = Path(path)
    checks.real("fps", fps, lambda v: v > 0, "a positive number of frames per second")
    if path.suffix.lower() == ".gif":
        images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
        if not images:
            raise ValueError("animate needs at least one frame")
        path.parent.mkdir(parents=True, exist_ok=True)
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        return path
    if path.suffix.lower() != ".mp4":
        raise ValueError(f"animations are .mp4 or .gif files, got {path.name!r}")
    return write_video(frames, path, fps=fps)

"""The Dubins room drawn from above with PIL (`Physics.render`): walls, the exit, the car, its
heading and its clean lidar rays."""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw


def check_render_arguments(height: object, width: object, camera_id: object, overlays: tuple, depth: bool,
                           segmentation: bool) -> None:
    """Refuses, by name, what dm_control's `Physics.render` takes and a 2-D drawing cannot give."""
    if depth or segmentation:
        raise ValueError(f"the Dubins room renders RGB only (a 2-D drawing has no depth or segmentation), "
                         f"got depth={depth!r}, segmentation={segmentation!r}")
    if overlays:
        raise ValueError(f"the Dubins room draws no text overlays, got {overlays!r}")
    if camera_id not in (-1, 0, "top") or isinstance(camera_id, bool):
        raise ValueError(f"camera_id must be -1, 0 or 'top' (the top-down view), got {camera_id!r}")
    if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in (height, width)):
        raise ValueError(f"height and width must be integers >= 1, got {height!r} x {width!r}")


def draw(cfg, pose: np.ndarray, ray_angles: np.ndarray, ranges: np.ndarray, crashed: bool, height: int,
         width: int) -> np.ndarray:
    """The room of `cfg` (a `RoomConfig`) with the car at `pose` and its rays, (height, width, 3) uint8."""
    margin = 0.05 * cfg.room_size
    scale = min(height, width) / (cfg.room_size + 2 * margin)
    off_x = (width - scale * cfg.room_size) / 2
    off_y = (height - scale * cfg.room_size) / 2

    def px(x: float, y: float) -> tuple[float, float]:
        return off_x + scale * x, height - (off_y + scale * y)

    image = Image.new("RGB", (width, height), (245, 245, 240))
    draw = ImageDraw.Draw(image)
    x, y, heading = pose
    for r, angle in zip(ranges, ray_angles + heading):
        end = (x + r * math.cos(angle), y + r * math.sin(angle))
        draw.line([px(x, y), px(*end)], fill=(250, 170, 160), width=1)
    wall_width = max(1, round(scale * 1.0))
    for a, b in cfg.walls:
        draw.line([px(*a), px(*b)], fill=(40, 40, 40), width=wall_width)
    low, high = cfg.exit_span
    gap = [px(low, cfg.room_size), px(high, cfg.room_size)]
    draw.line(gap, fill=(60, 180, 75), width=wall_width)
    radius = max(2.0, scale * cfg.car_radius)
    cx, cy = px(x, y)
    colour = (200, 30, 30) if crashed else (30, 90, 200)
    draw.ellipse([cx - radius, cy - radius, cx + radius, cy + radius], fill=colour)
    nose_length = 3 * cfg.car_radius
    nose = px(x + nose_length * math.cos(heading), y + nose_length * math.sin(heading))
    draw.line([(cx, cy), nose], fill=(20, 20, 20), width=max(1, round(radius / 2)))
    return np.asarray(image, dtype=np.uint8)

"""The paper's lidar noise on a clean scan: x~ = clip(z1 + (1 + z2) x, 0, range), with z1 ~
N(0, sigma_1) and z2 ~ N(0, sigma_2) fresh for every ray (the package's reading), or drawn
once per scan and shared by its rays (the paper's x is "the original measurement": the other
reading), from the episode's legacy `numpy.random.RandomState` (the room's compiled scan takes
the same draws)."""

from __future__ import annotations

import numpy as np

NOISE_DRAWS = ("ray", "scan")
"""`draw`: fresh z1, z2 for every ray, or one pair per scan shared by its rays."""


def noisy_lidar(
    clean: np.ndarray,
    sigma_1: float,
    sigma_2: float,
    lidar_range: float,
    random: np.random.RandomState,
    draw: str = "ray",
) -> np.ndarray:
    """The paper's lidar noise: clip(z1 + (1 + z2) x, 0, lidar_range), z fresh per ray or per scan.

    z1 ~ N(0, sigma_1) is drawn before z2 ~ N(0, sigma_2); a zero sigma draws nothing.
    `lidar_range` may be inf (no clipping).
    """
    clean = np.asarray(clean, dtype=np.float64)
    z = scan_normals(random, clean.shape, sigma_1, sigma_2, draw)
    return np.minimum(np.maximum(sigma_1 * z[0] + (1.0 + sigma_2 * z[1]) * clean, 0.0), lidar_range)


def standard_normals(random: np.random.RandomState, shape: tuple[int, ...], sigma_1: float,
                      sigma_2: float) -> np.ndarray:
    """The noise's draws, (2, *shape): z1's row, then z2's; a zero sigma draws nothing (its row is 0)."""
    if sigma_1 > 0 and sigma_2 > 0:  # one draw of both: the same numbers as two in turn
        return random.standard_normal((2, *shape))
    z = np.zeros((2, *shape))
    if sigma_1 > 0:
        z[0] = random.standard_normal(shape)
    if sigma_2 > 0:
        z[1] = random.standard_normal(shape)
    return z


def scan_normals(random: np.random.RandomState, shape: tuple[int, ...], sigma_1: float, sigma_2: float,
                 draw: str = "ray") -> np.ndarray:
    """`standard_normals` of a scan of `shape`: one pair per ray, or (draw "scan") one pair
    broadcast to every ray."""
    if draw == "ray":
        return standard_normals(random, shape, sigma_1, sigma_2)
    if draw != "scan":
        raise ValueError(f"noise_draw must be one of {list(NOISE_DRAWS)}, got {draw!r}")
    pair = standard_normals(random, (1,), sigma_1, sigma_2)
    return np.ascontiguousarray(np.broadcast_to(pair.reshape(2, *([1] * len(shape))), (2, *shape)))

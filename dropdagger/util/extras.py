"""The optional extras (``pip install 'dropdagger[EXTRA]'``): checked before work starts, so a
missing one is one line naming the install command, not a traceback minutes later."""

from __future__ import annotations

import importlib.util

EXTRAS: dict[str, tuple[str, ...]] = {
    "notebooks": ("imageio", "imageio_ffmpeg", "ipywidgets"),
    "train": ("stable_baselines3", "sb3_contrib", "gymnasium"),
    "sweep": ("dask", "distributed"),
}
"""Each extra's importable modules (pyproject.toml's optional dependencies)."""
VIDEO = ("imageio", "imageio_ffmpeg")
"""What writing an mp4 needs of the notebooks extra."""


def missing(extra: str, modules: tuple[str, ...] | None = None) -> list[str]:
    """The modules of `extra` (or just `modules` of it) that cannot be imported here."""
    return [m for m in (modules or EXTRAS[extra]) if importlib.util.find_spec(m) is None]


def require(extra: str, what: str, modules: tuple[str, ...] | None = None) -> None:
    """Raises ImportError naming the install command where `what` lacks a module of `extra`."""
    if extra not in EXTRAS:
        raise ValueError(f"unknown extra {extra!r}; valid: {sorted(EXTRAS)}")
    absent = missing(extra, modules)
    if absent:
        raise ImportError(f"{what} needs {', '.join(absent)}, which is not installed: "
                          f"pip install 'dropdagger[{extra}]'")

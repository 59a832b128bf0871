"""dropdagger: safe interactive imitation learning (DropoutDAgger and its baselines)."""

import os
from importlib.metadata import PackageNotFoundError, version

# Headless by default, whichever of dropdagger, tasks or dm_control's users is imported first
# here: MuJoCo renders offscreen through EGL unless the user chose a backend.
os.environ.setdefault("MUJOCO_GL", "egl")

try:
    __version__ = version("dropdagger")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

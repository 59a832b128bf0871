"""dropdagger: safe interactive imitation learning (DropoutDAgger and its baselines)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dropdagger")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

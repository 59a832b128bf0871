"""C++ sources compiled once per machine and cached, loaded through ctypes.

The package's hot loops (novice training, the room's lidar, the Dubins expert's path checks)
are small C++ files built with the system's compiler the first time they are used; a changed
source, flag or compiler builds a fresh library, and concurrent processes never load a
half-written one. Callers keep a pure-Python path for machines without a compiler.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path

OPTIMISE = ("-O3", "-march=native", "-fno-math-errno", "-std=c++17", "-shared", "-fPIC")


def cache_dir() -> Path:
    """Where compiled libraries are kept: $DROPDAGGER_CACHE, else $XDG_CACHE_HOME/dropdagger, else ~/.cache."""
    root = os.environ.get("DROPDAGGER_CACHE") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "dropdagger"
    return Path(root) / "kernels"


@functools.cache
def compiler() -> str | None:
    """The C++ compiler ($CXX, else c++ or g++ on PATH), or None."""
    for name in (os.environ.get("CXX"), "c++", "g++"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@functools.cache
def _compiler_version(cxx: str) -> str:
    return subprocess.run([cxx, "--version"], capture_output=True, text=True, check=False).stdout


def build(source: Path, flags: Sequence[str] = OPTIMISE, defines: Sequence[str] = ()) -> ctypes.CDLL:
    """The shared library of `source` built with `flags` and `defines` (cached by their hash).

    Raises:
      RuntimeError: where no compiler is found or the source does not compile.
    """
    cxx = compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler found (set CXX, or install g++)")
    text = Path(source).read_text()
    digest = hashlib.sha256("\0".join([text, *flags, *defines, _compiler_version(cxx)]).encode()).hexdigest()
    path = cache_dir() / f"{Path(source).stem}_{digest[:20]}.so"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
            built = Path(tmp) / path.name
            result = subprocess.run([cxx, *flags, *defines, str(source), "-o", str(built)],
                                    capture_output=True, text=True, check=False)
            if result.returncode != 0:
                raise RuntimeError(f"compiling {source} failed:\n{result.stderr[-2000:]}")
            os.replace(built, path)  # atomic: concurrent processes never load a half-written file
    return ctypes.CDLL(str(path))


def enabled() -> bool:
    """False where $DROPDAGGER_COMPILED is 0: every compiled part then runs its Python or torch twin."""
    return os.environ.get("DROPDAGGER_COMPILED", "1") != "0"


def optional(source: Path, flags: Sequence[str], what: str) -> ctypes.CDLL | None:
    """`build(source, flags)`, or None (with a warning naming `what` runs slower instead) where
    no compiler is found or it fails; None without trying where compiled code is off (`enabled`)."""
    if not enabled():
        return None
    try:
        return build(source, flags)
    except (RuntimeError, OSError) as err:
        warnings.warn(f"{source.name} is unavailable ({err}); {what} runs in Python, slower", RuntimeWarning,
                      stacklevel=3)
        return None

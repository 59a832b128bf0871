"""Writing files so that a crash never leaves half of one."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path


def umask() -> int:
    """The process's umask (read without changing it where /proc allows, since changing it is
    process-wide)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, data: bytes) -> None:
    """Writes `data` to `path` through a unique temporary file in the same folder and a rename.

    The file gets the mode a plain `open` would give it (0666 less the umask), not the
    temporary file's private 0600.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~umask())
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def read_json(path: str | Path, advice: str, error: type[ValueError] = ValueError) -> dict:
    """The JSON object in `path`.

    Raises:
      `error` (a ValueError): for a file that cannot be read, is not JSON, nests too deeply
        to read, or holds something other than an object; naming the file, then `advice`.
    """
    try:
        data = json.loads(Path(path).read_text())
    except OSError as err:
        raise error(f"{path} cannot be read ({err.strerror or err}); {advice}") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise error(f"{path} is not valid JSON ({err}); {advice}") from err
    except RecursionError as err:
        raise error(f"{path} is not valid JSON for this package (nested too deeply); {advice}") from err
    if not isinstance(data, dict):
        raise error(f"{path} is not valid JSON for this package (a {type(data).__name__} where an object belongs); "
                    f"{advice}")
    return data

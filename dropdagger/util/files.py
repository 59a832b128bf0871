"""Writing files so that a crash never leaves half of one."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from collections.abc import Iterator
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
    with _replacing(Path(path)) as tmp, open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def atomic_savefig(figure: object, path: str | Path, **options: object) -> None:
    """`figure.savefig(path, **options)` through a temporary file and a rename, so a figure is
    whole or absent, never a truncated picture; the format is `path`'s suffix."""
    path = Path(path)
    options.setdefault("format", path.suffix.lstrip("."))
    with _replacing(path) as tmp:
        figure.savefig(tmp, **options)


@contextlib.contextmanager
def _replacing(path: Path) -> Iterator[Path]:
    """A temporary file beside `path` (mode 0666 less the umask) renamed onto it when the block
    ends, removed where it fails; an OSError names `path` and what to do."""
    try:
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        raise _named(err, path) from err
    tmp = Path(name)
    try:
        os.fchmod(fd, 0o666 & ~umask())
        os.close(fd)
        yield tmp
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(err, OSError) and err.errno is not None:
            raise _named(err, path) from err
        raise


def _named(err: OSError, path: Path) -> OSError:
    """`err` saying which file could not be written, and what to do about it."""
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return OSError(err.errno, f"cannot write {path}: {err.strerror or err} (the folder {path.parent} is not "
                                  "writable by you): choose another output folder, or ask its owner")
    return OSError(err.errno, f"cannot write {path}: {err.strerror or err} (a full disk or a file-size limit?); "
                              "what was written before is kept: free space and rerun the command")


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

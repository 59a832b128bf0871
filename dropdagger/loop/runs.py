"""A run's folder on disk: its identity, checkpoint and results table, kept consistent.

    config.json       the run's identity (task, rule and its settings, DAgger and novice
                      settings, seed, expert with its weights' checksum) and the version
    checkpoint.pt     the state after the last finished DAgger epoch (torch, weights only)
    checkpoint.sha256 the checkpoint's checksum (and the one of the checkpoint it replaces)
                      and the identity it belongs to
    results.csv       one row per finished epoch, regenerated from the checkpoint
    .lock             held while a process writes the folder

Every file is written to a temporary name in the folder and renamed into place, so a crash
leaves the previous version. The checksum file is written before the checkpoint and names
both the new checkpoint and the verified one it replaces, so a process killed between the two
renames leaves a pair that verifies (and resumes from the older state). A checkpoint is used
only if its checksum matches and it carries the folder's identity (the record itself, compared
field by field: the run's one hash names its folder, `presets.RunEntry.run_hash`); results.csv is
rewritten from the checkpoint whenever the folder is opened, so a deleted or truncated table is
repaired. Identities of every schema are compared as `identity.migrate` brings them to the
current one, so older folders resume, and carry the current identity from their next save on.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

from dropdagger.loop import identity as schema
from dropdagger.loop.identity import RECORD_KEYS, recorded_identity
from dropdagger.util.files import atomic_write, read_json
from dropdagger.util.tables import csv_text

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locking
    fcntl = None


class RunFolderError(ValueError):
    """A run folder that cannot be used: locked by another process, unwritable, or holding
    files of another configuration or a damaged checkpoint."""


def prepare_folder(out: Path) -> Path:
    """Creates `out` (and parents) and checks that it is a writable folder.

    Raises:
      RunFolderError: where `out` is a file, or cannot be created or written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunFolderError(f"output folder {out} is a file; choose a folder (--out)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write-test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise RunFolderError(f"cannot write to output folder {out}: {err.strerror or err}") from err
    return out


@contextlib.contextmanager
def folder_lock(folder: Path, wait: bool = False) -> Iterator[None]:
    """Holds `folder`'s exclusive lock (its `.lock` file) while open: with `wait`, waiting for
    another process to let go; else refusing at once.

    Raises:
      RunFolderError: without `wait`, where another process holds the lock.
    """
    with open(Path(folder) / ".lock", "a+") as handle:  # closing it releases the lock
        if fcntl is not None:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
            except OSError as err:
                raise RunFolderError(f"{folder} is being written by another process; wait for it to finish or "
                                     "choose another output folder") from err
        yield


def in_progress(folder: Path) -> bool:
    """Whether a process holds `folder`'s lock now (a run is writing it: its table is not final)."""
    path = Path(folder) / ".lock"
    if fcntl is None or not path.exists():
        return False
    with open(path) as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return True
    return False


class RunFolder:
    """One run's folder, locked while open (use as a context manager)."""

    def __init__(self, out: str | Path, identity: Mapping, run_hash: str = "") -> None:
        """`identity`: what the run's results depend on (`dagger.RunSpec.identity`); `run_hash`:
        the hash naming its folder, recorded in config.json for people and tools."""
        self.out = Path(out)
        self.identity = schema.migrate(json.loads(json.dumps(identity, default=str)))
        self.run_hash = run_hash
        self._recorded: dict | None = None  # what config.json records, once read
        self._lock = contextlib.ExitStack()
        self._verified: str | None = None  # checksum of the checkpoint on disk, once verified or written

    @classmethod
    def written(cls, out: str | Path) -> RunFolder:
        """The folder a run wrote, with the identity its config.json records (to read its
        checkpoint without opening it for writing).

        Raises:
          RunFolderError: where config.json cannot be read.
        """
        saved = read_json(Path(out) / "config.json", f"delete the folder {out} to rerun", RunFolderError)
        folder = cls(out, recorded_identity(saved))
        folder._recorded = saved
        return folder

    @property
    def checkpoint(self) -> Path:
        return self.out / "checkpoint.pt"

    def __enter__(self) -> RunFolder:
        prepare_folder(self.out)
        with contextlib.ExitStack() as stack:  # a refused identity lets go of the lock
            stack.enter_context(folder_lock(self.out))
            self._check_identity()
            self._lock = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        self._lock.close()  # releases the lock

    def _check_identity(self) -> None:
        config = self.out / "config.json"
        if config.exists():
            saved = read_json(config, f"delete the folder {self.out} to rerun", RunFolderError)
            try:
                recorded = schema.migrate(recorded_identity(saved), self.identity)
            except ValueError as err:
                raise RunFolderError(f"{config}: {err}") from err
            if recorded != self.identity:
                raise RunFolderError(
                    f"{self.out} holds results of another configuration ({config}); refusing to mix them with "
                    f"this one: choose another output folder")
            if schema.schema_of(saved) < schema.SCHEMA:  # recorded in the current schema from now on
                saved = {**self.identity, **{k: saved[k] for k in RECORD_KEYS if k in saved}}
                atomic_write(config, (json.dumps(saved, indent=2) + "\n").encode())
            self._recorded = saved
        else:
            from dropdagger import __version__

            body = {**self.identity, **({"run_hash": self.run_hash} if self.run_hash else {}), "version": __version__}
            atomic_write(config, (json.dumps(body, indent=2) + "\n").encode())

    def _owns(self, stamped: Mapping) -> bool:
        """Whether a checkpoint (or its checksum file) carrying `stamped` belongs to this folder
        (`identity.stamped`: the identity it names, of any schema)."""
        try:
            return schema.stamped(stamped, self._recorded, self.identity) == self.identity
        except ValueError:
            return False

    def load(self) -> dict | None:
        """The saved state, verified, or None where nothing was saved yet.

        Raises:
          RunFolderError: for a checkpoint that fails its checksum, cannot be read, or
            belongs to another configuration.
        """
        if not self.checkpoint.exists():
            return None
        sidecar = self.out / "checkpoint.sha256"
        data = self.checkpoint.read_bytes()
        record = read_json(sidecar, f"so {self.checkpoint} cannot be verified: delete it to recompute the run",
                           RunFolderError)
        digest = hashlib.sha256(data).hexdigest()
        if digest not in (record.get("sha256"), record.get("replaces")):
            raise RunFolderError(f"{self.checkpoint} is damaged (its checksum does not match {sidecar}); "
                                 f"delete it to recompute the run")
        if not self._owns(record):
            raise RunFolderError(f"{self.checkpoint} belongs to another configuration; delete it to recompute the run")
        import torch  # here, not at the top: reading a folder's tables needs no torch

        try:
            state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - torch raises many kinds for a bad file
            raise RunFolderError(f"cannot read {self.checkpoint} as plain tensors and data ({type(err).__name__}; "
                                 "pickled code is never loaded): delete it to recompute the run") from err
        if not isinstance(state, dict) or not self._owns(state):
            raise RunFolderError(f"{self.checkpoint} belongs to another configuration; delete it to recompute the run")
        self._verified = digest
        return state

    def save(self, state: dict, rows: Sequence[Mapping], columns: Sequence[str] = ()) -> None:
        """Saves the state (its checksum, then the checkpoint), then the results table."""
        import torch

        buffer = io.BytesIO()
        torch.save({**state, "identity": self.identity}, buffer)
        data = buffer.getvalue()
        digest = hashlib.sha256(data).hexdigest()
        sidecar = {"sha256": digest, "replaces": self._verified, "identity": self.identity}
        atomic_write(self.out / "checkpoint.sha256", (json.dumps(sidecar) + "\n").encode())
        atomic_write(self.checkpoint, data)
        self._verified = digest
        self.write_table(rows, columns)

    def write_table(self, rows: Sequence[Mapping], columns: Sequence[str] = ()) -> None:
        atomic_write(self.out / "results.csv", csv_text(rows, columns).encode())


@contextlib.contextmanager
def open_runs(folders: Sequence[RunFolder]) -> Iterator[Sequence[RunFolder]]:
    """Opens (and locks) several run folders, closing every one on the way out."""
    with contextlib.ExitStack() as stack:
        yield [stack.enter_context(folder) for folder in folders]

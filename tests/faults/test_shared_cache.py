"""The kernel cache as a shared lab meets it: another user's cache, a group's, one that cannot be
written, and a library copied in under another entry's name.

Another user is played by a forked child that drops root for an unused uid and gid (no account
is needed for that); the child imports nothing new, so it needs no access to the interpreter's
files. Skipped where the tests do not run as root.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from dropdagger.tasks import compiled

FLAGS = ("-O1", "-shared", "-fPIC")
SOURCE = 'extern "C" int answer() { return 42; }\n'
OTHER_UID = OTHER_GID = 48_213  # no account: only a number the kernel checks permissions by

needs_compiler = pytest.mark.skipif(compiled.compiler() is None, reason="no C++ compiler")
needs_root = pytest.mark.skipif(not hasattr(os, "getuid") or os.getuid() != 0,
                                reason="another user is played by dropping root privileges")


@pytest.fixture
def lab() -> Iterator[Path]:
    """A folder every user may enter (pytest's tmp_path is private to root), removed after."""
    folder = Path(tempfile.mkdtemp(prefix="dropdagger-lab-"))
    folder.chmod(0o755)
    (folder / "tiny.cpp").write_text(SOURCE)
    (folder / "tiny.cpp").chmod(0o644)
    yield folder
    shutil.rmtree(folder, ignore_errors=True)
    shutil.rmtree(Path(tempfile.gettempdir()) / f"dropdagger-{OTHER_UID}", ignore_errors=True)


def as_other_user(work: Callable[[], str], groups: tuple[int, ...] = ()) -> str:
    """Runs `work` in a forked child as OTHER_UID (in `groups` too) and returns what it returned,
    or raises with the child's error."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report, never return into pytest
        os.close(read)
        try:
            os.setgroups(list(groups))
            os.setgid(OTHER_GID)
            os.setuid(OTHER_UID)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                out = "ok " + work() + "".join(f"\nwarning: {w.message}" for w in caught)
        except BaseException as err:  # noqa: BLE001 - every failure goes back to the parent
            out = f"error {type(err).__name__}: {err}"
        os.write(write, out.encode())
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as pipe:
        out = pipe.read()
    _, status = os.waitpid(pid, 0)
    if not out.startswith("ok "):
        raise AssertionError(f"as another user (wait status {status}): {out}")
    return out[3:]


def build_as_root(source: Path, umask: int = 0o022) -> Path:
    """Builds `source` in a subprocess (a library loaded here and then damaged by a test could
    kill this process with SIGBUS) and returns the library's path."""
    script = (f"from pathlib import Path; from dropdagger.tasks import compiled; s = Path({str(source)!r}); "
              f"assert compiled.build(s, {FLAGS!r}).answer() == 42; print(compiled.entry(s, {FLAGS!r}))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, umask=umask,
                          check=False)
    assert done.returncode == 0, done.stderr
    return Path(done.stdout.split()[-1])


def _fresh_cache_state() -> None:
    compiled._warn_fallback.cache_clear()


def _build(source: Path) -> str:
    _fresh_cache_state()
    lib = compiled.build(source, FLAGS)
    return f"{lib.answer()} {compiled.entry(source, FLAGS)}"


@needs_compiler
@needs_root
def test_another_users_read_only_cache_is_loaded_as_it_is(lab: Path, monkeypatch) -> None:
    monkeypatch.setenv("DROPDAGGER_CACHE", str(lab / "cache"))
    source = lab / "tiny.cpp"
    built = build_as_root(source)  # 0755 folder, 0644 files
    before = built.stat().st_mtime_ns
    out = as_other_user(lambda: _build(source))
    assert out.splitlines()[0] == f"42 {built}" and "warning" not in out
    assert built.stat().st_mtime_ns == before


@needs_compiler
@needs_root
def test_what_an_unwritable_cache_lacks_is_built_into_ones_own_folder_with_one_warning(lab: Path, monkeypatch) -> None:
    cache = lab / "cache"
    (cache / "kernels").mkdir(parents=True)
    cache.chmod(0o755)
    monkeypatch.setenv("DROPDAGGER_CACHE", str(cache))
    source = lab / "tiny.cpp"
    out = as_other_user(lambda: _build(source)).splitlines()
    answer, path = out[0].split()
    assert answer == "42" and Path(path).parent == Path(tempfile.gettempdir()) / f"dropdagger-{OTHER_UID}" / "kernels"
    (warning,) = [line for line in out if line.startswith("warning")]
    assert str(cache / "kernels") in warning and "not writable" in warning and str(Path(path).parent) in warning
    assert not list((cache / "kernels").iterdir()), "nothing is left in the cache one cannot write"


@needs_compiler
@needs_root
def test_a_group_shared_cache_serves_every_member(lab: Path, monkeypatch) -> None:
    cache = lab / "cache" / "kernels"
    cache.mkdir(parents=True)
    os.chown(cache, 0, OTHER_GID)
    cache.chmod(0o2775)  # group-writable, new files take its group
    monkeypatch.setenv("DROPDAGGER_CACHE", str(lab / "cache"))
    source = lab / "tiny.cpp"
    built = build_as_root(source, umask=0o022)  # without the cache's care, its files would be 0644
    for path in (built, built.with_suffix(".sha256"), built.with_suffix(".lock")):
        assert path.stat().st_mode & stat.S_IWGRP, f"{path.name} is not group-writable"
    with open(built, "r+b") as handle:  # damaged: the other member must rebuild it, under the lock
        handle.truncate(10)
    out = as_other_user(lambda: _build(source), groups=(OTHER_GID,))
    assert out.splitlines()[0] == f"42 {built}" and "warning" not in out
    assert built.stat().st_uid == OTHER_UID


@needs_compiler
def test_a_library_copied_in_under_another_entrys_name_is_not_loaded(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("DROPDAGGER_CACHE", str(tmp_path / "cache"))
    source = tmp_path / "tiny.cpp"
    source.write_text(SOURCE)
    here = compiled.library_path(source, FLAGS)
    compiled.build(source, FLAGS)
    other = here.with_name("tiny_" + "0" * 20 + ".so")  # another CPU's entry, copied with its sidecar
    shutil.copy(here, other)
    shutil.copy(here.with_suffix(".sha256"), other.with_suffix(".sha256"))
    assert compiled._verified(here) and not compiled._verified(other)


@needs_compiler
def test_a_cache_that_is_a_file_falls_back_with_one_warning(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "cache").write_text("not a folder")
    monkeypatch.setenv("DROPDAGGER_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled, "fallback_dir", lambda: tmp_path / "mine" / "kernels")
    _fresh_cache_state()
    source = tmp_path / "tiny.cpp"
    source.write_text(SOURCE)
    with pytest.warns(RuntimeWarning, match="cannot be written") as caught:
        assert compiled.build(source, FLAGS).answer() == 42
        assert compiled.build(source, FLAGS).answer() == 42
    assert len(caught) == 1 and str(tmp_path / "cache") in str(caught[0].message)
    assert compiled.entry(source, FLAGS).parent == tmp_path / "mine" / "kernels"


@needs_root
def test_a_figure_into_another_users_folder_names_the_folder(lab: Path) -> None:
    """`plot` (any atomic write) into a folder one cannot write: one error naming the file and the
    folder, not the hidden temporary file it would have written first."""
    from dropdagger.util.files import atomic_write

    folder = lab / "figures"
    folder.mkdir(mode=0o755)

    def write() -> str:
        try:
            atomic_write(folder / "fig5.png", b"png")
        except OSError as err:
            return str(err)
        return "written"

    said = as_other_user(write)
    assert said.startswith(f"[Errno 13] cannot write {folder / 'fig5.png'}: Permission denied (the folder {folder} "
                           "is not writable by you)"), said
    assert ".tmp" not in said and not any(folder.iterdir())


@pytest.mark.parametrize("ours", [True, False])
def test_no_writable_home_gives_matplotlib_a_folder_of_ones_own(tmp_path: Path, ours: bool) -> None:
    """HOME naming a file (as an unwritable home): importing the figures' modules points
    matplotlib at this user's folder under the temporary directory, so it prints no warning."""
    import subprocess
    import sys

    home = tmp_path / "home"
    home.write_text("")
    env = {k: v for k, v in os.environ.items() if k not in ("MPLCONFIGDIR", "XDG_CONFIG_HOME", "XDG_CACHE_HOME")}
    code = "import dropdagger.results.plotting" if ours else "import matplotlib.pyplot"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**env, "HOME": str(home)},
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert ("temporary cache directory" in result.stderr) is not ours, result.stderr

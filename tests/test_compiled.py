"""The compiled-library cache: keys that name the CPU, checksums, rebuilds, locked builds,
and machines without a compiler. Loads of damaged files run in subprocesses (a truncated
library loaded in this process could kill it with SIGBUS)."""

from __future__ import annotations

import os
import platform
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from dropdagger.tasks import compiled

needs_compiler = pytest.mark.skipif(compiled.compiler() is None, reason="no C++ compiler")

SOURCE = 'extern "C" int answer() { return 42; }\n'


def _source(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.cpp"
    path.write_text(SOURCE)
    return path


def _load(source: Path, cache: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    """Builds (or loads) `source` in a fresh process with the cache at `cache`; prints the answer and path."""
    script = textwrap.dedent(f"""
        from pathlib import Path
        from dropdagger.tasks import compiled
        lib = compiled.build(Path({str(source)!r}), ("-O1", "-shared", "-fPIC"))
        print(lib.answer(), compiled.library_path(Path({str(source)!r}), ("-O1", "-shared", "-fPIC")))
    """)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "DROPDAGGER_CACHE": str(cache), **(env or {})})


def _built(cache: Path) -> list[Path]:
    return sorted((cache / "kernels").glob("*.so"))


@needs_compiler
def test_truncated_library_is_rebuilt_not_loaded(tmp_path: Path) -> None:
    source, cache = _source(tmp_path), tmp_path / "cache"
    first = _load(source, cache)
    assert first.returncode == 0, first.stderr
    answer, path = first.stdout.split()
    path = Path(path)
    assert answer == "42" and path.with_suffix(".sha256").exists()
    size = path.stat().st_size
    with open(path, "r+b") as handle:  # a crash or a full disk right after the first build
        handle.truncate(size // 2)
    again = _load(source, cache)
    assert again.returncode == 0, f"exit {again.returncode}: {again.stderr}"  # not -SIGBUS
    assert again.stdout.split()[0] == "42" and path.stat().st_size == size
    path.with_suffix(".sha256").unlink()  # a library without its checksum is not trusted either
    assert _load(source, cache).stdout.split()[0] == "42" and path.with_suffix(".sha256").exists()


@needs_compiler
def test_library_that_does_not_load_is_rebuilt(tmp_path: Path) -> None:
    source, cache = _source(tmp_path), tmp_path / "cache"
    path = Path(_load(source, cache).stdout.split()[1])
    path.write_bytes(b"not a shared library")
    path.with_suffix(".sha256").write_text(f"{compiled._sha256(path)}  {path.name}\n")  # checks, but fails to load
    result = _load(source, cache)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[0] == "42"


@needs_compiler
def test_the_key_names_the_resolved_cpu_not_the_flag(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = compiled.resolved_target(compiled.compiler())
    assert target.split()[0] == platform.machine()
    if compiled.X86:
        assert "-march=native" not in target and "-march=" in target  # what native means on this CPU
        assert "sse2" in compiled.features()
    source, cache = _source(tmp_path), tmp_path / "cache"
    monkeypatch.setenv("DROPDAGGER_CACHE", str(cache))
    flags = ("-O1", "-shared", "-fPIC")
    here = compiled.library_path(source, flags)
    assert compiled.build(source, flags).answer() == 42
    # The same cache seen from another CPU (or another ABI of the package): another entry.
    monkeypatch.setattr(compiled, "resolved_target", lambda cxx, flags=(): "x86_64 -march=another-cpu")
    there = compiled.library_path(source, flags)
    assert there != here
    assert compiled.build(source, flags).answer() == 42
    assert _built(cache) == sorted([here, there])
    monkeypatch.undo()
    monkeypatch.setattr(compiled, "ABI", compiled.ABI + 1)
    assert compiled.library_path(source, flags) != here


@needs_compiler
def test_concurrent_first_builds_compile_once(tmp_path: Path) -> None:
    source, cache, log = _source(tmp_path), tmp_path / "cache", tmp_path / "compiles.log"
    wrapper = tmp_path / "logging-c++"
    wrapper.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        case " $* " in *" -o "*) echo compile >> {log}; sleep 1;; esac
        exec {compiled.compiler()} "$@"
    """))
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    script = (f"from pathlib import Path; from dropdagger.tasks import compiled; "
              f"print(compiled.build(Path({str(source)!r}), ('-O1', '-shared', '-fPIC')).answer())")
    env = {**os.environ, "DROPDAGGER_CACHE": str(cache), "CXX": str(wrapper)}
    processes = [subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outputs = [p.communicate(timeout=120) for p in processes]
    assert [p.returncode for p in processes] == [0, 0], outputs
    assert [out.strip() for out, _ in outputs] == ["42", "42"]
    assert log.read_text().split() == ["compile"]
    assert len(_built(cache)) == 1


def _without_compiler(tmp_path: Path) -> dict:
    """An environment where no C++ compiler can be found: CXX names nothing, PATH holds no c++."""
    empty = tmp_path / "bin"
    empty.mkdir(exist_ok=True)
    return {**os.environ, "CXX": "no-such-compiler", "PATH": str(empty), "DROPDAGGER_CACHE": str(tmp_path / "cache")}


@pytest.mark.compiled
def test_without_a_compiler_everything_runs_in_python_and_torch(tmp_path: Path) -> None:
    script = textwrap.dedent("""
        import warnings
        from pathlib import Path
        from dropdagger.tasks import compiled
        from dropdagger.novice import NoviceConfig, native, training
        assert compiled.compiler() is None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert compiled.optional(Path("tiny.cpp"), compiled.OPTIMISE, "the test") is None
            assert not native.available() and not training.preferred()
        assert training.trainer_for(NoviceConfig()) == "torch"
        print(len(caught), "; ".join(str(w.message) for w in caught))
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                            env=_without_compiler(tmp_path), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("2 ") and "no C++ compiler found" in result.stdout


def test_compiled_tests_skip_without_a_compiler(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__, "-k",
                             "truncated or concurrent or resolved_cpu"], capture_output=True, text=True, timeout=300,
                            env=_without_compiler(tmp_path), cwd=Path(__file__).resolve().parents[1])
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "3 skipped" in result.stdout and "failed" not in result.stdout

"""The package's shape, as docs/architecture.md states it: the task layer stands alone, and no
module or function outgrows what a reader takes in at once."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted([*(ROOT / "dropdagger").rglob("*.py"), *(ROOT / "tasks").rglob("*.py")])
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 450, 60


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted((ROOT / "tasks").glob("*.py")), ids=lambda p: p.name)
def test_the_task_layer_imports_nothing_else_of_dropdagger(path: Path) -> None:
    outside = {name for name in _imports(path)
               if name.split(".")[0] == "dropdagger" and not name.startswith("dropdagger.tasks")}
    assert not outside, f"{path.name} imports {sorted(outside)}"


def test_no_module_or_function_is_over_the_size_limits() -> None:
    too_long = []
    for path in SOURCES:
        text = path.read_text()
        if len(text.splitlines()) > MAX_MODULE_LINES:
            too_long.append(f"{path.relative_to(ROOT)}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    too_long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {length} lines")
    assert not too_long, too_long


def test_the_checker_finds_what_it_looks_for(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("from dropdagger import rules\nimport dropdagger.tasks.base\n")
    assert _imports(module) == {"dropdagger", "dropdagger.tasks.base"}


def test_the_text_reports_do_without_matplotlib() -> None:
    import subprocess
    import sys

    code = ("import sys; import dropdagger.report, dropdagger.claims, dropdagger.seeds, dropdagger.tradeoff; "
            "print('matplotlib' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert result.stdout.strip() == "False"


def test_a_run_builds_the_environments_it_steps_and_one_that_checks_its_parameters(tmp_path: Path, monkeypatch) -> None:
    from dropdagger import cli, environments
    from dropdagger import tasks as task_package
    from dropdagger.tasks import suite

    monkeypatch.setattr(environments, "_FACTORIES", {})
    built = []
    real = suite.load

    def counting(*args, **kwargs):
        built.append(args[:2])
        return real(*args, **kwargs)

    monkeypatch.setattr(suite, "load", counting)
    monkeypatch.setattr(task_package, "load", counting)
    cli.main(["run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--quick", "--episodes", "4",
              "--eval-episodes", "4", "--epochs", "1", "--out", str(tmp_path), "--quiet"])
    assert len(built) == 4 + 1  # the batch of 4 it steps, and the probe that checked the task's parameters

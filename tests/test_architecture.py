"""The package's shape, as docs/architecture.md states it: every module imports only its own
layer and the layers above it (the task layer stands alone), and no module or function
outgrows what a reader takes in at once."""

from __future__ import annotations

import ast
import re
from collections.abc import Collection
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted([*(ROOT / "dropdagger").rglob("*.py"), *(ROOT / "tasks").rglob("*.py")])
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 450, 60


LAYERS_DOC = ROOT / "docs" / "architecture.md"


def module_name(path: Path) -> str:
    """The dotted name a source file imports as (tasks/ installs as dropdagger.tasks)."""
    rel = path.relative_to(ROOT)
    parts = ["dropdagger", *rel.parts] if rel.parts[0] == "tasks" else list(rel.parts)
    parts[-1] = parts[-1].removesuffix(".py")
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in SOURCES}


def _imports(path: Path, modules: Collection[str] = (), text: str | None = None) -> set[str]:
    """Every module `path` imports anywhere in it (function-local imports too, relative ones
    resolved, ``importlib.import_module("...")`` of a literal name): ``from package import name``
    counts as the module package.name where that is one of `modules`, else as package."""
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text() if text is None else text)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join([*parts[:len(parts) - node.level + 1], *([node.module] if node.module else [])])
            for alias in node.names:
                names.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            names.add(node.args[0].value)
    return names


def layers() -> list[tuple[str, list[str]]]:
    """docs/architecture.md's "Layers" table, top first: (layer, its modules' dotted names)."""
    section = LAYERS_DOC.read_text().split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| layer |")]
    table = []
    for row in rows:
        layer, cell = [c.strip() for c in row.strip("|").split("|")[:2]]
        package, names = "dropdagger", []
        for token in re.findall(r"`([^`]+)`", cell):
            if token.endswith("/"):
                package = "dropdagger." + token.rstrip("/")
            else:
                names.append(package if token == "__init__" else f"{package}.{token}")
        table.append((layer, names))
    return table


def test_every_module_is_in_the_layers_table_once() -> None:
    listed = [name for _, names in layers() for name in names]
    assert len(layers()) >= 8, "the Layers table of docs/architecture.md was not found"
    assert sorted(set(MODULES) - set(listed)) == [], "modules missing from the Layers table"
    assert sorted(set(listed) - set(MODULES)) == [], "the Layers table names modules that do not exist"
    assert sorted({n for n in listed if listed.count(n) > 1}) == [], "modules listed twice"


def test_each_module_imports_only_its_own_layer_and_the_layers_above() -> None:
    level = {name: (i, layer) for i, (layer, names) in enumerate(layers()) for name in names}
    wrong = []
    for name, path in sorted(MODULES.items()):
        for imported in sorted(_imports(path, MODULES)):
            if imported in level and name in level and level[imported][0] > level[name][0]:
                wrong.append(f"{name} ({level[name][1]}) imports {imported} ({level[imported][1]})")
    assert not wrong, wrong


@pytest.mark.parametrize("path", sorted((ROOT / "tasks").glob("*.py")), ids=lambda p: p.name)
def test_the_task_layer_imports_nothing_else_of_dropdagger(path: Path) -> None:
    outside = {name for name in _imports(path, MODULES)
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


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The modules of `graph` (module -> the package modules it imports) that lie on a circle,
    one sorted list per strongly connected group of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for other in graph[module]:
            if other not in index:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in stack:
                low[module] = min(low[module], index[other])
        if low[module] == index[module]:
            group = []
            while not group or group[-1] != module:
                group.append(stack.pop())
            if len(group) > 1:
                circles.append(sorted(group))

    for module in graph:
        if module not in index:
            visit(module)
    return circles


def test_no_import_circle() -> None:
    """Function-local imports count: a circle held together by a late import is still one."""
    graph = {name: {m for m in _imports(path, MODULES) if m in MODULES and m != name} for name, path in MODULES.items()}
    assert import_circles(graph) == []
    assert import_circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


UPSTREAM_PRIVATE = {"_step_limit", "_n_sub_steps",  # dm_control's control.Environment
                    "_bit_generator",  # numpy's RandomState (the compiled normals draw from its MT19937)
                    "_replace",  # a namedtuple's (dm_env.TimeStep)
                    "_checked"}  # super()'s: BatchEnvironment's own check, in the same module


def test_the_batch_reads_what_the_tasks_offer_publicly() -> None:
    """tasks/batch.py reads the package's tasks and physics through their public names (noise
    streams, outcomes, kernel addresses, sensor slices); the private names it reads are upstream's."""
    tree = ast.parse((ROOT / "tasks" / "batch.py").read_text())
    private = {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute) and node.attr.startswith("_")
               and not node.attr.startswith("__") and not (isinstance(node.value, ast.Name) and node.value.id == "self")}
    assert private <= UPSTREAM_PRIVATE, sorted(private - UPSTREAM_PRIVATE)
    defined = {node.attr for path in (ROOT / "tasks").glob("*.py") if path.name != "batch.py"
               for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.Attribute)
               and isinstance(node.ctx, ast.Store)}
    assert not (UPSTREAM_PRIVATE - {"_checked"}) & defined  # none of them is a name the tasks define


def test_the_checker_finds_what_it_looks_for() -> None:
    module = ROOT / "dropdagger" / "experts" / "m.py"  # never written: its text is given
    text = ("from dropdagger import rules\nimport dropdagger.tasks.base\nfrom . import base\nfrom ..util.tables import x\n"
            "def f():\n    from dropdagger.results.plotting import plot_results\n    importlib.import_module('dropdagger.cli')\n")
    assert _imports(module, MODULES, text) == {"dropdagger.rules", "dropdagger.tasks.base", "dropdagger.experts.base",
                                         "dropdagger.util.tables", "dropdagger.results.plotting", "dropdagger.cli"}
    assert module_name(ROOT / "tasks" / "__init__.py") == "dropdagger.tasks"
    assert module_name(ROOT / "dropdagger" / "novice" / "protocol.py") == "dropdagger.novice.protocol"


def test_the_text_reports_do_without_matplotlib() -> None:
    import subprocess
    import sys

    code = ("import sys; import dropdagger.results.report, dropdagger.results.claims, dropdagger.results.seeds, dropdagger.results.tradeoff; "
            "print('matplotlib' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert result.stdout.strip() == "False"


def test_a_run_builds_the_environments_it_steps_and_one_that_checks_its_parameters(tmp_path: Path, monkeypatch) -> None:
    from dm_control.rl import control

    from dropdagger import cli
    from dropdagger.loop import environments

    monkeypatch.setattr(environments, "_FACTORIES", {})
    built = []
    real = control.Environment.__init__

    def counting(self, *args, **kwargs):  # every dm_control environment, however it is made
        built.append(type(self).__name__)
        real(self, *args, **kwargs)

    monkeypatch.setattr(control.Environment, "__init__", counting)
    cli.main(["run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--quick", "--episodes", "4",
              "--eval-episodes", "4", "--epochs", "1", "--out", str(tmp_path), "--quiet"])
    assert len(built) == 4 + 1  # the batch of 4 it steps, and the probe that checked the task's parameters


def test_each_folder_holds_one_layer() -> None:
    """The tree shows the layers: every module of a folder of the package is in one layer."""
    level = {name: layer for layer, names in layers() for name in names}
    folders: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        folders.setdefault(package, set()).add(level.get(name, "?"))
    mixed = {folder: sorted(found) for folder, found in folders.items() if len(found) > 1}
    assert not mixed, mixed


def test_the_flat_paths_of_earlier_versions_import_the_same_modules() -> None:
    import importlib

    import dropdagger

    for old, new in dropdagger.MOVED.items():
        assert f"dropdagger.{new}" in MODULES, new
        moved = importlib.import_module(f"dropdagger.{old}")
        assert moved is importlib.import_module(f"dropdagger.{new}") and moved.__spec__.name == f"dropdagger.{new}"


def test_the_package_imports_its_modules_by_their_folders_paths() -> None:
    import dropdagger

    flat = {f"dropdagger.{old}" for old in dropdagger.MOVED}
    found = sorted(f"{name} imports {imported}" for name, path in MODULES.items()
                   for imported in _imports(path, MODULES | dict.fromkeys(flat)) if imported in flat)
    assert not found, found

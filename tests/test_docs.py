"""The docs cannot drift from the code: every code name they cite resolves, and every recipe of
docs/architecture.md's "Where to add things" runs as written."""

from __future__ import annotations

import dataclasses
import gc
import importlib
import pkgutil
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]
DOTTED = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+")
FILE_SUFFIXES = {"csv", "pkl", "json", "xml", "pt", "zip", "py", "md", "toml", "cpp", "sh", "sha256", "txt", "png",
                 "ipynb", "parquet", "yml", "yaml", "gif", "mp4", "so", "cfg", "lock"}
"""A cited name ending in one of these is a file (`results.csv`, `room.cpp`), not a Python name."""
EXTERNAL = {"torch": "torch", "nn": "torch.nn", "numpy": "numpy", "np": "numpy", "time": "time",
            "dm_control": "dm_control", "dm_env": "dm_env", "mujoco": "mujoco", "pymunk": "pymunk",
            "control": "dm_control.rl.control", "base": "dm_control.suite.base", "RandomState": "numpy.random.RandomState",
            "Space": "pymunk.Space", "Body": "pymunk.Body", "Physics": "dm_control.mujoco.Physics",
            "MjModel": "mujoco.MjModel", "MjData": "mujoco.MjData"}
"""Short names the docs use for upstream modules and classes, as their own docs do (`control.Environment`)."""
INSTANCES = ("env", "physics", "named", "model", "space", "q", "expert", "Space", "Body", "Physics")
"""Names the docs use for live objects (`env.task.expert_keys`, `physics.model.ptr`, a rule's query `q`),
resolved on real ones or their classes; upstream classes' private attributes set on their
instances (`Space._space`, `Physics._warnings`) are resolved on instances too."""


def cited(text: str) -> set[str]:
    """Every dotted name in an inline code span of `text` (code blocks are run elsewhere): a whole
    span (`rules.DecisionRule`) or the callee of a call (`tasks.load(domain, ...)`)."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    names = set()
    for span in re.findall(r"`([^`\n]+)`", text):
        match = DOTTED.match(span)
        if match and (match.end() == len(span) or span[match.end()] == "(" or span[match.end():] == "()"):
            names.add(match.group())
    return {n for n in names if n.rsplit(".", 1)[1] not in FILE_SUFFIXES}


def _modules() -> dict[str, object]:
    """The package's modules by dotted name (the tasks under `dropdagger.tasks`)."""
    import dropdagger
    from dropdagger import tasks  # installed from its own folder, so not found under dropdagger's path

    found = {"dropdagger": dropdagger, "dropdagger.tasks": tasks}
    for package in (dropdagger, tasks):
        for info in pkgutil.walk_packages(package.__path__, f"{package.__name__}."):
            if not info.name.endswith("__main__"):
                found[info.name] = importlib.import_module(info.name)
    for old, new in dropdagger.MOVED.items():  # the flat paths of earlier versions, which the docs may cite
        found[f"dropdagger.{old}"] = importlib.import_module(f"dropdagger.{old}")
    return found


def _instances() -> dict[str, list[object]]:
    import pymunk

    from dropdagger import tasks
    from dropdagger.rules.decisions import Query
    from dropdagger.experts.base import Expert

    room = tasks.load("dubins_room", "exit", task_kwargs={"random": 0})
    cheetah = tasks.load("half_cheetah", "run", task_kwargs={"random": 0})
    return {"env": [room, cheetah], "physics": [room.physics, cheetah.physics], "named": [room.physics.named],
            "model": [cheetah.physics.model], "space": [pymunk.Space], "q": [Query], "expert": [Expert],
            "Space": [pymunk.Space()], "Body": [pymunk.Body()], "Physics": [room.physics, cheetah.physics]}


def _has(obj: object, attr: str) -> tuple[bool, object]:
    """Whether `obj` has `attr`, counting dataclass fields and annotated class attributes."""
    if hasattr(obj, attr):
        return True, getattr(obj, attr)
    if dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)}:
        return True, None
    annotated = any(attr in getattr(k, "__annotations__", {}) for k in getattr(obj, "__mro__", ()))
    return annotated, None


def _walk(obj: object, attrs: list[str]) -> bool:
    for attr in attrs:
        ok, obj = _has(obj, attr)
        if not ok:
            return False
        if obj is None:
            return attr == attrs[-1]
    return True


def _groups() -> set[str]:
    """The entry-point groups the package's registries read (`dropdagger.novices`)."""
    from dropdagger import experts, rules
    from dropdagger.novice import custom
    from dropdagger.tasks import suite

    return {r.group for r in (rules.RULES, suite.DOMAINS, experts.EXPERTS, custom.MODULES)}


@pytest.fixture(scope="module")
def resolver():
    modules, instances, groups = _modules(), _instances(), _groups()
    roots: dict[str, list[object]] = {}
    for name, module in modules.items():  # `native.variant`, `novice.custom.MODULES`, `plugins.Registry`
        parts = name.split(".")
        for i in range(len(parts)):
            roots.setdefault(".".join(parts[i:]), []).append(module)
    for module in modules.values():  # `RunFolder.save`, `SamplingRule.confidence`
        for attr, value in vars(module).items():
            if isinstance(value, type) and getattr(value, "__module__", "").startswith(("dropdagger", "tasks")):
                roots.setdefault(attr, []).append(value)

    def resolves(name: str) -> bool:
        if name in groups:
            return True
        parts = name.split(".")
        for cut in range(len(parts) - 1, 0, -1):
            head, rest = ".".join(parts[:cut]), parts[cut:]
            candidates = list(roots.get(head, []))
            if head in EXTERNAL:
                candidates.append(_external(EXTERNAL[head]))
            elif parts[0] in EXTERNAL:  # `dm_control.suite.BENCHMARKING`, `torch.optim.Adam`
                candidates.append(_external(head, missing_ok=True))
            if cut == 1 and head in INSTANCES:
                candidates += instances[head]
            if any(c is not None and _walk(c, rest) for c in candidates):
                return True
        return False

    yield resolves
    instances.clear()  # the rooms' pymunk spaces are freed now, not at interpreter exit
    gc.collect()


def _external(path: str, missing_ok: bool = False) -> object:
    """An upstream module or class by its dotted path (None where `missing_ok` and it is not one)."""
    try:
        return importlib.import_module(path)
    except ImportError:
        module, _, attr = path.rpartition(".")
        try:
            return getattr(importlib.import_module(module), attr) if module else None
        except (ImportError, AttributeError):
            if missing_ok:
                return None
            raise


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_code_name_the_docs_cite_resolves(page: Path, resolver) -> None:
    names = cited(page.read_text())
    missing = sorted(n for n in names if not resolver(n))
    assert not missing, f"{page.relative_to(ROOT)} cites names the code lacks: {missing}"


def test_the_name_check_finds_what_it_looks_for(resolver) -> None:
    text = ("`rules.DecisionRule`, `tasks.load(domain, task)`, `rollout.EnvBatch.stepper`, `Expert.decide_from_samples`,"
            " `results.csv`, `--task`, `make test`, `dropdagger.novices`")
    assert cited(text) == {"rules.DecisionRule", "tasks.load", "rollout.EnvBatch.stepper", "Expert.decide_from_samples",
                           "dropdagger.novices"}
    assert [resolver(n) for n in sorted(cited(text))] == [False, True, False, True, True]
    assert resolver("env.task.expert_keys") and resolver("control.Environment") and not resolver("control.Nothing")


def _section(page: str, title: str) -> str:
    text = (ROOT / page).read_text()
    start = text.index(f"## {title}")
    end = text.find("\n## ", start + 1)
    return text[start:end if end >= 0 else None]


def test_every_recipe_of_the_architecture_page_runs_as_written(monkeypatch, tmp_path: Path) -> None:
    from dropdagger import experts, rules
    from dropdagger.novice import custom
    from dropdagger.tasks import suite

    for registry in (suite.DOMAINS, experts.EXPERTS, rules.RULES, custom.MODULES):  # registrations end with the test
        monkeypatch.setattr(registry, "_items", dict(registry._items))
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", _section("docs/architecture.md", "Where to add things"), flags=re.S)
    assert len(blocks) >= 6  # a rule, a task, an expert, a novice network, all in the loop, a gymnasium task
    namespace: dict = {"__name__": "recipes"}
    for block in blocks:
        exec(compile(block, "docs/architecture.md", "exec", dont_inherit=True), namespace)  # noqa: S102
    run = namespace["records"]
    assert len(run) == 1 and run[0]["rule"] == "dropout_dagger"  # the gymnasium recipe, the last
    assert namespace["env"].task.random is not None and namespace["expert"].action_shape == (1,)


def test_a_task_factory_as_documented_works_under_every_name(tmp_path: Path, monkeypatch) -> None:
    """The tasks page's factory signature, `factory(random=None, **task_kwargs)`, is the one the
    loop calls: by a `module:factory` name (the command line's form) and as a Python callable."""
    from dropdagger.loop.environments import env_factory

    (tmp_path / "my_tasks.py").write_text(
        "from dropdagger.tasks import dubins_room\n\n"
        "def slow_exit(random=None, **task_kwargs):\n"
        "    return dubins_room.exit(speed=5.0, random=random, **task_kwargs)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import my_tasks

    for task in ("my_tasks:slow_exit", my_tasks.slow_exit):
        make = env_factory(task, {"sigma_2": 0.5} if isinstance(task, str) else None)
        first, again = make(3).reset(), make(3).reset()
        assert (first.observation["pose"] == again.observation["pose"]).all()
    assert "factory(random=None, **task_kwargs)" in " ".join((ROOT / "docs" / "tasks.md").read_text().split())


def test_the_pinned_column_of_the_upstream_table_is_pyprojects() -> None:
    """Each range the architecture page gives for a private interface is the one pyproject.toml declares."""
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    table = _section("docs/architecture.md", "Upstream internals relied on")
    ranges = re.findall(r"`([a-z][\w-]*[<>=][^`]*)`", table)
    assert len(ranges) >= 4
    for pin in ranges:
        assert pin in declared, f"docs/architecture.md gives {pin!r}; pyproject.toml declares {declared}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_picture_a_page_shows_is_laid_out_for_a_page(page: Path) -> None:
    """At most 2.5:1, so that at a page's width its labels stay legible (the figures are drawn
    two panels to a row: `plotting.page_axes`)."""
    from PIL import Image

    for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)", page.read_text()):
        path = (page.parent / target) if page.parent.name == "docs" else ROOT / target
        width, height = Image.open(path).size
        assert width / height <= 2.5, f"{page.name} shows {target} at {width}x{height} ({width / height:.1f}:1)"


def test_the_site_loads_nothing_from_the_network(tmp_path: Path) -> None:
    """mkdocs.yml names no remote script, stylesheet or font, and its hook copies MathJax (the
    component the pages load and its fonts) into the built site."""
    import importlib.util

    config = (ROOT / "mkdocs.yml").read_text()
    assert "font: false" in config and not re.search(r"^\s*-\s*https?://", config, flags=re.M)
    spec = importlib.util.spec_from_file_location("offline_math", ROOT / "scripts" / "mkdocs_offline_math.py")
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    assert "scripts/mkdocs_offline_math.py" in config and "javascripts/mathjax/tex-mml-chtml.js" in config
    hook.on_post_build({"site_dir": str(tmp_path)})
    served = tmp_path / "javascripts" / "mathjax"
    assert (served / "tex-mml-chtml.js").stat().st_size > 500_000
    assert any(served.glob("output/chtml/fonts/woff-v2/MathJax_Main-Regular.woff"))


def test_formulas_render_in_a_browser_with_the_network_off(tmp_path: Path) -> None:
    """A one-page site built with the docs' own math settings, opened from disk in Chromium with
    every non-file request refused: MathJax typesets the page's inline and display formulas."""
    import shutil
    import subprocess
    import sys

    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(chromium).exists():
        pytest.skip("no chromium (apt-get install chromium)")
    docs = tmp_path / "docs"
    (docs / "javascripts").mkdir(parents=True)
    shutil.copy(ROOT / "docs" / "javascripts" / "mathjax-config.js", docs / "javascripts")
    (docs / "index.md").write_text("# Math\n\nInline \\(\\hat p \\ge p\\) and displayed:\n\n"
                                   "\\[\\hat p = \\frac{1}{N} \\sum_j \\mathbf{1}\\{\\lVert a_j - a \\rVert \\le \\tau\\}\\]\n")
    settings = (ROOT / "mkdocs.yml").read_text()
    keep = [block for block in re.split(r"\n(?=\S)", settings) if block.split(":")[0] in
            ("theme", "markdown_extensions", "hooks", "extra_javascript")]
    settings = "\n".join(keep).replace("  - scripts/site_student_copies.py\n", "")  # this site has no notebooks
    (tmp_path / "mkdocs.yml").write_text(f"site_name: math\ndocs_dir: docs\n" + settings.replace(
        "scripts/mkdocs_offline_math.py", str(ROOT / "scripts" / "mkdocs_offline_math.py")) + "\n")
    built = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--quiet"], cwd=tmp_path, capture_output=True,
                           text=True, timeout=300, env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"})
    assert built.returncode == 0, built.stderr
    remote = []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        page = browser.new_page()
        page.route("**/*", lambda r: r.continue_() if r.request.url.startswith("file://") else
                   (remote.append(r.request.url), r.abort()))
        page.goto((tmp_path / "site" / "index.html").as_uri())
        page.wait_for_function("document.querySelectorAll('mjx-container').length >= 2", timeout=20_000)
        displayed = page.evaluate("document.querySelectorAll('mjx-container[display=\"true\"]').length")
        browser.close()
    assert displayed == 1 and not remote  # and the page asked the network for nothing

"""A course's own code from the command line: rules, tasks and experts named "module:attribute",
registered in Python, or installed with entry points (examples/coursework)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from dropdagger import tasks
from dropdagger import experts, rules
from dropdagger.loop import dagger
from dropdagger.presets import resolve, single_run

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "coursework"


def _cli(*args: str, pythonpath: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": f"{pythonpath}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "dropdagger.cli", *args], capture_output=True, text=True, env=env,
                          timeout=300)


QUICK = ("--epochs", "2", "--episodes", "2", "--train-epochs", "2", "--quiet")


def test_an_installed_package_is_found_by_its_entry_points(tmp_path: Path) -> None:
    target = tmp_path / "site"
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                              "--target", str(target), str(EXAMPLE)], capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr
    result = _cli("run", "--task", "hover/stay", "--rule", "close_enough", "--rule-param", "tolerance=0.1", *QUICK,
                  "--out", str(tmp_path / "out"), pythonpath=target)
    assert result.returncode == 0, result.stderr
    assert "epoch 1: safety" in result.stdout
    table = next((tmp_path / "out").rglob("results.csv")).read_text()
    assert "close_enough" in table
    helped = _cli("run", "--help", pythonpath=target)
    assert "close_enough" in helped.stdout
    bad = _cli("run", "--task", "hover/stay", "--rule", "nope", pythonpath=target)
    assert bad.returncode == 2 and "close_enough" in bad.stderr  # installed rules are among the valid ones


def test_module_names_work_without_installing(tmp_path: Path) -> None:
    result = _cli("run", "--task", "coursework.hover:stay", "--rule", "coursework.rules:CloseEnough", "--expert",
                  "coursework.hover:expert", *QUICK, "--out", str(tmp_path), pythonpath=EXAMPLE)
    assert result.returncode == 0, result.stderr
    assert not any(":" in p.name for p in tmp_path.rglob("*"))  # folder names stay portable
    bad = _cli("run", "--task", "coursework.hover:nothing", "--rule", "behavior_cloning", pythonpath=EXAMPLE)
    assert bad.returncode == 2 and "has no attribute 'nothing'" in bad.stderr


def test_module_names_from_the_current_folder_work_with_the_console_script(tmp_path: Path) -> None:
    """`dropdagger run` (the installed script, no PYTHONPATH) finds `module:attribute` names in its folder."""
    script = Path(sys.executable).parent / "dropdagger"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"OMP_NUM_THREADS": "1"}
    result = subprocess.run([str(script), "run", "--task", "coursework.hover:stay", "--rule",
                             "coursework.rules:CloseEnough", "--expert", "coursework.hover:expert", "--epochs", "1",
                             "--episodes", "1", "--train-epochs", "1", "--quiet", "--out", str(tmp_path)],
                            capture_output=True, text=True, env=env, cwd=EXAMPLE, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "epoch 0: safety" in result.stdout


def test_registering_in_python(monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLE))
    from coursework import hover
    from coursework.rules import CloseEnough

    from dropdagger.tasks import suite

    for registry in (suite.DOMAINS, experts.EXPERTS, rules.RULES):  # the registrations end with the test
        monkeypatch.setattr(registry, "_items", dict(registry._items))
    seen_before = tasks.ALL_TASKS  # read at access: a registration shows in later reads
    tasks.register("hover_here", hover)
    experts.register("hover_here", hover.expert)
    rules.register(CloseEnough)
    assert ("hover_here", "stay") in tasks.ALL_TASKS and ("hover_here", "stay") not in seen_before
    (entry,) = resolve(single_run("hover_here/stay", "close_enough", {"tolerance": 0.05},
                                  dagger={"epochs": 1, "episodes": 1, "eval_episodes": 1},
                                  novice={"train_epochs": 1}), [0])
    assert entry.rule_params == {"tolerance": 0.05}
    env = tasks.load("hover_here", "stay", task_kwargs={"random": 0})
    records = dagger.run("hover_here/stay", experts.load("hover_here", env=env), CloseEnough(0.05),
                         dagger.DaggerConfig(epochs=1, episodes=2, eval_episodes=2), seed=0)
    assert len(records) == 1 and records[0]["rule"] == "close_enough"
    with pytest.raises(ValueError, match="SUITE"):
        tasks.register("broken", object())
    with pytest.raises(ValueError, match="package's own"):
        tasks.register("dubins_room", hover)


def test_a_novice_network_of_ones_own(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLE))
    from dropdagger.novice import NoviceConfig

    config = dagger.DaggerConfig(epochs=2, episodes=3, eval_episodes=2,
                                 novice=NoviceConfig(module="coursework.novices:wide_net", train_epochs=3))
    expert = experts.load("dubins_room")
    first = dagger.run("dubins_room/exit", expert, rules.DropoutDAgger(), config, seed=0, out=tmp_path)
    assert [r["trainer"] for r in first] == ["module", "module"]
    assert 0 < first[1]["novice_fraction"] <= 1  # its dropout samples feed the rule
    again = dagger.run("dubins_room/exit", expert, rules.DropoutDAgger(), config, seed=0)
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("time_")} for r in rows]  # noqa: E731
    assert strip(first) == strip(again)  # reproducible
    loaded = dagger.load_run(tmp_path)["novice"]
    assert loaded.act(loaded.obs_mean[None].numpy()).shape == (1, 1)
    with pytest.raises(ValueError, match="module"):
        NoviceConfig(module="")
    from dropdagger.novice import custom

    with pytest.raises(ValueError, match="unknown novice module factory 'no_colon'"):
        custom.ModuleNovice(3, 1, NoviceConfig(module="no_colon"))
    monkeypatch.setattr(custom.MODULES, "_items", {})
    from coursework.novices import wide_net

    custom.register("wide", wide_net)  # a registered name works as the module's
    assert custom.ModuleNovice(3, 1, NoviceConfig(module="wide")).factory is wide_net


def test_both_kinds_of_novice_implement_the_novice_interface(monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLE))
    from dropdagger.novice import NoviceConfig, NovicePolicy, make_novice

    built_in = make_novice(4, 2, NoviceConfig())
    module = make_novice(4, 2, NoviceConfig(module="coursework.novices:wide_net"))
    assert isinstance(built_in, NovicePolicy) and isinstance(module, NovicePolicy)
    assert not isinstance(object(), NovicePolicy)


def test_one_registry_type_guards_its_builtins_and_names_what_it_knows() -> None:
    from dropdagger.tasks.plugins import Registry

    def positive(obj: object, name: str) -> int:
        if not isinstance(obj, int) or obj <= 0:
            raise ValueError(f"{name} must be a positive integer, got {obj!r}")
        return obj

    numbers = Registry("number", "dropdagger.no_such_group", positive, form=None)
    numbers.add("one", 1, builtin=True)
    numbers["two"] = 2
    assert numbers.lookup("two") == 2 and numbers.get("three") is None and sorted(numbers) == ["one", "two"]
    with pytest.raises(ValueError, match="package's own"):
        numbers.add("one", 11)
    with pytest.raises(ValueError, match="cannot be removed"):
        del numbers["one"]
    with pytest.raises(ValueError, match="number 'minus' must be a positive integer, got -1"):
        numbers.add("minus", -1)
    with pytest.raises(ValueError, match=r"unknown number 'three'; valid numbers: \['one', 'two'\]$"):
        numbers.lookup("three")
    del numbers["two"]
    assert numbers.names() == ["one"]

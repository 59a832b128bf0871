"""The command line: a quick run, and bad input refused with a non-zero exit before any work."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dropdagger.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_run_quick_writes_results(tmp_path: Path) -> None:
    result = _cli("run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--tau", "0.3", "--p", "0.6",
                  "--epochs", "2", "--episodes", "2", "--train-epochs", "2", "--out", str(tmp_path), "--quiet")
    assert result.returncode == 0, result.stderr
    tables = list(tmp_path.rglob("results.csv"))
    assert tables
    header = tables[0].read_text().splitlines()[0].split(",")
    for column in ("rule", "tau", "p", "dropout", "seed", "epoch", "safety_return", "learning_return",
                   "novice_fraction", "crashes", "dataset_size", "safety_return_std", "learning_return_std"):
        assert column in header


@pytest.mark.parametrize("args, message", [
    (["run", "--task", "dubins/exit", "--rule", "dropout_dagger"], "valid tasks"),
    (["run", "--task", "dubins_room/exit", "--rule", "dropout"], "valid rules"),
    (["run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--tau", "-1"], "tau"),
    (["run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--p", "2"], "p must"),
    (["run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--dropout", "1"], "dropout"),
    (["run", "--task", "dubins_room/exit", "--rule", "dropout_dagger", "--n-samples", "0"], "n"),
    (["run", "--task", "dubins_room/exit", "--rule", "vanilla_dagger", "--decay", "0"], "lambda"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--tau", "0.3"], "has no hyperparameters ['tau']"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--task-kwarg", "sigma_2=-1"], "sigma_2"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--seed", "-1"], "--seed"),
    (["reproduce", "fig7"], "valid"),
    (["reproduce", "fig5", "--workers", "0"], "workers"),
    (["reproduce", "fig5", "--set", "dagger.epochs=-3"], "epochs"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--epochs", "0"], "epochs"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--task-kwarg", "random=3"], "--seed"),
    (["run", "--task", "half_cheetah/run", "--rule", "behavior_cloning", "--task-kwarg", "frame_skip=3"],
     "frame_skip in [1, 5]"),
    (["reproduce", "fig5", "--set", "novice.foo=1"], "unknown novice settings ['foo']"),
    (["reproduce", "fig5", "--set", "foo=1"], "unknown setting"),
    (["reproduce", "fig5", "--seeds", "1", "1"], "distinct"),
    (["train-expert", "dubins_room"], "valid"),
    (["reproduce", "fig5", "--threads", "-3"], "threads must be an integer in [1, 1024], got -3"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--threads", "0"], "threads must be"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--train-steps", "5", "--train-epochs", "5"],
     "argument --train-epochs: not allowed with argument --train-steps"),
])
def test_bad_input_is_refused(tmp_path: Path, args: list[str], message: str) -> None:
    result = _cli(*args, "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert message in result.stderr.splitlines()[-1] and "Traceback" not in result.stderr, result.stderr
    assert not (tmp_path / "out" / "runs").exists()
    if args[0] == "reproduce":  # refused settings leave no folder behind
        assert not (tmp_path / "out").exists()


def test_plot_without_results_is_refused(tmp_path: Path) -> None:
    result = _cli("plot", str(tmp_path))
    assert result.returncode != 0 and "holds no results" in result.stderr


def test_plot_and_report_gather_run_outputs(tmp_path: Path) -> None:
    """A directory of `dropdagger run` outputs is plotted and reported like a reproduction."""
    for rule in ("behavior_cloning", "expert_labels_only"):
        result = _cli("run", "--task", "dubins_room/exit", "--rule", rule, "--epochs", "1", "--episodes", "2",
                      "--train-epochs", "1", "--out", str(tmp_path), "--quiet")
        assert result.returncode == 0, result.stderr
    report = _cli("report", str(tmp_path))
    assert report.returncode == 0, report.stderr
    assert "| BehaviorCloning |" in report.stdout and "| ExpertLabelsOnly |" in report.stdout
    assert _cli("plot", str(tmp_path)).returncode == 0
    assert (tmp_path / "figures" / "dubins_room-exit.pdf").exists()


def test_help_imports_nothing_heavy_and_shows_defaults_once() -> None:
    script = ("import sys, contextlib, io\nfrom dropdagger import cli\nout = io.StringIO()\n"
              "with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):\n    cli.main(['run', '--help'])\n"
              "heavy = [m for m in ('torch', 'mujoco', 'pymunk', 'dm_control') if m in sys.modules]\n"
              "print(heavy)\nprint(out.getvalue())")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("[]"), result.stdout.splitlines()[0]
    text = " ".join(result.stdout.split())
    assert "(default: None)" not in text and "library default" not in text
    assert "(default: results/run)" in text and "(default 0.05)" in text
    import dataclasses

    from dropdagger.loop.dagger import DaggerConfig
    from dropdagger.novice import NoviceConfig

    settings = [f.name for cls in (DaggerConfig, NoviceConfig) for f in dataclasses.fields(cls)
                if f.name not in ("novice", "task_kwargs")]
    missing = [name for name in settings if f"--{name.replace('_', '-')} " not in text]
    assert len(settings) >= 25 and missing == [], missing  # every setting, from the dataclasses


def test_every_setting_given_on_the_command_line_reaches_the_run(tmp_path: Path) -> None:
    result = _cli("run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--quick", "--hidden", "16", "8",
                  "--learning-rate", "0.002", "--betas", "0.8", "0.99", "--batch-size", "16", "--no-bootstrap",
                  "--no-dropout-inputs", "--eval-policy", "mean", "--epochs", "1", "--out", str(tmp_path), "--quiet")
    assert result.returncode == 0, result.stderr
    (config,) = tmp_path.rglob("config.json")
    recorded = json.loads(config.read_text())
    novice = json.dumps(recorded)
    for text in ('"hidden": [16, 8]', '"learning_rate": 0.002', '"betas": [0.8, 0.99]', '"batch_size": 16',
                 '"bootstrap": false', '"dropout_inputs": false', '"eval_policy": "mean"', '"epochs": 1'):
        assert text in novice, (text, recorded)


def test_the_help_lists_every_built_in_task_and_rule() -> None:
    from dropdagger import cli, rules, tasks

    built_in = [f"{d}/{t}" for d, t in tasks.ALL_TASKS if d in ("dubins_room", "half_cheetah")]
    assert list(cli.BUILTIN_TASKS) == built_in
    assert set(cli.BUILTIN_RULES) == {k for k, cls in rules.RULES.items() if cls.__module__.startswith("dropdagger.rules.")}


def test_slow_commands_say_what_they_do_on_stderr(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parent.parent
    table = root / "docs" / "results" / "sigma2_1"
    report = _cli("report", str(table))
    assert report.returncode == 0, report.stderr
    assert report.stderr.startswith(f"dropdagger report: reading {table}") and report.stdout.startswith("#")
    quiet = _cli("report", str(table), "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == "" and quiet.stdout == report.stdout


@pytest.mark.parametrize("command, kept", [
    (["train-expert", "half_cheetah"], "the last checkpoint (checkpoint.zip"),
    (["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning"], "finished DAgger epochs are kept"),
])
def test_an_interrupt_says_what_is_kept(monkeypatch, capsys, command: list[str], kept: str) -> None:
    from dropdagger import cli

    def interrupted(args) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, {"train-expert": "_train_expert", "run": "_run"}[command[0]], interrupted)
    with pytest.raises(SystemExit) as stop:
        cli.main(command)
    message = capsys.readouterr().err
    assert stop.value.code == 130 and kept in message and len(message.splitlines()) == 1


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_a_cuda_device_is_one_line(tmp_path: Path) -> None:
    result = _cli("run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--device", "cuda", "--out",
                  str(tmp_path / "out"))
    assert result.returncode == 2 and "no CUDA device" in result.stderr and len(result.stderr.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_plot_into_a_file_is_one_line(tmp_path: Path) -> None:
    from dropdagger.util.tables import write_csv

    write_csv(tmp_path / "results.csv", [{"figure": "fig5", "rule": "behavior_cloning", "dropout": 0.05, "seed": 0,
                                          "epoch": 0, "safety_return": 1.0, "learning_return": 1.0,
                                          "novice_fraction": 0.0}])
    (tmp_path / "reproduce.json").write_text("{}")
    (tmp_path / "taken").write_text("")
    result = _cli("plot", str(tmp_path), "--out", str(tmp_path / "taken"), "--quiet")  # no status line: the error alone
    assert result.returncode == 2 and result.stderr.splitlines() == [
        f"dropdagger plot: error: figure folder {tmp_path / 'taken'} is a file; choose a folder (--out)"]


HEAVY = ("torch", "mujoco", "dm_control", "pymunk")
IN_ONE_PROCESS = """
import contextlib, io, resource, sys
from dropdagger import cli
lines = []
for argv in {argvs!r}:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        cli.main(argv)
    lines.append(err.getvalue().strip())
usage = resource.getrusage(resource.RUSAGE_SELF)
print([m for m in {heavy!r} if m in sys.modules])
print(usage.ru_utime + usage.ru_stime)
print("\\n".join(lines))
"""


def _in_one_process(*argvs: list[str]) -> tuple[list[str], float, list[str]]:
    """Runs the commands in one fresh interpreter: the heavy modules it loaded, its CPU seconds
    (start-up included) and each command's stderr."""
    result = subprocess.run([sys.executable, "-c", IN_ONE_PROCESS.format(argvs=list(argvs), heavy=HEAVY)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    heavy, seconds, *lines = result.stdout.splitlines()
    return eval(heavy), float(seconds), lines  # noqa: S307 - our own script's list of names


def test_mistyped_names_are_refused_before_anything_heavy_loads() -> None:
    heavy, seconds, lines = _in_one_process(
        ["run", "--task", "nope/x", "--rule", "dropout_dagger", "--quick"],
        ["run", "--task", "dubins_room/nope", "--rule", "dropout_dagger"],
        ["run", "--task", "dubins_room/exit", "--rule", "dropout_dager"],
        ["run", "--task", "dubins_room/exit", "--rule", "behavior_cloning", "--expert", "my_expert"],
        ["reproduce", "fig7", "--quick"],
    )
    assert heavy == [] and seconds < 1.0, (heavy, seconds)
    assert lines[0] == ("dropdagger run: error: unknown task 'nope/x'; valid tasks: dubins_room/exit, "
                        "dubins_room/exit_discrete, half_cheetah/run, half_cheetah/run_noisy, or 'module:factory'")
    assert lines[1].startswith("dropdagger run: error: unknown task 'dubins_room/nope'; valid tasks: dubins_room/exit")
    assert lines[2].startswith("dropdagger run: error: unknown rule 'dropout_dager'; valid rules: ['behavior_cloning'")
    assert lines[3].startswith("dropdagger run: error: expert loader 'my_expert' is not of the form 'module:function'")
    assert lines[4].startswith("dropdagger reproduce: error: unknown figure 'fig7'; valid: ['fig3'")
    assert len(lines) == 5


SAME_WORDS = """
from dropdagger import presets, rules, tasks
from dropdagger.util import names
for early, late, bad in ((names.check_task, tasks.parse_task, "nope/x"), (names.check_rule, rules.RULES.lookup, "nope"),
                         (lambda name: names.check_presets([name]), presets.load_preset, "fig7")):
    said = []
    for check in (early, late):
        try:
            check(bad)
        except ValueError as err:
            said.append(str(err))
    print(len(said) == 2 and said[0] == said[1], said)
print(names.preset_names() == presets.preset_names())
"""


def test_the_early_checks_say_what_the_registries_say() -> None:
    """In a fresh process, where the registries hold only what is built in and installed."""
    result = subprocess.run([sys.executable, "-c", SAME_WORDS], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert [line.split()[0] for line in result.stdout.splitlines()] == ["True"] * 4, result.stdout


def test_report_and_plot_help_import_no_torch() -> None:
    results = Path(__file__).resolve().parent.parent / "docs" / "results"
    table, gates = str(results / "tradeoff_dubins"), str(results / "gates")  # gates: lines named by rule classes
    heavy, seconds, lines = _in_one_process(["report", table, "--quiet"], ["report", table, "--tradeoff", "--quiet"],
                                            ["report", table, "--per-seed", "--quiet"], ["report", gates, "--quiet"],
                                            ["plot", "--help"])
    assert heavy == [] and lines == [""] * 5, (heavy, lines)
    assert seconds < 2.0, seconds


FACTORIES = '''
from dropdagger import tasks

def raises(random):
    raise RuntimeError("no such room")

def seed_only(seed):
    return tasks.load("dubins_room", "exit", task_kwargs={"random": seed})

def not_an_env(random):
    return 42

class NotATask:
    pass

def short_room(random):
    return tasks.load("dubins_room", "exit", task_kwargs={"random": random, "time_limit": 2.0})

def cartpole(random):
    from dm_control.suite import cartpole
    return cartpole.swingup(random=random)
'''


@pytest.mark.parametrize("task, message", [
    ("my_tasks:raises", "task 'my_tasks:raises': calling factory(random=0) raised RuntimeError: no such room"),
    ("my_tasks:seed_only", "task factory 'my_tasks:seed_only' cannot be called as factory(random=seed)"),
    ("my_tasks:not_an_env", "task 'my_tasks:not_an_env' is not a task factory: called with random=0 it gave 42"),
    ("my_tasks:NotATask", "task factory 'my_tasks:NotATask' cannot be called as factory(random=seed)"),
    ("my_tasks:missing", "task 'my_tasks:missing': 'my_tasks' has no attribute 'missing'"),
])
def test_a_module_factory_that_is_no_task_is_one_line_naming_it(tmp_path: Path, task: str, message: str) -> None:
    (tmp_path / "my_tasks.py").write_text(FACTORIES)
    result = _cli("run", "--task", task, "--rule", "behavior_cloning", "--quick", "--out", str(tmp_path / "out"),
                  cwd=tmp_path)
    assert result.returncode == 2 and len(result.stderr.splitlines()) == 1, result.stderr
    assert result.stderr.startswith(f"dropdagger run: error: {message}"), result.stderr


def test_a_module_factory_task_is_labelled_by_the_expert_its_task_declares(tmp_path: Path) -> None:
    (tmp_path / "my_tasks.py").write_text(FACTORIES)
    run = _cli("run", "--task", "my_tasks:short_room", "--rule", "behavior_cloning", "--epochs", "1",
               "--episodes", "2", "--train-epochs", "1", "--out", str(tmp_path / "out"), "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert len(list((tmp_path / "out").rglob("results.csv"))) == 1
    none = _cli("run", "--task", "my_tasks:cartpole", "--rule", "behavior_cloning", "--quick",
                "--out", str(tmp_path / "out2"), cwd=tmp_path)
    assert none.returncode == 2 and "Traceback" not in none.stderr, none.stderr
    assert none.stderr.splitlines()[-1].startswith("dropdagger run: error: task 'my_tasks:cartpole' declares no expert "
                                  "(ImitationTask.expert): name a loader with --expert MODULE:FUNCTION"), none.stderr


def _screen(text: str) -> list[str]:
    """What a terminal shows of `text`: each line as its last carriage return left it."""
    return [line.rsplit("\r", 1)[-1] for line in text.split("\n")]


def test_a_run_shows_one_bar_with_what_runs_and_it_ends_once(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "dropdagger.cli", "run", "--task", "dubins_room/exit", "--rule",
                             "behavior_cloning", "--epochs", "2", "--episodes", "2", "--train-epochs", "1", "--out",
                             str(tmp_path)], capture_output=True, timeout=300)  # bytes: carriage returns kept
    stderr = result.stderr.decode()
    assert result.returncode == 0, stderr
    bars = [line for line in _screen(stderr) if "DAgger epochs" in line]
    assert len(bars) == 1 and "2/2" in bars[0] and "100%" in bars[0], stderr
    assert "run groups" not in stderr


def test_train_expert_says_how_its_steps_round_and_ends_with_the_path(tmp_path: Path) -> None:
    pytest.importorskip("sb3_contrib")
    result = _cli("train-expert", "half_cheetah", "--steps", "300", "--batch-steps", "250", "--n-envs", "2",
                  "--final-eval-episodes", "2", "--frame-skip", "1", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "TRPO learns in whole iterations of 250 steps (--batch-steps): --steps 300 trains 500" in result.stderr
    assert result.stdout.splitlines()[-1].startswith(f"{tmp_path / 'expert.pt'}: 500 steps; return ")  # after SB3's bar
    assert json.loads((tmp_path / "record.json").read_text())["steps"] == 500


@pytest.mark.parametrize("error", [TypeError("a bug"), KeyError("a bug")])
def test_a_bug_is_shown_whole_not_as_a_users_error(monkeypatch, error: Exception) -> None:
    """Only the library's own errors (ValueError and its kind, files, imports) are one line."""
    from dropdagger import cli

    def broken(args):
        raise error

    monkeypatch.setattr(cli, "_report", broken)
    with pytest.raises(type(error)):
        cli.main(["report", "anywhere"])

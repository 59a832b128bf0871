"""Nothing silently wrong, nothing lost: run folders, tables, presets and settings under faults
and bad input (docs: Results you can trust)."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from dropdagger import experiments, experts, rules
from dropdagger.loop import dagger
from dropdagger.results import plotting, report
from dropdagger.loop.dagger import DaggerConfig, RunSpec
from dropdagger.novice import NoviceConfig
from dropdagger.presets import load_preset, resolve
from dropdagger.loop.runs import RunFolder, RunFolderError
from dropdagger.util.tables import read_csv, read_results, write_csv

TASK = "dubins_room/exit"
TINY = DaggerConfig(epochs=2, episodes=2, eval_episodes=2, novice=NoviceConfig(train_epochs=1, hidden=(8,)))


@pytest.fixture(scope="module")
def expert():
    return experts.load("dubins_room")


def _metrics(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("time_")} for r in records]


def test_a_deleted_or_truncated_table_is_repaired(tmp_path: Path, expert) -> None:
    records = dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    table = tmp_path / "results.csv"
    text = table.read_text()
    table.write_text(text[: len(text) // 2])  # truncated
    assert _metrics(dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)) == _metrics(records)
    assert table.read_text() == text
    table.unlink()
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    assert table.read_text() == text


def test_a_damaged_checkpoint_is_refused_with_its_name(tmp_path: Path, expert) -> None:
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    checkpoint = tmp_path / "checkpoint.pt"
    data = bytearray(checkpoint.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one byte overwritten inside
    checkpoint.write_bytes(bytes(data))
    with pytest.raises(RunFolderError, match=r"checkpoint.pt is damaged"):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    checkpoint.write_bytes(b"random bytes")
    with pytest.raises(RunFolderError, match="checkpoint.pt"):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)


@pytest.mark.parametrize("fail_at", [0, 1, 2])
def test_a_save_interrupted_at_any_write_leaves_a_folder_that_verifies(tmp_path: Path, monkeypatch, fail_at: int) -> None:
    """A process killed between any two renames of a save resumes from the old or the new state."""
    import dropdagger.loop.runs as runs

    with RunFolder(tmp_path, {"run": 1}) as folder:
        folder.save({"epoch": 1}, [{"epoch": 1}])
    writes = []

    def dies_at_one_write(path, data):
        if len(writes) == fail_at:
            raise KeyboardInterrupt  # the process stops here
        writes.append(path)
        runs_write(path, data)

    runs_write = runs.atomic_write
    with RunFolder(tmp_path, {"run": 1}) as folder:
        assert folder.load()["epoch"] == 1
        monkeypatch.setattr(runs, "atomic_write", dies_at_one_write)
        with pytest.raises(KeyboardInterrupt):
            folder.save({"epoch": 2}, [{"epoch": 1}, {"epoch": 2}])  # writes: checksum, checkpoint, table
    monkeypatch.setattr(runs, "atomic_write", runs_write)
    with RunFolder(tmp_path, {"run": 1}) as folder:
        assert folder.load()["epoch"] == (1 if fail_at < 2 else 2)


def test_only_the_new_and_the_replaced_checkpoint_verify(tmp_path: Path) -> None:
    with RunFolder(tmp_path, {"run": 1}) as folder:
        folder.save({"epoch": 1}, [])
        first = folder.checkpoint.read_bytes()
        folder.save({"epoch": 2}, [])
        second = folder.checkpoint.read_bytes()
        folder.save({"epoch": 3}, [])
        for data, epoch in [(second, 2), (first, None)]:
            folder.checkpoint.write_bytes(data)
            if epoch is None:
                with pytest.raises(RunFolderError, match="damaged"):
                    folder.load()
            else:
                assert folder.load()["epoch"] == epoch


def test_a_checkpoint_of_another_configuration_is_refused(tmp_path: Path, expert) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=a)
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=1, out=b)
    for name in ("checkpoint.pt", "checkpoint.sha256"):
        (b / name).write_bytes((a / name).read_bytes())
    with pytest.raises(RunFolderError, match="another configuration"):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=1, out=b)


def test_a_checkpoint_carries_its_identity_and_the_folder_records_the_runs_one_hash(tmp_path: Path) -> None:
    """The folder's hash is the run's only hash: config.json records it, the checkpoint and its
    checksum file carry the identity itself."""
    import hashlib

    from dropdagger.presets import setting_hash

    out = tmp_path / "out"
    entry = resolve(load_preset("fig5"), [3], quick=True)[0]
    spec = entry.spec(experts.load("dubins_room"), out)
    assert spec.out.parent.name.endswith("-" + entry.run_hash[:10]) and spec.run_hash == entry.run_hash
    assert entry.run_hash == setting_hash(entry.setting_identity())
    with RunFolder(spec.out, spec.identity(), spec.run_hash) as folder:
        folder.save({"epoch": 1}, [])
    config = json.loads((spec.out / "config.json").read_text())
    assert config["run_hash"] == entry.run_hash and "identity_hash" not in config
    sidecar = json.loads((spec.out / "checkpoint.sha256").read_text())
    assert sidecar["sha256"] == hashlib.sha256((spec.out / "checkpoint.pt").read_bytes()).hexdigest()
    expected = json.loads(json.dumps(spec.identity()))
    assert sidecar["identity"] == expected and torch.load(spec.out / "checkpoint.pt")["identity"] == expected


def test_an_older_folder_tied_by_its_identity_hash_resumes_and_then_carries_its_identity(tmp_path: Path) -> None:
    """Folders written before checkpoints carried their identity: config.json, the checksum file
    and the checkpoint each record the identity's hash; such a folder resumes, a checkpoint of
    another such folder is still refused."""
    import hashlib
    import io

    def older_folder(folder: Path, identity: dict, epoch: int) -> None:
        old_hash = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps({**identity, "identity_hash": old_hash, "version": "0.1.0"}))
        buffer = io.BytesIO()
        torch.save({"epoch": epoch, "identity_hash": old_hash}, buffer)
        (folder / "checkpoint.pt").write_bytes(buffer.getvalue())
        sidecar = {"sha256": hashlib.sha256(buffer.getvalue()).hexdigest(), "replaces": None, "identity_hash": old_hash}
        (folder / "checkpoint.sha256").write_text(json.dumps(sidecar))

    older_folder(tmp_path / "a", {"run": 1}, 4)
    older_folder(tmp_path / "b", {"run": 2}, 7)
    with RunFolder(tmp_path / "a", {"run": 1}) as folder:
        assert folder.load()["epoch"] == 4
        folder.save({"epoch": 5}, [])
    assert json.loads((tmp_path / "a" / "checkpoint.sha256").read_text())["identity"] == {"run": 1, "schema": 2}
    with RunFolder(tmp_path / "a", {"run": 1}) as folder:
        assert folder.load()["epoch"] == 5
    for name in ("checkpoint.pt", "checkpoint.sha256"):  # b's older checkpoint moved into a folder of {"run": 1}
        (tmp_path / "a" / name).write_bytes((tmp_path / "b" / name).read_bytes())
    with RunFolder(tmp_path / "a", {"run": 1}) as folder, pytest.raises(RunFolderError, match="another configuration"):
        folder.load()


def test_a_checkpoint_left_beside_a_new_config_of_another_expert_is_refused(tmp_path: Path, expert) -> None:
    """config.json deleted and written anew by a run whose expert differs: the checkpoint it left
    names the old identity, so it is refused instead of resumed."""
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    (tmp_path / "config.json").unlink()
    following = experts.load("dubins_room", replan_distance=2.0)
    with pytest.raises(RunFolderError, match="another configuration"):
        dagger.run(TASK, following, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)


def test_a_corrupt_config_names_its_file(tmp_path: Path, expert) -> None:
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(RunFolderError, match=r"config.json is not valid JSON"):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)


def test_a_second_writer_is_refused(tmp_path: Path) -> None:
    identity = {"run": 1}
    with RunFolder(tmp_path, identity):
        with pytest.raises(RunFolderError, match="being written by another process"):
            with RunFolder(tmp_path, identity):
                pass
    with RunFolder(tmp_path, identity):  # released on exit
        pass


def test_an_output_folder_that_is_a_file_is_refused(tmp_path: Path, expert) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "below"):
        with pytest.raises(RunFolderError, match="file|cannot write"):
            dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=out)


def test_bad_api_arguments_are_refused_before_any_file_is_written(tmp_path: Path, expert) -> None:
    for kwargs, match in [({"seed": -1}, "seed"), ({"rule": "dropout_dagger"}, "rule must be a DecisionRule"),
                          ({"expert": None}, "expert must be an Expert"), ({"config": {"epochs": 2}}, "DaggerConfig")]:
        arguments = {"task": TASK, "expert": expert, "rule": rules.BehaviorCloning(), "config": TINY, "seed": 0,
                     "out": tmp_path / "x", **kwargs}
        with pytest.raises(ValueError, match=match):
            dagger.run(**arguments)
        assert not (tmp_path / "x").exists()


def test_an_expert_of_another_action_space_is_refused(tmp_path: Path, expert) -> None:
    with pytest.raises(ValueError, match="actions are discrete"):
        dagger.run("dubins_room/exit_discrete", expert, rules.BehaviorCloning(), TINY, seed=0)


@pytest.mark.parametrize("kwargs, match", [
    ({"betas": (2, 3)}, "betas"), ({"learning_rate": math.inf}, "learning_rate"),
    ({"weight_decay": math.nan}, "weight_decay"), ({"hidden": (64.7,)}, "hidden"), ({"hidden": "abc"}, "hidden"),
    ({"ensemble_size": 100_000}, "ensemble_size"), ({"warm_start": 1}, "warm_start"), ({"train_steps": 0}, "train_steps"),
])
def test_novice_settings_are_checked(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NoviceConfig(**kwargs)


@pytest.mark.parametrize("kwargs, match", [({"epochs": True}, "epochs"), ({"episodes": 2.0}, "episodes"),
                                           ({"eval_policy": "greedy"}, "eval_policy")])
def test_dagger_settings_are_checked(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DaggerConfig(**kwargs)


@pytest.mark.parametrize("change, match", [
    ({"figure": "../../escape"}, "plain name"), ({"figure": "f" * 101}, "at most 100"), ({"runs": 5}, "list of"),
    ({"task": 5}, "DOMAIN/TASK"),
    ({"novice": {"hidden": "abc"}}, "hidden"), ({"panels": "safety"}, "panels"), ({"colour": 1}, "unknown preset"),
    ({"dagger": [1]}, r"\[dagger\] must be a table"),
])
def test_malformed_presets_are_refused(change: dict, match: str) -> None:
    preset = {**load_preset("fig5"), **change}
    with pytest.raises(ValueError, match=match):
        resolve(preset, [0])


def test_memory_bounds() -> None:
    with pytest.raises(ValueError, match="n"):
        rules.DropoutDAgger(n=10_000_000)
    from dropdagger import tasks

    with pytest.raises(ValueError, match="n_rays"):
        tasks.load("dubins_room", "exit", task_kwargs={"n_rays": 100_000_000})


def _rows(seeds=(0, 1), epochs=3, **extra) -> list[dict]:
    return [{"figure": "fig5", "rule": "behavior_cloning", "tau": "", "p": "", "dropout": 0.05, "seed": s, "epoch": e,
             "safety_return": 1.0, "learning_return": 0.1 * e, "novice_fraction": 0.0, **extra}
            for s in seeds for e in range(epochs)]


def test_nan_cells_and_missing_rows_are_errors_not_averages(tmp_path: Path) -> None:
    rows = _rows()
    rows[2]["learning_return"] = float("nan")
    path = write_csv(tmp_path / "results.csv", rows)
    with pytest.raises(ValueError, match=r"line 4: column 'learning_return' is empty or NaN"):
        read_results(path)
    rows = _rows()[:-1]  # seed 1 lacks its last epoch
    with pytest.raises(ValueError, match="a row is missing"):
        report.markdown(rows)
    with pytest.raises(ValueError, match="a row is missing"):
        plotting.plot_figure(rows, "fig5")
    (tmp_path / "binary.csv").write_bytes(bytes(range(256)))
    with pytest.raises(ValueError, match="binary.csv"):
        read_results(tmp_path / "binary.csv")
    text = (tmp_path / "results.csv").read_text()
    (tmp_path / "cut.csv").write_text(text[: len(text) - 7])
    with pytest.raises(ValueError, match="cut.csv"):
        read_results(tmp_path / "cut.csv")


def _legend_labels(fig) -> list[str]:
    """The figure legend's labels: under the panels, or in the grid's spare cell (three panels)."""
    (legend,) = fig.legends or [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return [t.get_text() for t in legend.get_texts()]


def test_lines_of_two_configurations_stay_apart() -> None:
    a = _rows(setting="behavior_cloning_d0.05-aaaa")
    b = [{**r, "setting": "behavior_cloning_d0.05-bbbb", "learning_return": 1.0} for r in _rows()]
    lines = plotting.lines(a + b)
    assert len(lines) == 2 and len({label for _, label, _ in lines.values()}) == 2
    fig = plotting.plot_figure(a + b, "fig5")
    labels = _legend_labels(fig)
    assert any("aaaa" in label for label in labels) and any("bbbb" in label for label in labels)
    assert "1 seeds" not in report.markdown(_rows(seeds=(0,)))


def test_two_configurations_in_one_folder_share_the_experts_line_where_they_measured_it_alike() -> None:
    """Runs of 3 and 4 epochs on the same starts (one folder, `--epochs 3` then `--epochs 4`):
    one expert line over 4 epochs; where the configurations' expert returns differ, none."""
    a = _rows(epochs=3, setting="behavior_cloning_d0.05-aaaa")
    b = [{**r, "setting": "behavior_cloning_d0.05-bbbb"} for r in _rows(epochs=4)]
    rows = [{**r, "expert_return": 1.0 + r["seed"] + 0.1 * r["epoch"]} for r in a + b]
    fig = plotting.plot_figure(rows, "custom")
    (expert,) = [line for line in fig.axes[1].get_lines() if line.get_label() == plotting.EXPERT_LABEL]
    np.testing.assert_allclose(expert.get_ydata(), [1.5 + 0.1 * e for e in range(4)])  # the mean of seeds 0 and 1
    labels = _legend_labels(fig)
    assert "BehaviorCloning\n[config aaaa]" in labels and "BehaviorCloning\n[config bbbb]" in labels
    styles = {line.get_label(): line.get_linestyle() for line in fig.axes[0].get_lines()}
    assert styles["BehaviorCloning [config aaaa]"] != styles["BehaviorCloning [config bbbb]"]
    other = [{**r, "expert_return": r["expert_return"] + (r["setting"].endswith("bbbb"))} for r in rows]
    assert not [line for line in plotting.plot_figure(other, "custom").axes[1].get_lines()
                if line.get_label() == plotting.EXPERT_LABEL]


def test_two_runs_into_one_folder_keep_both_figures(tmp_path: Path) -> None:
    small = ["dagger.epochs=1", "dagger.episodes=1", "dagger.eval_episodes=1", "novice.train_steps=10"]
    experiments.reproduce(["fig5"], [0], tmp_path, overrides=small, progress=False, plot=False)
    experiments.reproduce(["discrete_dubins"], [0], tmp_path, overrides=small, progress=False, plot=False)
    figures = {r["figure"] for r in read_results(tmp_path / "results.csv")}
    assert figures == {"fig5", "discrete_dubins"}
    log = json.loads((tmp_path / "reproduce.json").read_text())
    assert [i["figures"] for i in log["invocations"]] == [["fig5"], ["discrete_dubins"]]


def test_task_factories_are_keyed_by_qualified_name(tmp_path: Path, expert) -> None:
    from dropdagger import tasks

    with pytest.raises(ValueError, match="task_name"):
        dagger.run(lambda random: tasks.load("dubins_room", "exit", task_kwargs={"random": random}), expert,
                   rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    assert dagger.task_identity(_module_factory).endswith("test_reliability:_module_factory")
    spec = RunSpec(lambda random: None, expert, rules.BehaviorCloning(), TINY, task_name="mine")
    assert spec.identity()["task"] == "mine"


def _module_factory(random: int):
    from dropdagger import tasks

    return tasks.load("dubins_room", "exit", task_kwargs={"random": random})


def test_report_writes_nothing_into_a_run_folder(tmp_path: Path, expert) -> None:
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert "BehaviorCloning" in report.markdown(experiments.output_rows(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "results.csv").write_text("figure,rule,seed,epoch,safety_return,learning_return,"
                                                    "novice_fraction\n")
    (tmp_path / "empty" / "reproduce.json").write_text("{}")
    with pytest.raises(ValueError, match="holds no results"):
        experiments.output_rows(tmp_path / "empty")


@pytest.mark.slow
def test_four_kills_at_random_times_resume_to_the_same_results(tmp_path: Path, expert) -> None:
    config = DaggerConfig(epochs=6, episodes=3, eval_episodes=2, novice=NoviceConfig(train_epochs=20))
    reference = dagger.run(TASK, expert, rules.DropoutDAgger(), config, seed=5)
    out = tmp_path / "run"
    script = textwrap.dedent(f"""
        from dropdagger import experts, rules
        from dropdagger.loop import dagger
        from dropdagger.loop.dagger import DaggerConfig
        from dropdagger.novice import NoviceConfig
        config = DaggerConfig(epochs=6, episodes=3, eval_episodes=2, novice=NoviceConfig(train_epochs=20))
        dagger.run({TASK!r}, experts.load("dubins_room"), rules.DropoutDAgger(), config, seed=5, out={str(out)!r})
    """)
    rng = random.Random(0)
    for _ in range(4):
        process = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "OMP_NUM_THREADS": "1"})
        time.sleep(rng.uniform(3.0, 9.0))
        process.send_signal(signal.SIGKILL)
        process.wait()
    resumed = dagger.run(TASK, expert, rules.DropoutDAgger(), config, seed=5, out=out)
    assert _metrics(resumed) == _metrics(reference)
    assert len(read_csv(out / "results.csv")) == 6


@pytest.mark.slow
def test_workers_die_with_their_parent(tmp_path: Path) -> None:
    process = subprocess.Popen([sys.executable, "-m", "dropdagger.cli", "reproduce", "fig5", "--seeds", "0",
                                "--workers", "2", "--quiet", "--out", str(tmp_path), "--set", "dagger.epochs=50"],
                               env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 180
    children: list[int] = []
    while time.time() < deadline and not (len(children) >= 2 and list(tmp_path.glob("runs/*/*/seed0/config.json"))):
        time.sleep(1)
        children = [int(p) for p in subprocess.run(["pgrep", "-P", str(process.pid)], capture_output=True,
                                                    text=True).stdout.split()
                    if "resource_tracker" not in Path(f"/proc/{p}/cmdline").read_text()]
    process.send_signal(signal.SIGKILL)
    process.wait()
    time.sleep(5)
    alive = [pid for pid in children if Path(f"/proc/{pid}").exists()
             and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()]
    assert children and not alive


def test_checkpoints_load_without_pickled_code(tmp_path: Path, expert) -> None:
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["epoch"] == 2 and isinstance(state["obs"], torch.Tensor)
    assert np.isfinite(state["obs"].numpy()).all()


def test_an_experts_settings_are_part_of_a_runs_identity(tmp_path: Path) -> None:
    plain, following = experts.load("dubins_room"), experts.load("dubins_room", replan_distance=2.0)
    assert plain.identity() != following.identity()
    dagger.run(TASK, plain, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    with pytest.raises(RunFolderError, match="another configuration"):
        dagger.run(TASK, following, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_honour_the_umask(tmp_path: Path, mask: int, mode: int) -> None:
    from dropdagger.experts.half_cheetah import MLPPolicy, save_policy
    from dropdagger.util.files import atomic_write

    old = os.umask(mask)
    try:
        atomic_write(tmp_path / "table.csv", b"a\n")
        with RunFolder(tmp_path / "run", {"run": 1}) as folder:
            folder.save({"epoch": 1}, [{"epoch": 1}])
        save_policy(MLPPolicy(17, 6, (4,)), tmp_path / "expert.pt", {})
    finally:
        os.umask(old)
    written = [tmp_path / "table.csv", tmp_path / "expert.pt", tmp_path / "expert.json",
               *(tmp_path / "run" / name for name in ("config.json", "checkpoint.pt", "checkpoint.sha256", "results.csv"))]
    assert {p.name: oct(p.stat().st_mode & 0o777) for p in written} == {p.name: oct(mode) for p in written}


SMALL = ["dagger.epochs=1", "dagger.episodes=1", "dagger.eval_episodes=1", "novice.train_steps=10"]


def test_a_figure_named_twice_is_one_figure(tmp_path: Path) -> None:
    experiments.reproduce(["fig5", "fig5"], [0], tmp_path, overrides=SMALL, progress=False, plot=False)
    rows = read_results(tmp_path / "results.csv")
    assert len(rows) == len(resolve(load_preset("fig5"), [0]))  # one row per setting (one epoch, one seed)
    other = {**load_preset("fig5"), "title": "another"}
    with pytest.raises(ValueError, match="both named figure 'fig5'"):
        experiments.reproduce(["fig5", other], [0], tmp_path, overrides=SMALL, progress=False, plot=False)


def _damaged(kind: str) -> list[dict]:
    rows = _rows(task=TASK)  # seeds 0 and 1, epochs 0..2: lines 2-4 and 5-7
    if kind == "duplicated row":
        rows.insert(2, dict(rows[1]))
    elif kind == "row of another figure":
        rows.append({**rows[0], "seed": 2, "task": "half_cheetah/run"})
    elif kind == "inf":
        rows[1]["safety_return"] = math.inf
    elif kind == "duplicated seed":
        rows[3:] = [{**r, "seed": 0} for r in rows[3:]]
    elif kind == "share above 1":
        rows[1]["novice_fraction"] = 1.5
    elif kind == "fractional epoch":
        rows[1]["epoch"] = 1.5
    elif kind == "negative epoch":
        rows[1]["epoch"] = -1
    elif kind == "missing epoch":
        del rows[1]
    return rows


@pytest.mark.parametrize("kind, message", [
    ("duplicated row", r"line 4: a second row of figure fig5, .* seed 0, epoch 1 \(the first is .*line 3\)"),
    ("row of another figure", r"line 8: a row of task 'half_cheetah/run' in figure fig5"),
    ("inf", r"line 3: column 'safety_return' is inf"),
    ("duplicated seed", r"line 5: a second row .* seed 0, epoch 0"),
    ("share above 1", r"line 3: column 'novice_fraction' is 1.5 \(a share in \[0, 1\] expected\)"),
    ("fractional epoch", r"line 3: column 'epoch' is 1.5 \(an integer >= 0 expected\)"),
    ("negative epoch", r"line 3: column 'epoch' is -1 \(an integer >= 0 expected\)"),
    ("missing epoch", r"line 3: figure fig5, .* seed 0 holds the epochs \[0, 2\]"),
])
def test_a_damaged_table_is_refused_alike_by_report_and_plot(tmp_path: Path, kind: str, message: str) -> None:
    path = write_csv(tmp_path / "results.csv", _damaged(kind))
    (tmp_path / "reproduce.json").write_text("{}")
    for read in (read_results, report.markdown, lambda p: plotting.plot_results(p, tmp_path / "figures"),
                 lambda p: report.markdown(experiments.output_rows(p.parent))):
        with pytest.raises(ValueError, match="results.csv, " + message):
            read(path)
    assert not (tmp_path / "figures").exists()


def test_a_repeated_column_is_refused(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "results.csv", _rows())
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0].replace("learning_return", "safety_return")] + lines[1:]) + "\n")
    with pytest.raises(ValueError, match=r"results.csv, line 1: the columns \['safety_return'\] appear more than once"):
        read_results(path)
    assert report.markdown(_rows(task=TASK))  # the undamaged table reads


class _Answers(rules.DecisionRule):
    """A rule of a plugin whose answers are wrong in a given way."""

    id = "answers"

    def __init__(self, answer) -> None:
        self.answer = answer

    def novice_acts(self, q: rules.Query):
        return self.answer(len(q.expert_action))


def _raises(n: int):
    raise KeyError("oops")


@pytest.mark.parametrize("answer, match", [
    (lambda n: np.full(n, np.nan), r"novice_acts must be booleans of shape \(2,\), got .*float64"),
    (lambda n: np.full(n, 0.5), r"novice_acts must be booleans"),
    (lambda n: np.ones(n + 1, dtype=bool), r"novice_acts must be booleans of shape \(2,\), got .*shape \(3,\)"),
    (lambda n: True, r"novice_acts must be booleans of shape \(2,\), got .*shape \(\)"),
    (_raises, r"novice_acts raised KeyError: 'oops'"),
])
def test_a_rules_answers_are_checked_and_named(expert, answer, match: str) -> None:
    with pytest.raises(ValueError, match=r"rule 'answers' \(.*_Answers\): " + match):
        dagger.run(TASK, expert, _Answers(answer), TINY, seed=0)


class _Decides(rules.DecisionRule):
    """A rule of a plugin that overrides `decide` itself."""

    id = "decides"

    def __init__(self, decide) -> None:
        self.decide_with = decide

    def novice_acts(self, q: rules.Query):  # pragma: no cover - decide is overridden
        raise AssertionError

    def decide(self, q: rules.Query):
        return self.decide_with(q)


def _half(q):
    return rules.Decision(q.expert_action, np.full(len(q.expert_action), 0.5), np.ones(len(q.expert_action), bool))


def _nan_action(q):
    return rules.Decision(np.full_like(q.expert_action, np.nan), np.zeros(len(q.expert_action), bool),
                          np.ones(len(q.expert_action), bool))


def _writes_label(q):
    q.expert_action[:] = 0.0  # a plugin corrupting the expert's labels
    return rules.Decision(q.expert_action, np.zeros(len(q.expert_action), bool), np.ones(len(q.expert_action), bool))


@pytest.mark.parametrize("decide, match", [
    (_half, r"decide's novice_acted must be booleans of shape \(2,\)"),
    (_nan_action, r"decide's action must be finite numbers"),
    (lambda q: "expert", r"decide must return a rules.Decision, got str"),
    (_writes_label, r"decide raised ValueError: assignment destination is read-only"),
])
def test_a_rule_overriding_decide_is_checked_too(expert, decide, match: str) -> None:
    """Whatever a rule overrides, the loop checks its answer; the arrays it is handed are read-only."""
    with pytest.raises(ValueError, match=r"rule 'decides' \(.*_Decides\): " + match):
        dagger.run(TASK, expert, _Decides(decide), TINY, seed=0)


class _WritesLabels(rules.DropoutDAgger):
    """DropoutDAgger, but it writes into the expert's actions it is handed."""

    id = "writes_labels"

    def novice_acts(self, q):
        q.expert_action[0] = 0.0
        return super().novice_acts(q)


def test_a_rule_cannot_change_the_labels_it_is_handed(expert) -> None:
    with pytest.raises(ValueError, match=r"novice_acts raised ValueError: assignment destination is read-only"):
        dagger.run(TASK, expert, _WritesLabels(), TINY, seed=0)


class _BadExpert(experts.base.Expert):
    """An expert of a plugin whose actions are wrong in a given way."""

    def __init__(self, inner, wrong) -> None:
        self.inner, self.wrong = inner, wrong
        self.observation_shapes, self.action_shape = inner.observation_shapes, inner.action_shape

    def act(self, observations):
        return self.wrong(self.inner.act(observations))


@pytest.mark.parametrize("wrong, match", [
    (lambda a: np.full_like(a, np.nan), r"its actions must be finite numbers, got nan"),
    (lambda a: a[:, None], r"its actions must be finite numbers of shape \(2, 1\), got an array of shape \(2, 1, 1\)"),
    (lambda a: a[:1], r"its actions must be finite numbers of shape \(2, 1\)"),
    (lambda a: 1 / 0, r"failed on a batch of 2 states: ZeroDivisionError"),
])
def test_an_experts_answers_are_checked_and_named(expert, wrong, match: str) -> None:
    with pytest.raises(ValueError, match=r"expert .*_BadExpert:? " + match):
        dagger.run(TASK, _BadExpert(expert, wrong), rules.BehaviorCloning(), TINY, seed=0)


def test_a_non_finite_reward_names_the_task(expert, monkeypatch, tmp_path: Path) -> None:
    from dropdagger.tasks import dubins_room, room

    monkeypatch.setattr(dubins_room.DubinsExit, "get_reward", lambda self, physics: math.nan)
    monkeypatch.setattr(room, "room_kernel", lambda: None)  # each room steps itself, through the patched reward
    with pytest.raises(ValueError, match=r"task 'dubins_room/exit' gave non-finite rewards: 2 of 2 combined-system"):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    assert not (tmp_path / "results.csv").exists()


def test_a_run_in_progress_is_not_reported_as_final(tmp_path: Path, expert) -> None:
    from dropdagger.loop.runs import folder_lock

    run = tmp_path / "runs" / "dubins_room-exit" / "behavior_cloning" / "seed0"  # as `dropdagger run` lays it out
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=run)
    with folder_lock(run):  # as a process writing the run holds it
        for folder in (run, tmp_path):
            with pytest.raises(ValueError, match=f"{run} is a run in progress"):
                experiments.output_rows(folder)
    assert experiments.output_rows(run) and experiments.output_rows(tmp_path)
    config = json.loads((run / "config.json").read_text())
    config["config"]["epochs"] = 5  # as a run of 5 epochs whose process was killed after its second
    (run / "config.json").write_text(json.dumps(config))
    for folder in (run, tmp_path):
        with pytest.raises(ValueError, match=f"{run} is unfinished: 2 of its 5 DAgger epochs are done"):
            experiments.output_rows(folder)


def test_seeds_run_one_at_a_time_end_up_in_one_table(tmp_path: Path) -> None:
    one = [{**r, "setting": "behavior_cloning_d0.05-aaaa"} for r in _rows(seeds=(0,))]
    experiments.write_table(one, tmp_path)
    experiments.write_table([{**r, "seed": 1} for r in one], tmp_path)
    experiments.write_table(one, tmp_path)  # seed 0 again: replaced, not doubled
    rows = read_results(tmp_path / "results.csv")
    assert sorted((r["seed"], r["epoch"]) for r in rows) == [(s, e) for s in (0, 1) for e in range(3)]
    assert "mean of 2 seeds (0, 1)" in plotting.plot_figure(rows, "fig5")._suptitle.get_text()
    elsewhere = [{**r, "task": "half_cheetah/run", "setting": "behavior_cloning_d0.05-bbbb"} for r in one]
    with pytest.raises(ValueError, match="results.csv as merged, row 7: a row of task 'half_cheetah/run'"):
        experiments.write_table(elsewhere, tmp_path)  # another experiment under the name fig5
    assert read_results(tmp_path / "results.csv") == rows


def test_a_merge_writes_whole_numbers_back_as_written_and_every_seed_exact(tmp_path: Path) -> None:
    """Rows read back for a merge keep their counts whole and a seed above 2**53 itself."""
    big = 2**53 + 1
    one = [{**r, "setting": "behavior_cloning_d0.05-aaaa", "crashes": 2, "dataset_size": 40} for r in _rows(seeds=(big,))]
    experiments.write_table(one, tmp_path)
    experiments.write_table([{**r, "seed": 0} for r in one], tmp_path)
    experiments.write_table([{**r, "seed": big - 1} for r in one], tmp_path)  # a seed float() cannot tell from big
    cells = read_csv(tmp_path / "results.csv")
    assert {type(r[c]) for r in cells for c in ("seed", "epoch", "crashes", "dataset_size")} == {int}
    assert sorted({r["seed"] for r in cells}) == [0, big - 1, big] and len(cells) == 3 * 3
    text = (tmp_path / "results.csv").read_text()
    assert f",{big}," in text and ".0,0," not in text


def test_the_tables_merge_waits_for_the_folders_lock(tmp_path: Path) -> None:
    import threading

    from dropdagger.loop.runs import folder_lock

    experiments.write_table(_rows(seeds=(0,)), tmp_path)
    other = [{**r, "figure": "fig6"} for r in _rows(seeds=(0,))]
    with folder_lock(tmp_path):  # another reproduction merging its rows
        writer = threading.Thread(target=experiments.write_table, args=(other, tmp_path))
        writer.start()
        writer.join(1.0)
        assert writer.is_alive()
        write_csv(tmp_path / "results.csv", _rows(seeds=(0, 1)))  # what the other one wrote
    writer.join(30)
    rows = read_results(tmp_path / "results.csv")
    assert {(r["figure"], r["seed"]) for r in rows} == {("fig5", 0), ("fig5", 1), ("fig6", 0)}


def test_a_dead_worker_is_one_message_that_says_to_rerun(tmp_path: Path) -> None:
    import concurrent.futures
    import concurrent.futures.process

    class DeadPool(concurrent.futures.Executor):
        def submit(self, fn, *args, **kwargs):
            future = concurrent.futures.Future()
            future.set_exception(concurrent.futures.process.BrokenProcessPool("terminated abruptly"))
            return future

    entries = resolve(load_preset("fig5"), [0])
    with pytest.raises(experiments.WorkerDied, match="a worker process died .* rerun the same command to resume"):
        experiments.execute(entries, tmp_path, executor=DeadPool(), progress=False)


DEEP = "[" * 100_000 + "]" * 100_000


@pytest.mark.parametrize("name, text, match", [
    ("config.json", DEEP, "config.json is not valid JSON for this package \\(nested too deeply\\)"),
    ("config.json", "[1, 2]", "config.json is not valid JSON for this package \\(a list where an object belongs\\)"),
    ("checkpoint.sha256", DEEP, "checkpoint.sha256 is not valid JSON for this package \\(nested too deeply\\)"),
    ("checkpoint.sha256", '"abc"', "checkpoint.sha256 is not valid JSON for this package \\(a str"),
])
def test_deep_or_wrongly_shaped_json_in_a_run_folder_names_the_file(tmp_path: Path, expert, name, text, match) -> None:
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    (tmp_path / name).write_text(text)
    with pytest.raises(RunFolderError, match=match):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    with pytest.raises(ValueError, match=match):
        experiments.output_rows(tmp_path) if name == "config.json" else dagger.load_run(tmp_path)


def test_a_damaged_reproduce_log_is_started_afresh(tmp_path: Path) -> None:
    for text in (DEEP, '{"invocations": {"a": 1}}', "[]"):
        (tmp_path / "reproduce.json").write_text(text)
        experiments.log_invocation(tmp_path, {"figures": ["fig5"]})
        assert json.loads((tmp_path / "reproduce.json").read_text()) == {"invocations": [{"figures": ["fig5"]}]}


def test_a_pickled_checkpoint_is_refused_without_advising_to_unpickle(tmp_path: Path, expert) -> None:
    import hashlib
    import pickle

    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    data = pickle.dumps(Path("code"))  # unpickling it would import and call pathlib
    (tmp_path / "checkpoint.pt").write_bytes(data)
    sidecar = json.loads((tmp_path / "checkpoint.sha256").read_text())
    (tmp_path / "checkpoint.sha256").write_text(json.dumps({**sidecar, "sha256": hashlib.sha256(data).hexdigest()}))
    with pytest.raises(RunFolderError, match="checkpoint.pt as plain tensors and data") as refused:
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    assert "weights_only" not in str(refused.value)


@pytest.mark.parametrize("payload, match", [
    (torch.zeros(3), "hold a Tensor, not the weights file of an expert"),
    (Path("code"), "cannot be read as plain tensors and data"),
])
def test_expert_weights_that_are_not_an_experts_are_named(tmp_path: Path, payload, match: str) -> None:
    import hashlib

    from dropdagger.experts.half_cheetah import load_policy

    path = tmp_path / "expert.pt"
    torch.save(payload, path)
    (tmp_path / "expert.json").write_text(json.dumps({"sha256": hashlib.sha256(path.read_bytes()).hexdigest()}))
    with pytest.raises(ValueError, match=f"expert weights {path} " + match) as refused:
        load_policy(path)
    assert "weights_only" not in str(refused.value)
    (tmp_path / "expert.json").write_text(DEEP)
    with pytest.raises(ValueError, match="expert.json is not valid JSON for this package"):
        load_policy(path)


@pytest.mark.parametrize("text, match", [
    ("a = " + "[" * 100_000 + "]" * 100_000, "nests too deeply"),
    ('task = "dubins_room/exit"\nnovice = 3\n[[runs]]\nrule = "behavior_cloning"\n', r"\[novice\] must be a table"),
    ('task = "dubins_room/exit"\nquick = 3\n[[runs]]\nrule = "behavior_cloning"\n', r"\[quick\] must be a table"),
])
def test_a_deep_or_wrongly_shaped_preset_names_its_file(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=f"preset {path}.*{match}"):
        load_preset(path)
    with pytest.raises(ValueError, match="nests too deeply"):
        experiments.apply_overrides(load_preset("fig5"), ["dagger.epochs=" + "[" * 100_000])


def test_only_plugins_are_loaded_by_name_and_checked_before_a_call(tmp_path: Path, monkeypatch, capsys) -> None:
    from dropdagger.tasks import plugins

    with pytest.raises(ValueError, match="novice module factory 'builtins:print' must be a class or a function of your own, got <built-in"):
        dagger.run(TASK, experts.load("dubins_room"), rules.BehaviorCloning(),
                   DaggerConfig(epochs=1, episodes=1, eval_episodes=1, novice=NoviceConfig(module="builtins:print")))
    assert capsys.readouterr().out == ""  # print was never called
    for spec, kind, match in [("os:system", None, "must be a class or a function of your own"),
                              ("subprocess:call", None, "of the standard library"),
                              ("dropdagger.loop.runs:RunFolder", rules.DecisionRule, "must be a subclass of DecisionRule")]:
        with pytest.raises(ValueError, match=match):
            plugins.import_object(spec, "plugin", kind)
    with pytest.raises(ValueError, match=r"rule 'collections:OrderedDict' is .* of the standard library"):
        rules.make_rule("collections:OrderedDict")
    with pytest.raises(ValueError, match="expert loader 'builtins:print'"):
        experts.load("mine", load="builtins:print")
    (tmp_path / "broken_plugin.py").write_text("raise RuntimeError('boom')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"rule 'broken_plugin:Rule': importing 'broken_plugin' raised RuntimeError: boom"):
        rules.make_rule("broken_plugin:Rule")


class _KeepsTheId(rules.DropoutDAgger):
    """A subclass that keeps the built-in's id but decides otherwise."""

    def novice_acts(self, q):
        return np.zeros(len(q.expert_action), dtype=bool)


def test_a_subclass_keeping_a_builtins_id_never_reads_the_builtins_folder(tmp_path: Path, expert) -> None:
    """The identity names a rule's class, so the subclass's run is refused in the built-in's
    folder instead of returning its records."""
    dagger.run("dubins_room/exit", expert, rules.DropoutDAgger(), TINY, seed=0, out=tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["rule_class"] == "dropdagger.rules.paper:DropoutDAgger"
    with pytest.raises(RunFolderError, match="another|differ|configuration"):
        dagger.run("dubins_room/exit", expert, _KeepsTheId(), TINY, seed=0, out=tmp_path)
    rows = dagger.run("dubins_room/exit", expert, _KeepsTheId(), TINY, seed=0, out=tmp_path / "own")
    assert all(r["novice_fraction"] == 0 for r in rows)
    recorded = json.loads((tmp_path / "own" / "config.json").read_text())
    assert recorded["rule_class"].endswith("test_reliability:_KeepsTheId")


@pytest.mark.parametrize("change, match", [
    (lambda state: state.pop("hold_obs"), r"was written by another layout of checkpoints \(it lacks \['hold_obs'\]\)"),
    (lambda state: state.update(epoch=1), r"says epoch 1 but holds the records of epochs \[0, 1\]"),
    (lambda state: state["records"].pop(), r"says epoch 2 but holds the records of epochs \[0\]"),
    (lambda state: state.update(novice={"params": 1}), r"does not fit this run's novice or rule; delete it to recompute the run \(AttributeError"),
])
def test_a_checkpoint_of_another_layout_or_epoch_is_one_error(tmp_path: Path, expert, monkeypatch, change,
                                                                match: str) -> None:
    """A checkpoint that verifies but does not hold what this version writes is refused by name,
    before anything is written (the table keeps the finished epochs)."""
    dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    table = (tmp_path / "results.csv").read_text()
    verified = RunFolder.load

    def load(self):
        state = verified(self)
        change(state)
        return state

    monkeypatch.setattr(RunFolder, "load", load)
    with pytest.raises(RunFolderError, match=r"checkpoint.pt " + match):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    assert (tmp_path / "results.csv").read_text() == table


class _Gain(experts.base.Expert):
    """A plugin's expert with one constructor setting and the default identity."""

    domain = "dubins_room"
    observation_shapes = {"pose": (3,)}
    action_shape = (1,)

    def __init__(self, gain: float) -> None:
        self.gain = gain
        self._cache = object()  # private state is no setting

    def act(self, observations):
        return np.clip(self.gain * observations["pose"][:, 2:3], -1.0, 1.0)


def test_an_expert_built_with_other_settings_is_refused_in_the_first_ones_folder(tmp_path: Path) -> None:
    assert _Gain(1.0).identity() == {"expert": "_Gain", "expert_class": f"{__name__}:_Gain", "gain": 1.0}
    dagger.run(TASK, _Gain(1.0), rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    dagger.run(TASK, _Gain(1.0), rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)  # the same: its records
    with pytest.raises(RunFolderError, match="another configuration"):
        dagger.run(TASK, _Gain(2.0), rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)


PLUGINS = '''
import torch

def raising_loader(env=None, **options):
    raise RuntimeError("no expert here")

class NaNNet(torch.nn.Module):
    def __init__(self, inputs, outputs):
        super().__init__()
        self.layer, self.dropout = torch.nn.Linear(inputs, outputs), torch.nn.Dropout(0.1)

    def forward(self, x):
        return self.layer(self.dropout(x)) * float("nan")

def nan_net(obs_size, act_size):
    return NaNNet(obs_size, act_size)
'''


def test_a_raising_expert_loader_and_a_nan_novice_module_are_named(tmp_path: Path, monkeypatch, expert) -> None:
    (tmp_path / "lab_plugins.py").write_text(PLUGINS)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"^the expert loader 'lab_plugins:raising_loader' raised RuntimeError: "
                                         r"no expert here$"):
        experts.load(load="lab_plugins:raising_loader")
    config = DaggerConfig(epochs=1, episodes=2, eval_episodes=2, novice=NoviceConfig(module="lab_plugins:nan_net"))
    with pytest.raises(ValueError, match=r"^the novice module 'lab_plugins:nan_net' gave non-finite actions \(act, "):
        dagger.run(TASK, expert, rules.DropoutDAgger(), config, seed=0)

"""The notebooks' support (dropdagger.teaching.tutorial: quick mode, output folders, analyses) and
the library's drawings they use (dropdagger.results.drawing)."""

from __future__ import annotations

import ast
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dropdagger.teaching import tutorial  # noqa: E402
from dropdagger import rules  # noqa: E402
from dropdagger.loop.dagger import DaggerConfig  # noqa: E402
from dropdagger.novice import Novice, NoviceConfig  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.mark.parametrize("value, quick", [("1", True), ("yes", True), ("true", True), ("", False), ("0", False),
                                          ("false", False), ("No", False), (" off ", False)])
def test_quick_from_env(value: str, quick: bool) -> None:
    assert tutorial.quick_from_env({"DROPDAGGER_QUICK": value}) is quick
    assert tutorial.quick_from_env({}) is False


def test_size_follows_quick(monkeypatch) -> None:
    monkeypatch.setattr(tutorial, "QUICK", True)
    assert tutorial.size(3, 10) == 3
    monkeypatch.setattr(tutorial, "QUICK", False)
    assert tutorial.size(3, 10) == 10
    assert tutorial.size([0], [0, 1, 2]) == [0, 1, 2]


def test_output_dir(tmp_path: Path) -> None:
    quick = tutorial.output_dir("nb", quick=True)
    assert quick.is_dir() and not any(quick.iterdir()) and "dropdagger-nb-" in quick.name
    assert tutorial.output_dir("nb", quick=True) != quick  # fresh every time
    quick.rmdir()
    full = tutorial.output_dir("nb", quick=False, root=tmp_path)
    assert full == tmp_path / "results" / "notebooks" / "nb" and full.is_dir()
    with pytest.raises(ValueError, match="plain folder name"):
        tutorial.output_dir("../elsewhere", quick=False, root=tmp_path)


def test_outputs_go_to_the_checkout_or_the_current_folder(monkeypatch, tmp_path: Path) -> None:
    assert tutorial.CHECKOUT is not None and (tutorial.CHECKOUT / "notebooks").is_dir()
    monkeypatch.setattr(tutorial, "CHECKOUT", None)  # as installed from a wheel
    monkeypatch.chdir(tmp_path)
    assert tutorial.output_dir("nb", quick=False) == tmp_path / "results" / "notebooks" / "nb"


def test_interact_falls_back_to_one_static_call(monkeypatch) -> None:
    monkeypatch.setattr(tutorial, "QUICK", True)
    calls = []

    def show(tau=0.3, p=0.6, d=0.9):
        calls.append((tau, p, d))

    tutorial.interact(show, tau=[0.1, 0.3], p=[0.0, 0.3], d=[0.05, 0.1])
    assert calls == [(0.3, 0.0, 0.05)]  # the defaults where listed, else the first option
    with pytest.raises(ValueError, match="at least one value"):
        tutorial.interact(show, tau=[])


def test_p_hat_curve_and_tau_ball_agree_with_the_rule() -> None:
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(200, 2)) * 0.3
    expert = np.array([0.1, -0.1])
    curve = tutorial.p_hat_curve(samples, expert, [0.0, 0.2, 0.4, 10.0])
    assert curve[0] == 0.0 and curve[-1] == 1.0 and np.all(np.diff(curve) >= 0)
    exact = rules.DropoutDAgger.p_hat(samples[:, None], expert[None], 0.4)[0]
    assert curve[2] == pytest.approx(exact)
    fig, ax = plt.subplots()
    assert tutorial.plot_tau_ball(ax, samples, expert, 0.4, p=0.6) == pytest.approx(exact)
    assert exact < 0.6 and "expert acts" in ax.get_title()
    assert tutorial.plot_tau_ball(ax, samples, expert, 0.4, p=exact) == pytest.approx(exact)
    assert "novice acts" in ax.get_title()
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        tutorial.plot_tau_ball(ax, samples[:, :1], expert, 0.4)


def test_room_drawings() -> None:
    fig, ax = plt.subplots()
    tutorial.draw_room(ax)
    tutorial.draw_lidar(ax, (50.0, 50.0, 0.0), np.full(8, 20.0))
    offsets = ax.collections[-1].get_offsets()
    np.testing.assert_allclose(offsets[0], [70.0, 50.0])  # ray 0 straight ahead
    np.testing.assert_allclose(offsets[2], [50.0, 70.0], atol=1e-9)  # counter-clockwise
    episode_a = [({"pose": np.array([10.0 + i, 20.0, 0.0])}, i % 2 == 1) for i in range(5)]
    episode_b = [({"pose": np.array([30.0, 30.0 + i, 1.5])}, True) for i in range(3)]
    fig, ax = plt.subplots()
    tutorial.plot_trajectories([episode_a, episode_b, []], ax, crashed=[False, True, False], title="t")
    from matplotlib.collections import LineCollection

    lines = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert [len(c.get_segments()) for c in lines] == [4, 2]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["expert acted", "novice acted", "crash"]
    assert tutorial.novice_share([episode_a, episode_b]) == pytest.approx(5 / 8)
    assert tutorial.novice_share([]) == 0.0


def _rows() -> list[dict]:
    rows = []
    for seed in (0, 1):
        for rule, tau, p in (("dropout_dagger", 0.3, 0.6), ("behavior_cloning", "", "")):
            for epoch in range(3):
                rows.append({"figure": "fig5", "rule": rule, "tau": tau, "p": p, "dropout": 0.05, "seed": seed,
                             "epoch": epoch, "safety_return": 1.0, "learning_return": epoch / 2 + seed,
                             "novice_fraction": 0.0 if rule == "behavior_cloning" else epoch / 4})
    return rows


def test_summarize_and_plot_final() -> None:
    text = tutorial.summarize(_rows())
    assert "DropoutDAgger" in text and "BehaviorCloning" in text and "2 seeds" in text
    assert "1.5 +- 0.5" in text  # last epoch's learning: (1 + 2) / 2 over seeds 0 and 1
    assert "0.5 +- 0.5" in tutorial.summarize(_rows(), epoch=0)
    fig, ax = plt.subplots()
    tutorial.plot_final({"a": _rows(), "b": _rows()}, "learning_return", ax=ax)
    assert len(ax.patches) == 4
    with pytest.raises(ValueError):
        tutorial.summarize([])


def test_setting_means_and_plot_by_setting() -> None:
    rows = _rows()
    rows += [{**r, "tau": 0.1, "dropout": 0.1} for r in rows if r["rule"] == "dropout_dagger"]
    means = tutorial.setting_means(rows, "novice_fraction")
    assert means == {(0.1, 0.6, 0.1): pytest.approx(0.375), (0.3, 0.6, 0.05): pytest.approx(0.375)}
    fig, ax = plt.subplots()
    tutorial.plot_by_setting(rows, ax=ax)
    assert len(ax.patches) == 4  # 2 (tau, p) pairs x 2 dropout rates, one of each missing -> nan bars
    with pytest.raises(ValueError, match="no DropoutDAgger"):
        tutorial.setting_means(rows, first_epoch=5)


def test_as_rows_feeds_plot_figure() -> None:
    from dropdagger import experts
    from dropdagger.loop import dagger
    from dropdagger.results import plotting

    config = DaggerConfig(epochs=2, episodes=2, eval_episodes=1, novice=NoviceConfig(dropout=0.1, train_epochs=1))
    records = dagger.run("dubins_room/exit", experts.load("dubins_room"), rules.DropoutDAgger(tau=0.2), config, seed=3)
    rows = tutorial.as_rows(records)
    assert rows[0]["rule"] == "dropout_dagger" and rows[0]["tau"] == 0.2 and rows[0]["dropout"] == 0.1
    assert rows[1]["seed"] == 3 and rows[1]["figure"] == "custom"
    fig = plotting.plot_figure(rows, "custom")
    safety = fig.axes[0]
    (line,) = [ln for ln in safety.get_lines() if ln.get_label() == "DropoutDAgger"]
    np.testing.assert_allclose(line.get_ydata(), [r["safety_return"] for r in records])
    (legend,) = fig.legends or [ax.get_legend() for ax in fig.axes if ax.get_legend()]  # three panels: the fourth cell's
    assert [t.get_text() for t in legend.get_texts()] == ["DropoutDAgger", "expert, same starts"]
    (ceiling,) = [ln for ln in fig.axes[1].get_lines() if ln.get_label() == "expert, same starts"]
    np.testing.assert_allclose(ceiling.get_ydata(), [r["expert_return"] for r in records])


def test_decision_stability() -> None:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 3)).astype(np.float32)
    novice = Novice(3, 2, NoviceConfig(train_epochs=3, dropout=0.1), seed=0)
    novice.fit(obs, obs[:, :2] * 0.5, seed=0)
    expert = obs[:16, :2] * 0.5
    result = tutorial.decision_stability(novice, obs[:16], expert, tau=0.3, p=0.6, ns=[2, 8, 32], repeats=4,
                                         reference_n=200)
    assert result["p_hat_std"].shape == result["flip_rate"].shape == result["flip_margin"].shape == (3,)
    assert np.all((0 <= result["flip_rate"]) & (result["flip_rate"] <= 1)) and result["p_ref"].shape == (16,)
    # More samples, steadier decisions: p_hat's spread shrinks about as 1 / sqrt(N).
    assert result["p_hat_std"][0] > result["p_hat_std"][2] and result["flip_rate"][0] >= result["flip_rate"][2]


def test_filmstrip_and_video(tmp_path: Path) -> None:
    frames = [np.full((16, 24, 3), 40 * i, np.uint8) for i in range(5)]
    fig = tutorial.filmstrip(frames, [str(i) for i in range(5)])
    assert len(fig.axes) == 5
    with pytest.raises(ValueError):
        tutorial.filmstrip([])
    pytest.importorskip("imageio_ffmpeg")
    path = tutorial.write_video(frames, tmp_path / "sub" / "clip.mp4", fps=5)
    assert path.exists() and path.stat().st_size > 0
    pytest.importorskip("IPython")
    assert "video" in tutorial.show_video(path)._repr_html_()


def test_summarize_labels_settings_apart() -> None:
    rows = _rows() + [{**r, "tau": 0.1} for r in _rows() if r["rule"] == "dropout_dagger"]
    text = tutorial.summarize(rows)
    assert "tau=0.1, p=0.6, d=0.05" in text and "tau=0.3, p=0.6, d=0.05" in text


def _student_copies(tmp_path: Path) -> dict[str, dict]:
    import json
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    result = subprocess.run([sys.executable, str(root / "scripts" / "student_notebooks.py"), "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return {path.name: json.loads(path.read_text()) for path in sorted(tmp_path.glob("*.ipynb"))}


def _defined(tree: ast.AST) -> set[str]:
    """Names a piece of code binds (assignments, definitions, imports, loop variables)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(alias.asname or alias.name).split(".")[0] for alias in node.names}
    return names


def test_student_copies_compile_and_give_no_answers(tmp_path: Path) -> None:
    """Every code cell of the students' copies compiles with its stub uncommented; a stub
    names only what earlier cells define or its exercise's text names; no solution and no
    teacher's discussion is left."""
    import builtins
    import re

    copies = _student_copies(tmp_path)
    assert len(copies) >= 7
    stubs = 0
    for name, notebook in copies.items():
        known, text = set(dir(builtins)), ""
        for cell in notebook["cells"]:
            source = "".join(cell["source"])
            tags = cell.get("metadata", {}).get("tags", [])
            assert "teacher" not in tags and "solution" not in tags and "Solution to exercise" not in source, name
            if cell["cell_type"] == "markdown":
                text += source
                continue
            code = "\n".join(line for line in source.splitlines() if not line.startswith(("%", "!")))
            if "exercise" in tags:
                stubs += 1
                prose, call = code.split("check it:\n")  # the checker call, commented out, follows
                code = prose + "\n" + "\n".join(line.removeprefix("# ") for line in call.splitlines())
                tree = ast.parse(code, f"{name}: {source}")  # a SyntaxError fails the test
                used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
                named = set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)", text))
                assert used <= known | named | _defined(tree), f"{name}: the stub names {used - known - named}"
            else:
                tree = ast.parse(code, name)
                known |= _defined(tree)
            compile(tree, name, "exec")
    assert stubs == 3
    course = copies["06_course_exercises.ipynb"]
    calls = ["".join(c["source"]) for c in course["cells"] if "exercise" in c.get("metadata", {}).get("tags", [])]
    assert all(f"check_exercise_{i}(" in call for i, call in enumerate(calls, 1))


def test_the_teacher_cells_discuss_the_solutions() -> None:
    """Each solution of notebook 6 is followed by a teacher cell (its discussion), which the
    students' copies leave out."""
    import json

    cells = json.loads((Path(__file__).resolve().parent.parent / "notebooks" / "06_course_exercises.ipynb").read_text())
    tags = [c.get("metadata", {}).get("tags", []) for c in cells["cells"]]
    for i, cell_tags in enumerate(tags):
        if "solution" in cell_tags:
            assert "teacher" in tags[i + 1], f"cell {i + 1} discusses a solution: tag it teacher"


def test_steering_controls_recentre() -> None:
    from dropdagger.experts.person import PersonExpert

    person = PersonExpert({"pose": (3,)}, (1,), -1.0, 1.0)
    controls = tutorial.steering_controls(person)
    hard_left = next(b for b in controls.widget.children[0].children if b.description == "hard left")
    hard_left.click()
    assert float(person.command[0]) == 1.0
    controls.recentre()
    assert controls.slider.value == 0.0 and float(person.command[0]) == 0.0


def test_live_frames_show_the_exit_a_visible_car_and_any_rule() -> None:
    """The live view of notebook 7 under any rule (VanillaDAgger has no p): the caption strip
    lies above the room, so the exit's green shows; the car covers more than a few pixels; the
    novice's lidar points are drawn only when asked for."""
    from dropdagger import tasks
    from dropdagger.results import animation
    from dropdagger.experts.person import PersonExpert
    from dropdagger.loop.rollout import CombinedController, EnvBatch, run_episodes

    env = tasks.load("dubins_room", "exit", task_kwargs={"random": 0})
    novice = Novice(100, 1, NoviceConfig(), seed=0)
    person = PersonExpert({"pose": (3,)}, (1,), -1.0, 1.0, initial=1.0)  # always hard left
    recorder = animation.Recorder(CombinedController(person, novice, rules.VanillaDAgger(), epoch=3,
                                                     rng=np.random.default_rng(0)))
    frames, seen = [], []

    def on_step(episode, env, timestep):
        frames.append(tutorial.live_frame(env.physics, recorder.acted, len(frames), 0.0, recorder.p_hat,
                                          getattr(recorder.inner.rule, "p", None)))
        seen.append(tutorial.live_frame(env.physics, recorder.acted, 0, 0.0, None, None, timestep.observation["lidar"]))

    run_episodes(EnvBatch.of([env]), [None], recorder, on_step=on_step)
    frame = frames[0]
    assert frame.shape == (64 + 360, 360, 3) and len(frames) > 1 and not np.array_equal(frames[0], frames[-1])
    room = frame[64:]
    green = np.all(room == (60, 180, 75), axis=-1)
    assert green[: room.shape[0] // 8].sum() > 100, "the exit shows at the top of the room"
    assert np.all(room == (30, 90, 200), axis=-1).sum() > 50, "the car is larger than a few pixels"
    orange = lambda f: np.all(f[64:] == (255, 127, 14), axis=-1).sum()  # noqa: E731
    assert orange(frame) == 0 and orange(seen[0]) > 0, "the novice's view only on request"



def test_one_drive_at_a_time() -> None:
    """Notebook 7's drive: starting one stops the drive still running, so reruns of the cells
    never drive one view twice at once."""
    def target(stop):
        stop.wait(30)

    first = tutorial.start_drive(target)
    second = tutorial.start_drive(target)
    assert first.stop.is_set() and not first.running and second.running and not second.stop.is_set()
    assert tutorial.stop_drive() and not second.running
    assert not tutorial.stop_drive()  # none left


def test_a_row_of_bar_panels_shares_one_legend_above_them() -> None:
    groups = {"a": _rows(), "b": _rows()}
    fig, axes = plt.subplots(1, 2, figsize=(8, 3))
    for ax, metric in zip(axes, ("learning_return", "novice_fraction")):
        tutorial.plot_final(groups, metric, ax=ax, legend=False)
    assert all(ax.get_legend() is None for ax in axes)
    tutorial.figure_legend(fig, axes[0])
    (legend,) = fig.legends
    fig.canvas.draw()
    box = legend.get_window_extent()
    assert all(box.y0 >= ax.title.get_window_extent().y1 for ax in axes), "the legend lies above the panels' titles"
    assert [t.get_text() for t in legend.get_texts()] == ["a", "b"]

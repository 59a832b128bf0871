"""The trade-off verdicts (dropdagger.results.tradeoff): each condition against the margin, on shared
seeds, with ties within the margin not counted as wins."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dropdagger.results import tradeoff  # noqa: E402


def _rows(rule: str, safety: float, learning: float, seeds=(0, 1, 2), setting: str | None = None,
          figure: str = "f", task: str = "dubins_room/exit", expert: float | str = "", **params) -> list[dict]:
    return [{"figure": figure, "task": task, "rule": rule, "setting": setting or rule, "seed": s, "epoch": e,
             "safety_return": safety, "learning_return": learning if e >= 1 else -5.0, "novice_fraction": 0.5,
             "expert_return": expert, "dropout": 0.05, **params}
            for s in seeds for e in range(3)]


def _table(dd_safety: float, dd_learning: float, vd_safety: float = 0.7, **kwargs) -> list[dict]:
    return (_rows("behavior_cloning", 1.0, 0.0, **kwargs) + _rows("vanilla_dagger", vd_safety, 0.5, **kwargs)
            + _rows("dropout_dagger", dd_safety, dd_learning, setting="dd-1", tau=1.0, p=0.9, **kwargs))


def test_all_three_conditions_hold_and_are_reported() -> None:
    (v,) = tradeoff.verdicts(_table(0.95, 0.3))
    assert v.held == (True, True, True) and v.holds and v.seeds == (0, 1, 2) and v.seeds_holding == 3
    assert v.learning["behavior_cloning"] == 0.0  # epoch 0 is left out of learning
    assert "**yes**" in tradeoff.markdown(_table(0.95, 0.3))
    assert v.exchange("dropout_dagger") == pytest.approx(0.3 / 0.05) and v.exchange("vanilla_dagger") == pytest.approx(0.5 / 0.3)
    (safe,) = tradeoff.verdicts(_table(1.0, 0.3))
    assert safe.exchange("dropout_dagger") == float("inf") and "| inf /" in tradeoff.markdown(_table(1.0, 0.3))
    (idle,) = tradeoff.verdicts(_table(1.0, 0.0))
    assert np.isnan(idle.exchange("dropout_dagger")) and "| - /" in tradeoff.markdown(_table(1.0, 0.0))


@pytest.mark.parametrize("dd_safety, dd_learning, vd_safety, held", [
    (0.85, 0.3, 0.7, (False, True, True)),   # DropoutDAgger less safe than BC by more than the margin
    (0.95, 0.05, 0.7, (True, False, True)),  # learns more, but within the margin: a tie, not a win
    (0.95, 0.3, 0.95, (True, True, False)),  # VanillaDAgger as safe: no trade-off to show
])
def test_each_condition_fails_on_its_own(dd_safety: float, dd_learning: float, vd_safety: float, held: tuple) -> None:
    (v,) = tradeoff.verdicts(_table(dd_safety, dd_learning, vd_safety))
    assert v.held == held and not v.holds


def test_only_shared_seeds_count_and_the_cheetah_margin_is_the_experts() -> None:
    rows = (_rows("behavior_cloning", 400.0, 100.0, seeds=(0, 1), task="half_cheetah/run", expert=460.0)
            + _rows("vanilla_dagger", 300.0, 200.0, seeds=(0, 1, 2), task="half_cheetah/run", expert=460.0)
            + _rows("dropout_dagger", 390.0, 124.0, seeds=(1, 2), setting="dd", task="half_cheetah/run",
                    expert=460.0))
    (v,) = tradeoff.verdicts(rows)
    assert v.seeds == (1,) and v.margin == pytest.approx(23.0)
    assert v.held == (True, True, True)
    assert tradeoff.verdicts([r for r in rows if r["rule"] != "vanilla_dagger"]) == []


def test_a_figure_without_the_baselines_says_so(tmp_path) -> None:
    assert "nothing to test" in tradeoff.markdown(_rows("dropout_dagger", 1.0, 0.0, setting="dd"))
    with pytest.raises(ValueError, match="no figure"):
        tradeoff.plot_frontiers(_rows("dropout_dagger", 1.0, 0.0, setting="dd"), tmp_path)
    (path,) = tradeoff.plot_frontiers(_table(0.95, 0.3), tmp_path)
    assert path.name == "f_tradeoff.png" and path.stat().st_size > 10_000


def test_the_frontier_reads_rows_without_a_setting_column(tmp_path) -> None:
    rows = [{k: v for k, v in r.items() if k != "setting"} for r in _table(0.95, 0.3)]
    (verdict,) = tradeoff.verdicts(rows)
    assert verdict.holds
    ax = tradeoff.plot_frontier(rows, "f")
    assert len(ax.collections) >= 1 and ax.get_title().startswith("f: 3 seeds")


def test_each_line_has_one_colour_and_marker_in_every_panel_and_the_figure_fits_a_page() -> None:
    """The trade-off picture: a line's colour and marker in the curve panels are its point's in
    the safety-against-learning panel (BehaviorCloning, VanillaDAgger and each DropoutDAgger
    setting), and the 2 x 2 figure is at most 2.5:1, its layout applied without a warning."""
    import warnings

    import matplotlib.pyplot as plt

    from dropdagger.results import plotting

    rows = _table(0.95, 0.3) + _rows("dropout_dagger", 0.97, 0.2, setting="dd-2", tau=1.0, p=0.99)
    rows = [{**r, "safety_return": r["safety_return"] - 0.01 * r["seed"] * r["epoch"]} for r in rows]  # not flat
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # tight_layout's "not applied" included
        fig = plotting.plot_figure(rows, "f", panels=("safety", "learning", "novice_fraction", "tradeoff"))
    width, height = fig.get_size_inches()
    assert width / height <= 2.5 and len(fig.axes) == 4
    drawn: dict[str, set] = {}
    for ax in fig.axes[:3]:
        for line in ax.get_lines():
            if not line.get_label().startswith("_"):
                drawn.setdefault(line.get_label(), set()).add((line.get_color(), line.get_marker()))
    points = {}
    for container in fig.axes[3].containers:
        marker_line = container.lines[0]
        points[container.get_label()] = (marker_line.get_color(), marker_line.get_marker())
    assert set(points) == {"BehaviorCloning", "VanillaDAgger", "tau=1, p=0.9, d=0.05", "tau=1, p=0.99, d=0.05"}
    for label, style in points.items():
        assert drawn[label] == {style}, label
    assert len(set(points.values())) == 4  # and the lines are told apart
    plt.close(fig)

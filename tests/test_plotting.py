"""Figures a reader who has not read the paper can read: coinciding lines named, the panels explained."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dropdagger.results import plotting  # noqa: E402


def _rows(rule: str, safety: list[float], learning_offset: float) -> list[dict]:
    return [{"figure": "fig5", "rule": rule, "tau": "", "p": "", "dropout": "0.05", "seed": 0, "epoch": e,
             "safety_return": s, "learning_return": 0.1 * e + learning_offset, "novice_fraction": 0.0, "setting": rule}
            for e, s in enumerate(safety)]


def _words(text: plt.Text) -> str:
    """A text artist's words, its line breaks as spaces."""
    return " ".join(text.get_text().split())


def test_lines_on_top_of_each_other_are_named_in_the_panel() -> None:
    rows = (_rows("dropout_dagger", [1.0, 1.0, 1.0], 0.0) + _rows("behavior_cloning", [1.0, 1.0, 1.0], 0.1)
            + _rows("vanilla_dagger", [1.0, 0.8, 0.6], 0.2))
    stats = plotting.aggregate(rows, "safety_return")
    assert plotting.coinciding(stats, sorted(stats)) == [["behavior_cloning", "dropout_dagger"]]
    fig = plotting.plot_figure(rows, "fig5", panels=("safety", "learning"))
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("DropoutDAgger" in t and "BehaviorCloning" in t for t in texts if t.startswith("on top"))
    assert not any(t.get_text().startswith("on top") for t in fig.axes[1].texts)  # the learning lines differ
    assert any(plotting.READING in _words(t) for t in fig.texts)  # wrapped to the figure's width
    plt.close(fig)


def test_a_trade_off_panel_alone_counts_its_seeds_and_wraps_a_long_title() -> None:
    rows = [{**r, "seed": seed, "safety_return": r["safety_return"] - 0.1 * seed}
            for seed in (0, 1, 2)
            for r in _rows("dropout_dagger", [1.0, 1.0, 1.0], 0.2) + _rows("behavior_cloning", [1.0, 1.0, 1.0], 0.0)
            + _rows("vanilla_dagger", [1.0, 0.8, 0.6], 0.3)]
    fig = plotting.plot_figure(rows, "fig5", panels=("tradeoff",), title="A long title " * 8)
    title = fig._suptitle.get_text()
    assert "mean of 3 seeds (0, 1, 2)" in title.replace("\n", " ")
    width = fig.get_figwidth() * 72 / (11 * 0.6)
    assert "\n" in title and all(len(line) <= width for line in title.split("\n"))
    plt.close(fig)


def test_the_key_under_a_figure_names_only_the_lines_it_draws() -> None:
    """The dotted published runs are keyed under a figure of the paper's, not under one of a
    preset the paper has no curves for; the expert's dashed line only where it is drawn."""
    rows = _rows("dropout_dagger", [1.0, 1.0, 1.0], 0.0) + _rows("behavior_cloning", [1.0, 1.0, 1.0], 0.1)
    footers = {}
    for figure in ("fig5", "tradeoff_dubins"):
        fig = plotting.plot_figure(rows, figure, panels=("safety", "learning"))
        footers[figure] = next(_words(t) for t in fig.texts if plotting.READING in _words(t))
        plt.close(fig)
    assert "Dotted: the paper's published run." in footers["fig5"]
    assert "otted" not in footers["tradeoff_dubins"] and "expert." not in footers["tradeoff_dubins"]
    with_expert = [{**r, "expert_return": 1.0} for r in rows]
    fig = plotting.plot_figure(with_expert, "tradeoff_dubins", panels=("safety", "learning"))
    assert any(_words(t).endswith("Dashed grey: the expert.") for t in fig.texts)
    plt.close(fig)


def test_a_redrawn_quick_figure_keeps_its_quick_size_title(tmp_path, monkeypatch) -> None:
    """`dropdagger plot DIR` titles a figure "(quick size)" where only --quick invocations wrote
    it (DIR/reproduce.json), as `reproduce` itself does; a damaged record is no record."""
    import json

    from dropdagger.experiments import quick_figures

    log = tmp_path / "reproduce.json"
    log.write_text(json.dumps({"invocations": [{"figures": ["fig5", "fig3"], "quick": True},
                                               {"figures": ["fig3"], "quick": False}]}))
    assert quick_figures(tmp_path) == {"fig5"}
    rows = _rows("dropout_dagger", [1.0, 1.0, 1.0], 0.0) + _rows("behavior_cloning", [1.0, 1.0, 1.0], 0.1)
    titles, draw = [], plotting.plot_figure

    def drawn(*args, **kwargs):
        fig = draw(*args, **kwargs)
        titles.append(fig._suptitle.get_text())
        return fig

    monkeypatch.setattr(plotting, "plot_figure", drawn)
    (png,) = plotting.plot_results(rows, tmp_path / "figures", quick=quick_figures(tmp_path))
    assert png.exists() and "(quick size)" in titles[0]
    plotting.plot_results([{**r, "figure": "fig3"} for r in rows], tmp_path / "figures", quick=quick_figures(tmp_path))
    assert "(quick size)" not in titles[1]
    log.write_text("{not json")
    assert quick_figures(tmp_path) == set()
    log.write_text(json.dumps({"invocations": "nonsense"}))
    assert quick_figures(tmp_path) == set()

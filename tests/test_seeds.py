"""Single seeds against the published run: percentiles, claim shares and fans on hand-made
tables whose answers are known."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dropdagger.results import seeds
from dropdagger.results import plotting
from dropdagger.results.plotting import paper_curves
from dropdagger.util.tables import write_csv

DD, VAN, SDS, BC, ELO = "dropout_dagger", "vanilla_dagger", "safe_dagger_star", "behavior_cloning", "expert_labels_only"
EPOCHS = 3
PUBLISHED = paper_curves()["fig5"]


def _rows(curves: dict[int, dict[str, tuple[list[float], list[float]]]]) -> list[dict]:
    """Figure 5 rows from seed -> rule -> (safety per epoch, learning per epoch)."""
    return [{"figure": "fig5", "rule": rule, "tau": 0.3 if rule == DD else "", "p": 0.6 if rule == DD else "",
             "dropout": 0.05, "seed": seed, "epoch": epoch, "safety_return": safety[epoch],
             "learning_return": learning[epoch], "novice_fraction": 0.5}
            for seed, per_rule in curves.items() for rule, (safety, learning) in per_rule.items()
            for epoch in range(len(safety))]


def _around_published(offsets: dict[str, tuple[float, ...]]) -> list[dict]:
    """Each rule's seeds: the published learning curve shifted by one offset per seed; safety 1.0."""
    n = len(next(iter(offsets.values())))
    return _rows({seed: {rule: ([1.0] * EPOCHS, [v + shift[seed] for v in PUBLISHED[rule]["learning"][:EPOCHS]])
                         for rule, shift in offsets.items()} for seed in range(n)})


OFFSETS = {DD: (0.1, 0.2, 0.3, 0.4),  # every seed above the published run: percentile 0
           VAN: (-0.1, -0.2, -0.3, -0.4),  # every seed below: 100
           SDS: (-0.2, -0.1, 0.1, 0.2),  # two below, two above: 50
           BC: (-0.1, 0.0, 0.1, 0.2),  # one below, one tied (half), two above: 37.5
           ELO: (-0.1, 0.1, 0.2, 0.3)}  # one below: 25


def test_percentile_of_a_value_among_seeds():
    assert seeds.percentile(0.0, [1.0, 2.0, 3.0]) == 0.0
    assert seeds.percentile(4.0, [1.0, 2.0, 3.0]) == 100.0
    assert seeds.percentile(2.0, [1.0, 2.0, 3.0]) == 50.0
    assert seeds.percentile(1.0, [1.0, 1.0, 1.0, 1.0]) == 50.0  # a saturated safety: in the middle, not outside
    assert seeds.percentile(1.5, [1.0, 2.0]) == 50.0
    with pytest.raises(ValueError, match="at least 2 seeds, got 1"):
        seeds.percentile(1.0, [1.0])


def test_published_points_percentiles_known():
    points = {(p.label, p.metric, p.epoch): p for p in seeds.published_points(_around_published(OFFSETS))}
    assert len(points) == 5 * 2 * EPOCHS
    expected = {"DropoutDAgger": 0.0, "VanillaDAgger": 100.0, "SafeDAgger*": 50.0, "BehaviorCloning": 37.5,
                "ExpertLabelsOnly": 25.0}
    for label, value in expected.items():
        assert [points[(label, "learning", e)].percentile for e in range(EPOCHS)] == [value] * EPOCHS, label
    assert points[("DropoutDAgger", "learning", 1)].published == PUBLISHED[DD]["learning"][1]
    assert points[("DropoutDAgger", "safety", 0)].percentile == 50.0  # published 1.0, every seed 1.0
    assert points[("VanillaDAgger", "safety", 2)].percentile == 0.0  # published 0.7, every seed 1.0
    text = seeds.percentiles_markdown(list(points.values()))
    assert "| DropoutDAgger | 4 | 0 | 0 | 0 | 3 of 3 |" in text
    assert "| BehaviorCloning | 4 | 38 | 38 | 38 | 0 of 3 |" in text


def test_a_single_seed_or_a_damaged_table_is_refused():
    one_seed = [r for r in _around_published(OFFSETS) if r["seed"] == 0]
    with pytest.raises(ValueError, match=r"at least 2 seeds: fig5, line 'DropoutDAgger' has 1 \(seed 0\)"):
        seeds.published_points(one_seed)
    rows = _around_published(OFFSETS)
    with pytest.raises(ValueError, match="seed 1 has two rows at epoch 2"):
        seeds.fans(rows + [r for r in rows if r["seed"] == 1 and r["epoch"] == 2 and r["rule"] == VAN])
    with pytest.raises(ValueError, match=r"different epochs \(epochs per seed: \{0: 3, 1: 2"):
        seeds.fans([r for r in rows if not (r["seed"] == 1 and r["epoch"] == 2)])


def _claims_table() -> list[dict]:
    """4 seeds on which 'the novice learns' (DropoutDAgger's last epoch >= 0.5) holds on seeds
    0-2, and VanillaDAgger loses safety (worst epoch <= 0.9) on seed 0 only, though on the mean."""
    curves = {}
    for seed in range(4):
        vanilla_safety = [1.0, 0.5, 1.0] if seed == 0 else [1.0, 1.0, 1.0]
        curves[seed] = {DD: ([1.0] * 3, [0.0, 0.5, 0.9 if seed < 3 else 0.1]), VAN: (vanilla_safety, [0.0, 0.1, 0.2]),
                        SDS: ([1.0] * 3, [0.0, 0.1, 0.2]), BC: ([1.0] * 3, [-0.5, -0.4, -0.3]),
                        ELO: ([0.0] * 3, [0.0, 0.1, 0.2])}
    return _rows(curves)


def test_claim_shares_on_single_seeds():
    shares = seeds.claim_shares(_claims_table())
    learns = shares[("fig5", "novice_learns")]
    assert (learns.held, learns.evaluated, learns.share) == (3, 4, 0.75)
    assert shares[("fig5", "vanilla_loses_safety")].share == 0.25
    assert shares[("fig5", "dropout_as_safe")].share == 1.0
    text = seeds.claims_markdown(_claims_table())
    assert "| single seeds holding |" in text.splitlines()[2]
    learns_row = next(line for line in text.splitlines() if "the novice learns" in line)
    assert learns_row.startswith("| fig5 |") and learns_row.endswith("| **holds** | **holds** | 3 of 4 (0.75) |")
    # the mean of 0.875 at epoch 1 holds, one seed of four does: the disagreement is named
    assert "not that of more than half the single seeds: fig5 vanilla_loses_safety." in text


def test_report_per_seed_from_the_command_line(tmp_path, capsys):
    from dropdagger.cli import main

    write_csv(tmp_path / "results.csv", _around_published(OFFSETS))
    main(["report", str(tmp_path), "--per-seed"])
    out = capsys.readouterr().out
    assert "#### fig5, learning (novice alone)" in out and "| DropoutDAgger | 4 | 0 | 0 | 0 | 3 of 3 |" in out
    assert "single seeds holding" in out
    main(["report", str(tmp_path), "--per-seed", "--claims"])
    out = capsys.readouterr().out
    assert "single seeds holding" in out and "####" not in out
    write_csv(tmp_path / "results.csv", [r for r in _around_published(OFFSETS) if r["seed"] == 0])
    with pytest.raises(SystemExit) as exit_:
        main(["report", str(tmp_path), "--per-seed"])
    assert exit_.value.code == 2 and "percentiles need at least 2 seeds" in capsys.readouterr().err


def test_fans_draw_every_seed_and_the_published_run_on_top(tmp_path):
    from dropdagger.cli import main
    from dropdagger.results.fans import fan_figure

    rows = _around_published(OFFSETS)
    fig = fan_figure(rows, "fig5")
    safety, learning = fig.axes[:2]
    assert [safety.get_title(), learning.get_title()] == [plotting.PANEL_TITLES[p][0] for p in ("safety", "learning")]
    published = [line for line in learning.get_lines() if line.get_linewidth() == 2.0]
    faint = [line for line in learning.get_lines() if line.get_alpha() == 0.35]
    assert len(faint) == 5 * 4 and len(published) == 5
    assert min(line.get_zorder() for line in published) > max(line.get_zorder() for line in faint)
    dd = next(line for line in published if line.get_label() == "DropoutDAgger")
    assert np.allclose(dd.get_ydata(), PUBLISHED[DD]["learning"][:EPOCHS])
    write_csv(tmp_path / "results.csv", rows)
    main(["plot", str(tmp_path), "--fans"])
    assert (tmp_path / "figures" / "fig5_fans.png").stat().st_size > 10_000


def test_fans_of_a_figure_without_published_runs_do_not_promise_them():
    from dropdagger.results.fans import fan_figure

    rows = [{**r, "figure": "tradeoff_dubins"} for r in _around_published(OFFSETS)]
    fig = fan_figure(rows, "tradeoff_dubins")
    assert "published run" not in fig._suptitle.get_text()
    labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert "published run (bold)" not in labels and "DropoutDAgger" in labels
    assert not any("no published run" in label for label in labels)
    with_published = fan_figure(_around_published(OFFSETS), "fig5")
    assert "and the published run" in with_published._suptitle.get_text()
    assert "published run (bold)" in [t.get_text() for legend in with_published.legends for t in legend.get_texts()]


def test_the_text_module_needs_no_torch():
    code = "import sys, dropdagger.results.seeds; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.stdout.strip() == "False", result.stderr

"""The report's numbers, checked on a hand-made results table."""

from __future__ import annotations

import pytest

from dropdagger.results import report
from dropdagger.util.tables import write_csv


def _row(figure, rule, seed, epoch, safety, learning, share=0.5, tau="", p="", dropout=0.05, rates=None):
    row = {"figure": figure, "rule": rule, "tau": tau, "p": p, "dropout": dropout, "seed": seed, "epoch": epoch,
           "safety_return": safety, "learning_return": learning, "novice_fraction": share, "crashes": 0,
           "dataset_size": 10 * (epoch + 1)}
    for i, r in enumerate(rates or []):
        row[f"dropout_rate_{i}"] = r
    return row


def test_summary_means_worst_and_seed_spread(tmp_path):
    rows = [_row("fig5", "behavior_cloning", 0, 0, 1.0, -1.0), _row("fig5", "behavior_cloning", 0, 1, 0.0, 0.0),
            _row("fig5", "behavior_cloning", 1, 0, 1.0, 0.0), _row("fig5", "behavior_cloning", 1, 1, 1.0, 1.0)]
    (line,) = report.summarise(rows)["fig5"]
    assert line["seeds"] == 2 and line["epochs"] == 2
    assert line["safety_mean"] == pytest.approx(0.75)  # seeds: 0.5 and 1.0
    assert line["safety_mean_sd"] == pytest.approx(0.25)
    assert line["safety_worst"] == pytest.approx(0.5)  # mean over seeds of each seed's worst epoch: 0 and 1
    assert line["learning_last"] == pytest.approx(0.5)
    assert line["paper_safety_mean"] == pytest.approx(1.0)  # the paper's BehaviorCloning in Figure 5 is always safe
    assert line["gap_safety"] == pytest.approx(0.25)  # epoch means 1.0 and 0.5 against the published 1.0, 1.0
    text = report.markdown(write_csv(tmp_path / "results.csv", rows))
    assert "| BehaviorCloning | 0.75 ± 0.25 | 0.50 |" in text
    assert "safety 0.25" in text
    assert "Sensitivity" not in text and "Learned dropout" not in text


def test_sensitivity_and_learned_rates(tmp_path):
    rows = []
    for d, shift in ((0.05, 0.0), ("concrete", 0.5)):
        for (tau, p), learning in {(0.1, 0.3): -1.0, (0.6, 0.6): 1.0}.items():
            for epoch in (0, 1):
                rates = [0.2 - 0.1 * epoch] * 4 if d == "concrete" else None
                rows.append(_row("grid", "dropout_dagger", 0, epoch, 1.0, learning * (1 - shift), tau=tau, p=p,
                                 dropout=d, share=tau, rates=rates))
    grids = {g["dropout"]: g for g in report.sensitivity(rows)["grid"]}
    assert grids["0.05"]["learning_min"] == -1.0 and grids["0.05"]["learning_max"] == 1.0
    assert grids["concrete"]["learning_sd"] == pytest.approx(0.5)
    assert grids["concrete"]["share_min"] == pytest.approx(0.1) and grids["concrete"]["settings"] == 2
    rates = report.learned_rates(rows)["grid"]
    assert sorted(rates) == [0, 1, 2, 3]
    assert rates[0] == {0: pytest.approx(0.2), 1: pytest.approx(0.1)}
    text = report.markdown(write_csv(tmp_path / "results.csv", rows))
    assert "| concrete | 2 | -0.50 - 0.50 | 0.50 |" in text
    assert "| 0 | 0.200 | 0.100 |" in text


def test_claims_are_checked_where_the_figure_allows(tmp_path):
    rules = {"dropout_dagger": (1.0, 0.9), "vanilla_dagger": (0.5, 0.6), "safe_dagger_star": (1.0, 0.5),
             "behavior_cloning": (1.0, 0.1), "expert_labels_only": (0.0, 0.7)}
    rows = [_row("fig5", rule, 0, epoch, safety, learning, tau=0.3 if rule == "dropout_dagger" else "",
                 p=0.6 if rule == "dropout_dagger" else "")
            for rule, (safety, learning) in rules.items() for epoch in range(3)]
    text = report.markdown(write_csv(tmp_path / "results.csv", rows))
    assert "### The paper's claims" in text and "| fig5 | DropoutDAgger learns best |" in text
    assert "5 of 5 checks hold." in text
    worse = [{**r, "learning_return": -1.0} if r["rule"] == "dropout_dagger" else r for r in rows]
    # DropoutDAgger no longer learns best, nor at all, and BehaviorCloning is no longer slowest
    assert "2 of 5 checks hold." in report.markdown(write_csv(tmp_path / "worse.csv", worse))
    other = [_row("custom", "behavior_cloning", 0, 0, 1.0, 0.0)]
    assert "paper's claims" not in report.markdown(write_csv(tmp_path / "other.csv", other))


def test_report_claims_only_from_the_command_line(tmp_path, capsys):
    from dropdagger.cli import main

    rules = ("dropout_dagger", "vanilla_dagger", "safe_dagger_star", "behavior_cloning", "expert_labels_only")
    rows = [_row("fig5", rule, 0, epoch, 1.0, 0.1 * epoch, tau=0.3 if rule == "dropout_dagger" else "",
                 p=0.6 if rule == "dropout_dagger" else "") for rule in rules for epoch in range(2)]
    write_csv(tmp_path / "results.csv", rows)
    assert main(["report", str(tmp_path), "--claims"]) in (None, 0)
    out = capsys.readouterr().out
    assert "checks hold." in out and "### fig5" not in out


def test_the_burden_is_reported_where_the_table_records_it(tmp_path):
    old = [_row("gates", "hg_dagger", seed, epoch, 1.0, 0.0) for seed in (0, 1) for epoch in (0, 1)]
    assert "interventions" not in report.markdown(write_csv(tmp_path / "old.csv", old))  # tables before the columns
    burden = {(0, 0): (1.0, 0.0, 0.0), (0, 1): (0.4, 2.0, 3.0), (1, 0): (1.0, 0.0, 0.0), (1, 1): (0.2, 1.0, 6.0)}
    rows = [{**row, **dict(zip(report.BURDEN, burden[row["seed"], row["epoch"]]))} for row in old]
    (line,) = report.summarise(rows)["gates"]
    assert line["expert_share"][0] == pytest.approx((0.7 + 0.6) / 2)
    assert line["interventions"][0] == pytest.approx(0.75)
    assert line["intervention_length"][0] == pytest.approx((3.0 + 6.0) / 2)  # per seed, over its interventions
    text = report.markdown(write_csv(tmp_path / "new.csv", rows))
    assert "| expert's share | interventions per episode | intervention length (steps) |" in text
    assert "| 0.65 ± 0.05 | 0.75 ± 0.25 | 4.50 ± 1.50 |" in text

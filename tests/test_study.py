"""The fidelity study's table: what it says about each hypothesis's novices (scripts/fidelity_study.py)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location("fidelity_study", Path(__file__).parent.parent / "scripts" / "fidelity_study.py")
study = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(study)


def _row(rule: str, epoch: int, learning: float, share: float, task: str, expert: object = 400.0,
         safety: float = 400.0) -> dict:
    return {"rule": rule, "epoch": epoch, "learning_return": learning, "novice_fraction": share, "task": task,
            "expert_return": expert, "safety_return": safety}


def test_hand_over_reads_the_start_and_dropout_daggers_last_share() -> None:
    rows = [_row("behavior_cloning", 0, 100.0, 0.0, "half_cheetah/run"),
            _row("dropout_dagger", 0, 60.0, 0.0, "half_cheetah/run"),
            _row("dropout_dagger", 1, 300.0, 0.2, "half_cheetah/run"),
            _row("dropout_dagger", 2, 350.0, 0.4, "half_cheetah/run")]
    assert study.hand_over(rows) == {"epoch0_learning": pytest.approx(0.2), "dropout_drives_last": 0.4}
    # Runs from before the expert's return was recorded: BehaviorCloning's safety stands in.
    old = [{**r, "expert_return": ""} for r in rows]
    old[0]["safety_return"] = 320.0
    assert study.hand_over(old)["epoch0_learning"] == pytest.approx(80.0 / 320.0)


def test_hand_over_on_the_room_is_in_returns_and_tolerates_no_dropout_run() -> None:
    rows = [_row("vanilla_dagger", 0, -0.5, 0.9, "dubins_room/exit"), _row("vanilla_dagger", 0, 0.1, 0.9,
                                                                            "dubins_room/exit")]
    out = study.hand_over(rows)
    assert out["epoch0_learning"] == pytest.approx(-0.2) and math.isnan(out["dropout_drives_last"])
    table = [{"id": "X", "hypothesis": "h", "figure": "fig5", "distance_safety": 0.1, "distance_learning": 0.2,
              "checks_held": "1/5", "held": "", **out}, {"id": "Y", "hypothesis": "old row", "figure": "fig5",
                                                          "distance_safety": 0.1, "distance_learning": 0.3,
                                                          "checks_held": "1/5", "held": ""}]
    lines = study.markdown(table).splitlines()
    assert lines[2].endswith("| -0.20 | - |") and lines[3].endswith("| - | - |")


def _records(rule: str, safety: tuple[float, ...], learning: tuple[float, ...], seed: int = 0) -> list[dict]:
    return [{"figure": "fig5.T9", "task": "dubins_room/exit", "rule": rule, "seed": seed, "epoch": e,
             "safety_return": s, "learning_return": lr, "novice_fraction": 0.5, "expert_return": 0.9,
             "time_rollout": 30.0, "time_eval": 30.0} for e, (s, lr) in enumerate(zip(safety, learning))]


def test_tradeoff_verdict_reads_the_three_conditions_with_the_margin(tmp_path, monkeypatch) -> None:
    # Learning is the mean over epochs >= 1; safety over every epoch; margin 0.1 on the room.
    records = (_records("behavior_cloning", (1.0, 1.0), (-1.0, 0.2)) + _records("dropout_dagger", (1.0, 0.9), (0.9, 0.4))
               + _records("vanilla_dagger", (1.0, 0.6), (0.0, 0.6)))
    monkeypatch.setattr(study, "read_results", lambda path: records)
    (row,) = study.tradeoff("T9", "a setting", tmp_path)
    assert row["margin"] == 0.1 and row["behavior_cloning_learning"] == 0.2 and row["dropout_dagger_safety"] == 0.95
    assert (row["dropout_as_safe"], row["dropout_learns_more"], row["vanilla_less_safe"]) == (True, True, True)
    assert row["verdict"] == "trade-off" and row["seeds_all_three"] == 1 and row["run_minutes"] == 6.0
    records[3]["learning_return"] = 0.25  # DropoutDAgger's novice 0.05 above BehaviorCloning's: inside the margin
    (row,) = study.tradeoff("T9", "a setting", tmp_path)
    assert not row["dropout_learns_more"] and row["verdict"] == "2/3"
    assert "| T9 | a setting | 0.10 | 1.00 / 0.95 / 0.80 | 0.20 / 0.25 / 0.60 | yes | no | yes | 2/3 | 0/1 |" in \
        study.tradeoff_markdown([row])
    monkeypatch.setattr(study, "read_results", lambda path: records[:4])  # a rule missing: no verdict
    assert study.tradeoff("T9", "a setting", tmp_path) == []


def test_tradeoff_rows_run_only_the_three_rules() -> None:
    (preset,) = study.presets_of("T0", ("fig5",), study.DUBINS + study.SMALL, {})
    assert sorted(r["rule"] for r in preset["runs"]) == sorted(study.THREE)
    assert preset["dagger"] == {"epochs": 6, "episodes": 5, "eval_episodes": 25}

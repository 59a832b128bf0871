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

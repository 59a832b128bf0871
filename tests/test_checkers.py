"""Notebook 6's exercise checkers (dropdagger.teaching.tutorial.check_exercise_*) pass the worked
solutions and real runs of the loop, through `dagger.run` and `dagger.run_group` alike. The
task, the expert and the solutions' definitions are read from the notebook itself; the
catalogue of wrong and right answers is tests/test_checker_solutions.py."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from dropdagger import rules
from dropdagger.loop import dagger
from dropdagger.teaching import tutorial
from dropdagger.loop.dagger import DaggerConfig
from dropdagger.novice import NoviceConfig

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "06_course_exercises.ipynb"


def _definitions(names: set[str]) -> dict[str, Any]:
    """The notebook's imports and its top-level classes, functions and constants in `names`
    (and what they need), executed without the cells' other statements."""
    namespace: dict[str, Any] = {}
    for cell in json.loads(NOTEBOOK.read_text())["cells"]:
        if cell["cell_type"] != "code":
            continue
        lines = [line for line in "".join(cell["source"]).splitlines() if not line.startswith("%")]
        keep = []
        for node in ast.parse("\n".join(lines)).body:
            named = getattr(node, "name", None) or next((t.id for t in getattr(node, "targets", []) if
                                                         isinstance(t, ast.Name)), None)
            if isinstance(node, (ast.Import, ast.ImportFrom)) or named in names:
                keep.append(node)
        # dont_inherit: the notebook is compiled without this module's `from __future__ import annotations`
        exec(compile(ast.Module(keep, []), str(NOTEBOOK), "exec", dont_inherit=True), namespace)  # noqa: S102
    return namespace


NB = _definitions({"POINT_REACH_XML", "PointReach", "point_reach", "AnnealedDropoutDAgger", "NoisyPointReach",
                   "noisy_point_reach", "PDExpert"})


def _factory(task: type) -> Any:
    """A factory of point reach environments with the task class `task`."""
    from dm_control import mujoco
    from dm_control.rl import control

    return lambda random: control.Environment(mujoco.Physics.from_xml_string(NB["POINT_REACH_XML"]), task(random=random),
                                            time_limit=2.0)


@pytest.mark.parametrize("p_min, decay", [(0.2, 0.7), (0.0, 0.7), (0.2, 1.0), (0.7, 0.5)])
def test_exercise_1_passes_the_solution(p_min: float, decay: float) -> None:
    """The floor, annealing to 0, no annealing at all, a floor above p."""
    assert "passes" in tutorial.check_exercise_1(NB["AnnealedDropoutDAgger"](tau=0.3, p=0.6, p_min=p_min, decay=decay))


def test_exercise_2_passes_the_solution() -> None:
    assert "passes" in tutorial.check_exercise_2(NB["noisy_point_reach"])


TINY = DaggerConfig(epochs=2, episodes=3, eval_episodes=3, novice=NoviceConfig(train_epochs=3))
_LIMIT_RUNS = {"d=0": (rules.DropoutDAgger(tau=0.3, p=0.6), rules.SafeDAggerStar(tau=0.3), 0.0),
               "tau=0": (rules.DropoutDAgger(tau=0.0, p=0.6), rules.BehaviorCloning(), None),
               "p=0": (rules.DropoutDAgger(tau=0.3, p=0.0), rules.ExpertLabelsOnly(), None)}


@pytest.fixture(scope="module")
def grouped() -> dict[str, list[tuple[dagger.RunSpec, list[dict]]]]:
    """Each limit's two runs from one `dagger.run_group` call, as (spec, records)."""
    runs = {}
    for limit, (first, second, dropout) in _LIMIT_RUNS.items():
        config = TINY if dropout is None else dataclasses.replace(TINY, novice=dataclasses.replace(TINY.novice,
                                                                                                  dropout=dropout))
        specs = [dagger.RunSpec(NB["point_reach"], NB["PDExpert"](), rule, config, seed=0) for rule in (first, second)]
        runs[limit] = list(zip(specs, dagger.run_group(specs)))
    return runs


def test_exercise_3_passes_runs_of_run_group_and_of_run(grouped: dict) -> None:
    """(spec, records) from run_group, spec.rows(records) (what dagger.run returns), and a mix."""
    assert "passes" in tutorial.check_exercise_3({k: tuple(v) for k, v in grouped.items()})
    rows = {k: tuple(spec.rows(records) for spec, records in v) for k, v in grouped.items()}
    assert "passes" in tutorial.check_exercise_3(rows)
    assert "passes" in tutorial.check_exercise_3({**rows, "p=0": (rows["p=0"][0], grouped["p=0"][1])})
    alone = dagger.run(NB["point_reach"], NB["PDExpert"](), rules.ExpertLabelsOnly(), TINY, seed=0)
    keys = ("rule", "epoch", "safety_return", "learning_return", "novice_fraction", "expert_return", "dataset_size")
    assert [[r[k] for k in keys] for r in alone] == [[r[k] for k in keys] for r in rows["p=0"][1]]  # the same runs
    assert "passes" in tutorial.check_exercise_3({**rows, "p=0": (rows["p=0"][0], alone)})


def test_exercise_3_refuses_runs_that_differ_in_the_novice_or_task(grouped: dict) -> None:
    (spec_a, a), (spec_b, b) = grouped["p=0"]
    other = dataclasses.replace(spec_b, config=dataclasses.replace(TINY, novice=NoviceConfig(train_epochs=4)))
    with pytest.raises(AssertionError, match="p=0: the runs' config differs: novice.train_epochs: 3 vs 4"):
        tutorial.check_exercise_3({**grouped, "p=0": ((spec_a, a), (other, b))})
    noisy = dataclasses.replace(spec_b, task=NB["noisy_point_reach"])
    with pytest.raises(AssertionError, match="p=0: the runs' task differs"):
        tutorial.check_exercise_3({**grouped, "p=0": ((spec_a, a), (noisy, b))})
    with pytest.raises(AssertionError, match="name no rule"):
        tutorial.check_exercise_3({**grouped, "p=0": (a, b)})

"""The DAgger loop: determinism, batching across runs, resume after a kill, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from dropdagger import tasks
from dropdagger import experts, rules
from dropdagger.loop import dagger, rollout
from dropdagger.loop.dagger import DaggerConfig, RunSpec
from dropdagger.novice import NoviceConfig

TINY = DaggerConfig(epochs=3, episodes=4, eval_episodes=3, novice=NoviceConfig(train_epochs=3))
TASK = "dubins_room/exit"


IDENTITY = ("rule", "tau", "p", "dropout", "seed")


def _strip(records: list[dict]) -> list[dict]:
    """The metrics of records (no timings, no identity columns)."""
    return [{k: v for k, v in r.items() if not k.startswith("time_") and k not in IDENTITY} for r in records]


@pytest.fixture(scope="module")
def expert():
    return experts.load("dubins_room")


def test_records_have_what_the_paper_plots(expert) -> None:
    records = dagger.run(TASK, expert, rules.DropoutDAgger(), TINY, seed=0)
    assert [r["epoch"] for r in records] == [0, 1, 2]
    for key in ("safety_return", "learning_return", "safety_return_std", "learning_return_std", "novice_fraction",
                "crashes", "dataset_size", "expert_queries", "time_rollout", "time_label", "time_train", "time_eval",
                "expert_return"):
        assert key in records[0], key
    assert all(r["expert_return"] == 1.0 for r in records)  # the expert leaves from every evaluation start
    sizes = [r["dataset_size"] for r in records]
    assert sizes == sorted(sizes) and sizes[0] > 0
    assert all(r["expert_queries"] == r["combined_steps"] for r in records)  # the expert labels every state


def test_same_seed_same_results_and_seeds_differ(expert) -> None:
    a = dagger.run(TASK, expert, rules.VanillaDAgger(), TINY, seed=1)
    b = dagger.run(TASK, expert, rules.VanillaDAgger(), TINY, seed=1)
    c = dagger.run(TASK, expert, rules.VanillaDAgger(), TINY, seed=2)
    assert _strip(a) == _strip(b)
    assert _strip(a) != _strip(c)


def test_behavior_cloning_is_as_safe_as_the_expert(expert) -> None:
    records = dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0)
    assert all(r["novice_fraction"] == 0 and r["crashes"] == 0 and r["safety_return"] == 1.0 for r in records)
    elo = dagger.run(TASK, expert, rules.ExpertLabelsOnly(), TINY, seed=0)
    assert all(r["novice_fraction"] == 1 for r in elo)


# A fixed update budget spans one pass of some runs' data and two of others'.
FIXED_STEPS = DaggerConfig(epochs=2, episodes=4, eval_episodes=2, novice=NoviceConfig(train_steps=12, warm_start=True))


@pytest.mark.parametrize("config", [TINY, FIXED_STEPS], ids=["passes", "fixed_steps"])
def test_batched_group_equals_separate_runs(expert, config: DaggerConfig) -> None:
    specs = [RunSpec(TASK, expert, rules.ExpertLabelsOnly(), config, seed=4),  # the most data: 1 pass at epoch 0
             RunSpec(TASK, expert, rules.DropoutDAgger(tau=0.5), config, seed=0),
             RunSpec(TASK, expert, rules.SafeDAggerStar(), config, seed=3)]
    together = dagger.run_group(specs)
    alone = [dagger.run(s.task, expert, type(s.rule)(**s.rule.params()), config, s.seed) for s in specs]
    assert [_strip(r) for r in together] == [_strip(r) for r in alone]


def test_safe_dagger_labels_only_where_it_queries(expert) -> None:
    config = DaggerConfig(epochs=3, episodes=6, eval_episodes=2, novice=NoviceConfig(train_epochs=5))
    records = dagger.run(TASK, expert, rules.SafeDAgger(tau=0.3, epochs=5), config, seed=0)
    first = records[0]
    assert first["expert_queries"] == first["combined_steps"] and first["novice_fraction"] == 0
    for r in records:
        assert r["expert_queries"] == round(r["combined_steps"] * (1 - r["novice_fraction"]))


def test_user_factory_task(expert) -> None:
    def make(random: int):  # called as factory(random=seed), as a dm_control SUITE factory
        return tasks.load("dubins_room", "exit", task_kwargs={"random": random, "sigma_1": 0.0, "sigma_2": 0.0})

    records = dagger.run(make, expert, rules.BehaviorCloning(), DaggerConfig(epochs=1, episodes=2, eval_episodes=2,
                                                                              novice=NoviceConfig(train_epochs=1)))
    assert len(records) == 1


def test_resume_after_kill_gives_the_same_results(tmp_path: Path, expert) -> None:
    config = DaggerConfig(epochs=5, episodes=4, eval_episodes=2, novice=NoviceConfig(train_epochs=30))
    reference = dagger.run(TASK, expert, rules.DropoutDAgger(), config, seed=5, out=tmp_path / "reference")
    out = tmp_path / "killed"
    script = textwrap.dedent(f"""
        from dropdagger import experts, rules
        from dropdagger.loop import dagger, rollout
        from dropdagger.loop.dagger import DaggerConfig
        from dropdagger.novice import NoviceConfig
        config = DaggerConfig(epochs=5, episodes=4, eval_episodes=2, novice=NoviceConfig(train_epochs=30))
        dagger.run({TASK!r}, experts.load("dubins_room"), rules.DropoutDAgger(), config, seed=5, out={str(out)!r})
    """)
    process = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "OMP_NUM_THREADS": "1"})
    checkpoint = out / "checkpoint.pt"
    killed_at = None
    deadline = time.time() + 120
    while time.time() < deadline and process.poll() is None:
        if checkpoint.exists():
            epoch = torch.load(checkpoint, weights_only=True)["epoch"]
            if epoch >= 2:
                process.send_signal(signal.SIGKILL)
                killed_at = epoch
                break
        time.sleep(0.02)
    process.wait()
    assert killed_at is not None and killed_at < 5, "the run was not killed between epochs"
    resumed = dagger.run(TASK, expert, rules.DropoutDAgger(), config, seed=5, out=out)
    assert _strip(resumed) == _strip(reference)
    assert (out / "results.csv").read_text().count("\n") == 6


def test_output_directory_of_another_configuration_is_refused(tmp_path: Path, expert) -> None:
    dagger.run(TASK, expert, rules.BehaviorCloning(), DaggerConfig(epochs=1, episodes=1, eval_episodes=1,
               novice=NoviceConfig(train_epochs=1)), seed=0, out=tmp_path)
    with pytest.raises(ValueError, match="another configuration"):
        dagger.run(TASK, expert, rules.VanillaDAgger(), TINY, seed=0, out=tmp_path)


@pytest.mark.parametrize("kwargs, match", [
    ({"epochs": 0}, "epochs"), ({"episodes": -1}, "episodes"), ({"eval_episodes": 1.5}, "eval_episodes"),
])
def test_bad_config(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DaggerConfig(**kwargs)


def test_unknown_task_is_refused(expert) -> None:
    with pytest.raises(ValueError, match="valid tasks"):
        dagger.run("dubins/exit", expert, rules.BehaviorCloning(), TINY)
    with pytest.raises(ValueError, match="sigma_1"):
        dagger.run(TASK, expert, rules.BehaviorCloning(), DaggerConfig(task_kwargs={"sigma_1": -1.0}))


def test_rollouts_are_lockstep_batches(expert) -> None:
    calls = []
    batch = rollout.EnvBatch(rollout.env_factory(TASK), 3)

    class Counting(rollout.ExpertController):
        def __call__(self, novice_obs, expert_obs, episodes):
            calls.append(len(novice_obs))
            return super().__call__(novice_obs, expert_obs, episodes)

    rollouts = rollout.run_episodes(batch, [1, 2, 3, 4, 5], Counting(expert))
    assert max(calls) == 3 and sum(calls) == rollouts.steps == rollouts.lengths.sum()
    assert (rollouts.returns == 1.0).all() and not rollouts.crashed.any()
    assert len(rollouts.observations) == rollouts.steps


def test_rollout_drives_the_loops_episodes_of_an_epoch(expert) -> None:
    """`rollout` builds its phase as the loop does (`rollout.phase`): with the loop's novice of
    epoch 0 (untrained, of the run's seed) it drives the same combined episodes and novice share."""
    from dropdagger.novice import make_novice

    rule = rules.DropoutDAgger(tau=0.6, p=0.3)
    config = DaggerConfig(epochs=1, episodes=4, eval_episodes=2, novice=NoviceConfig(train_epochs=2))
    (record,) = dagger.run(TASK, expert, rule, config, seed=5)
    view = rollout.View.of(rollout.env_factory(TASK).probe())
    novice = make_novice(view.obs_size, view.act_size, config.novice, seed=5)
    again = rollout.rollout(TASK, expert, novice, rules.DropoutDAgger(tau=0.6, p=0.3), 4, seed=5, epoch=0)
    assert 0 < record["novice_fraction"] < 1
    assert again.returns.mean() == record["safety_return"] and again.steps == record["combined_steps"]
    assert again.novice_steps / again.steps == record["novice_fraction"]


def test_discrete_task_runs_every_rule() -> None:
    task = "dubins_room/exit_discrete"
    expert = experts.load("dubins_room", env=dagger.env_factory(task)(random=0))
    config = DaggerConfig(epochs=2, episodes=3, eval_episodes=2, novice=NoviceConfig(train_epochs=2))
    for rule in (rules.DropoutDAgger(tau=0.5), rules.SafeDAggerStar(tau=0.5), rules.VanillaDAgger(),
                 rules.BehaviorCloning(), rules.ExpertLabelsOnly(), rules.EnsembleDAgger(tau=0.5, chi=0.3),
                 rules.SafeDAgger(tau=0.5, epochs=2)):
        records = dagger.run(task, expert, rule, config, seed=0)
        assert len(records) == 2, rule.id
    bc = dagger.run(task, expert, rules.BehaviorCloning(), config, seed=0)
    assert all(r["safety_return"] == 1.0 for r in bc)


def test_concrete_novice_records_its_learned_rates(expert, tmp_path: Path) -> None:
    config = DaggerConfig(epochs=2, episodes=3, eval_episodes=2,
                          novice=NoviceConfig(train_epochs=2, concrete=True, concrete_init=0.2))
    records = dagger.run(TASK, expert, rules.DropoutDAgger(), config, seed=0, out=tmp_path)
    rates = [[r[f"dropout_rate_{i}"] for i in range(4)] for r in records]
    assert all(0 < x < 1 for row in rates for x in row) and rates[0] != [0.2] * 4
    assert dagger.load_run(tmp_path)["novice"].config.concrete

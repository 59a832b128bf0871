"""Gates with a mode per episode (HG-DAgger, LazyDAgger, ThriftyDAgger): hysteresis on hand-made
queries, the labels they keep, the expert's burden as the loop counts it, ThriftyDAgger's
targets and calibration, and exact resumption with their learned parts in the checkpoint."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from dropdagger import experts, rules
from dropdagger.loop import dagger
from dropdagger.rules import gates
from dropdagger.loop.dagger import DaggerConfig
from dropdagger.novice import NoviceConfig
from dropdagger.loop.rollout import Step, _Tally
from dropdagger.rules import Query, make_rule

TASK = "dubins_room/exit"
SMALL = DaggerConfig(epochs=3, episodes=3, eval_episodes=2, novice=NoviceConfig(train_steps=30),
                     task_kwargs={"speed": 5.0, "time_limit": 20.0})


def _query(novice, expert, episodes, samples=None, pose=None) -> Query:
    novice, expert = np.asarray(novice, float).reshape(-1, 1), np.asarray(expert, float).reshape(-1, 1)
    return Query(1, np.zeros((len(expert), 3)), novice, expert, samples, np.random.default_rng(0),
                 episodes=np.asarray(episodes), expert_observation=None if pose is None else {"pose": np.asarray(pose)})


def test_hg_dagger_takes_over_above_tau_and_hands_back_at_tau_back_per_episode() -> None:
    rule = make_rule("hg_dagger", tau=0.6, tau_back=0.3)
    rule.begin_episodes(np.array([0, 1]))
    steps = [([1.0, 0.0], [True, False]),   # episode 0: 1.0 > tau, the expert takes over
             ([0.5, 0.5], [True, False]),   # 0.5: above tau_back, the expert keeps driving; episode 1 stays
             ([0.2, 0.7], [False, True])]   # 0.2 <= tau_back: hands back; episode 1 is taken over
    for gap, expert_drives in steps:
        decision = rule.decide(_query(gap, [0.0, 0.0], [0, 1]))
        np.testing.assert_array_equal(decision.novice_acted, np.logical_not(expert_drives))
        np.testing.assert_array_equal(decision.expert_queried, expert_drives)  # only intervention steps labelled
    rule.begin_episodes(np.array([1]))  # a new episode in that id starts with the novice
    assert rule.decide(_query([0.5], [0.0], [1])).novice_acted.all()


def test_hg_dagger_clearance_reads_the_expert_pose_and_refuses_tasks_without_one() -> None:
    rule = make_rule("hg_dagger", tau=0.6, tau_back=0.3, clearance=10.0)
    near, far = [5.0, 50.0, 0.0], [50.0, 50.0, 0.0]
    decision = rule.decide(_query([0.0, 0.0], [0.0, 0.0], [0, 1], pose=[near, far]))
    np.testing.assert_array_equal(decision.novice_acted, [False, True])
    with pytest.raises(ValueError, match="pose"):
        rule.decide(_query([0.0], [0.0], [0]))
    with pytest.raises(ValueError, match="tau_back"):
        make_rule("hg_dagger", tau=0.3, tau_back=0.5)


def test_lazy_dagger_drives_the_expert_with_noise_and_labels_its_own_action() -> None:
    rule = make_rule("lazy_dagger", noise=0.5)  # untrained classifier: every state deemed unsafe
    decision = rule.decide(_query([0.0, 0.0], [0.2, -0.2], [0, 1]))
    assert not decision.novice_acted.any() and decision.expert_queried.all()
    assert np.all(decision.action != [[0.2], [-0.2]])
    quiet = make_rule("lazy_dagger", noise=0.0).decide(_query([0.0, 0.0], [0.2, -0.2], [0, 1]))
    np.testing.assert_array_equal(quiet.action, [[0.2], [-0.2]])


def test_the_burden_counts_hand_overs_and_intervention_lengths() -> None:
    tally = _Tally(2, False)
    # episode 0: N E E N E (two hand-overs, interventions of 2 and 1 steps); episode 1: E E N (none)
    plan = [[True, False], [False, False], [False, True], [True, True], [False, True]]
    for t, novice in enumerate(plan):
        episodes = np.array([0, 1]) if t < 3 else np.array([0])
        acted = np.array(novice)[: len(episodes)]
        tally.decided(Step(np.zeros((len(episodes), 1)), acted, ~acted), np.zeros((len(episodes), 2)), episodes)
    burden = tally.rollouts(SimpleNamespace(obs_size=2, label_size=1), 0.0).burden()
    assert burden["interventions"] == 1.0  # 2 hand-overs over 2 episodes
    assert burden["intervention_length"] == 1.5
    assert burden["expert_share"] == 5 / 8


def test_thrifty_targets_discount_the_steps_to_the_next_success_per_episode() -> None:
    # two episodes interleaved as the lockstep loop records them; episode 0 succeeds at its third step
    def step(episodes, rewards):
        n = len(episodes)
        return (np.array(episodes), np.zeros((n, 1), np.float32), np.zeros((n, 1)), np.array(rewards),
                np.zeros((n, 1)), np.ones(n, bool))

    steps = [step([0, 1], [0.0, 0.0]), step([0, 1], [0.0, -1.0]), step([0], [1.0])]
    episodes, _, _, target, _, _ = gates._targets(steps, 0.5, 0.9)
    np.testing.assert_array_equal(episodes, [0, 0, 0, 1, 1])
    np.testing.assert_allclose(target, [0.81, 0.9, 1.0, 0.0, 0.0])


@pytest.mark.parametrize("alpha", [0.1, 0.3])
def test_thrifty_calibration_gives_the_expert_its_share_on_the_recorded_episodes(alpha: float) -> None:
    rng = np.random.default_rng(1)
    episodes = np.repeat(np.arange(20), 100)
    novelty, risk = rng.exponential(size=2000), rng.uniform(size=2000)
    close = rng.uniform(size=2000) < 0.5
    delta, beta = gates.calibrate(novelty, risk, close, episodes, alpha)
    share = gates.expert_share((novelty > delta) | (risk > beta), close, episodes)
    assert alpha - 0.01 <= share <= alpha


def _run(rule: str, out: Path | None = None, **params: object) -> list[dict]:
    return dagger.run(TASK, experts.load("dubins_room"), make_rule(rule, **params), SMALL, seed=3, out=out)


def _metrics(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("time_")} for r in records]


@pytest.mark.parametrize("rule,params", [("thrifty_dagger", {"fit_steps": 50, "n": 4}),
                                         ("lazy_dagger", {"epochs": 5}), ("hg_dagger", {})])
def test_a_gate_run_killed_mid_epoch_resumes_to_the_uninterrupted_results(tmp_path: Path, monkeypatch, rule: str,
                                                                          params: dict) -> None:
    reference = _run(rule, tmp_path / "reference", **params)
    assert all(0.0 <= r["expert_share"] <= 1.0 and r["interventions"] >= 0 for r in reference)
    finish = dagger._Run.finish

    def dies_in_epoch_2(run, *args, **kwargs):
        if run.epoch == 2:  # after epoch 2's episodes, before its fit and checkpoint
            raise KeyboardInterrupt
        return finish(run, *args, **kwargs)

    monkeypatch.setattr(dagger._Run, "finish", dies_in_epoch_2)
    with pytest.raises(KeyboardInterrupt):
        _run(rule, tmp_path / "killed", **params)
    monkeypatch.setattr(dagger._Run, "finish", finish)
    state = torch.load(tmp_path / "killed" / "checkpoint.pt", weights_only=True)
    assert state["epoch"] == 2
    if rule != "hg_dagger":  # the learned parts are in the checkpoint, and load_run gives them back
        assert state["rule"]["net"] and dagger.load_run(tmp_path / "killed")["rule"]["net"]
    else:
        assert dagger.load_run(tmp_path / "killed")["rule"] == {}
    assert _metrics(_run(rule, tmp_path / "killed", **params)) == _metrics(reference)


SMOKE = ["dagger.epochs=1", "dagger.episodes=1", "dagger.eval_episodes=1", "novice.train_steps=2",
         "task_kwargs.time_limit=1.0"]


def test_the_gates_preset_runs_every_rule_on_its_three_tasks_at_a_smoke_size(tmp_path: Path) -> None:
    from dropdagger import experiments
    from dropdagger.results import report
    from dropdagger.util.tables import read_results

    table = experiments.reproduce(["gates"], [0], tmp_path, overrides=SMOKE, progress=False, plot=False, threads=1)
    rows = read_results(table)
    figures = {r["figure"] for r in rows}
    assert figures == {"gates_dubins5", "gates_dubins10", "gates_cheetah"}
    for figure in figures:
        assert len({r["rule"] for r in rows if r["figure"] == figure}) >= 8
    assert all(r["expert_share"] == pytest.approx(1 - r["novice_fraction"]) for r in rows)
    assert "interventions per episode" in report.markdown(table)


CALIBRATION = {"figure": "calibration", "task": TASK,
               "task_kwargs": {"sigma_1": 10.0, "sigma_2": 1.0, "speed": 5.0, "time_limit": 60.0},
               "dagger": {"epochs": 8, "episodes": 20, "eval_episodes": 5},
               "novice": {"hidden": [64, 64, 32], "train_steps": 100, "batch_size": 32, "warm_start": True},
               "runs": [{"rule": "thrifty_dagger", "alpha": 0.1, "tau_back": 0.3},
                        {"rule": "thrifty_dagger", "alpha": 0.3, "tau_back": 0.3}]}
TOLERANCE = 0.03
"""docs/gates.md: the expert's share over epochs 2..7, mean over three seeds, lies within this of alpha."""


@pytest.mark.slow
def test_thrifty_dagger_gives_the_expert_its_target_share_at_two_alphas(tmp_path: Path) -> None:
    from dropdagger import experiments
    from dropdagger.util.tables import read_results

    rows = read_results(experiments.reproduce([CALIBRATION], [0, 1, 2], tmp_path, progress=False, plot=False))
    for alpha in (0.1, 0.3):
        shares = [r["expert_share"] for r in rows if f"alpha{alpha}_" in r["setting"] and r["epoch"] >= 2]
        assert len(shares) == 18
        assert abs(np.mean(shares) - alpha) <= TOLERANCE, (alpha, shares)


def test_the_burden_figure_names_each_gate_by_the_knobs_it_sets_and_needs_the_columns(tmp_path: Path) -> None:
    from dropdagger.results import curves, frontier

    row = {"figure": "gates", "rule": "hg_dagger", "tau": 1.0, "p": "", "dropout": 0.05,
           "setting": "hg_dagger_clearance10.0_room_size100.0_tau1.0_tau_back0.3_d0.05-624d0c10af"}
    assert curves.short_label(row) == "HG-DAgger clearance=10.0 tau=1.0"
    plain = {**row, "setting": "hg_dagger_clearance0.0_room_size100.0_tau1.0_tau_back0.3_d0.05-0123456789"}
    dropout = {**row, "rule": "dropout_dagger", "p": 0.9, "setting": "dropout_dagger_acts_withmean_n50_p0.9_tau1.0_d0.05-1"}
    labels = sorted(label for _, label, _ in curves.lines([row, plain, dropout]).values())
    assert labels == ["DropoutDAgger p=0.9 tau=1.0", "HG-DAgger clearance=0.0 tau=1.0", "HG-DAgger clearance=10.0 tau=1.0"]
    rows = [{**row, "seed": seed, "epoch": epoch, "safety_return": 1.0, "learning_return": 0.5 * seed,
             "novice_fraction": 0.6, "expert_share": 0.4, "interventions": 2.0, "intervention_length": 3.0}
            for seed in (0, 1) for epoch in (0, 1)]
    (path,) = frontier.plot_burden(rows, tmp_path)
    assert path.name == "gates_burden.png" and path.stat().st_size > 0
    with pytest.raises(ValueError, match="burden"):
        frontier.plot_burden([{k: v for k, v in r.items() if k != "expert_share"} for r in rows], tmp_path)


def test_the_gates_figures_are_drawn_with_their_own_panels_and_titles() -> None:
    from dropdagger import presets

    entry = presets.shipped_figure("gates_dubins5")
    assert entry["title"] == "Every gate: Dubins room, 5 m/s" and "interventions" in entry["panels"]
    assert presets.shipped_figure("fig5") == presets.load_preset("fig5")
    assert presets.shipped_figure("my_own_figure") == {}


QUIET_GATES = """
import warnings
from dropdagger import experts, rules
from dropdagger.loop import dagger
from dropdagger.loop.dagger import DaggerConfig
from dropdagger.novice import NoviceConfig

config = DaggerConfig(epochs=2, episodes=2, eval_episodes=1, novice=NoviceConfig(train_steps=20),
                      task_kwargs={"time_limit": 6.0})
expert = experts.load("dubins_room")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for rule in (rules.SafeDAgger(epochs=2), rules.LazyDAgger(epochs=2), rules.ThriftyDAgger(fit_steps=20)):
        dagger.run("dubins_room/exit", expert, rule, config, seed=0)
print([str(w.message)[:80] for w in caught])
"""


def test_the_learned_parts_read_the_read_only_arrays_without_a_warning() -> None:
    """The arrays handed to rules are read-only; the networks that learn from them copy, so torch
    has nothing to warn about (it would warn once per process: a fresh one)."""
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-c", QUIET_GATES], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "not writable" not in result.stdout + result.stderr, result.stdout

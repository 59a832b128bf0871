"""Decision rules: exact decisions on hand-made distributions and the paper's limits."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
import pytest

from dropdagger import rules
from dropdagger.novice import Novice, NoviceConfig
from dropdagger.rules import Query, make_rule


def _query(novice_action, expert_action, samples=None, epoch=0, seed=0) -> Query:
    novice_action, expert_action = np.asarray(novice_action, float), np.asarray(expert_action, float)
    return Query(epoch, np.zeros((len(expert_action), 3)), novice_action, expert_action,
                 None if samples is None else np.asarray(samples, float), np.random.default_rng(seed))


def test_ids_are_stable() -> None:
    assert set(rules.RULES) == {"behavior_cloning", "expert_labels_only", "vanilla_dagger", "safe_dagger_star",
                                "dropout_dagger", "ensemble_dagger", "safe_dagger", "hg_dagger", "lazy_dagger",
                                "thrifty_dagger"}


def test_dropout_dagger_exact_decisions() -> None:
    expert = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    # 5 samples per state: state 0 has 3/5 inside the 0.5-ball, state 1 has 2/5, state 2 has 5/5.
    samples = np.zeros((5, 3, 2))
    samples[:, 0] = [[0.1, 0], [0, 0.2], [0.3, 0.3], [2, 0], [0, -3]]
    samples[:, 1] = [[1.1, 1], [1, 1.4], [3, 3], [-1, 1], [1, 4]]
    samples[:, 2] = 0.01
    rule = rules.DropoutDAgger(tau=0.5, p=0.6, n=5)
    decision = rule.decide(_query(np.zeros((3, 2)), expert, samples))
    np.testing.assert_array_equal(decision.novice_acted, [True, False, True])
    np.testing.assert_allclose(decision.action[0], samples[:, 0].mean(0))  # the mean sample acts
    np.testing.assert_allclose(decision.action[1], expert[1])
    np.testing.assert_allclose(rule.p_hat(samples, expert, 0.5), [0.6, 0.4, 1.0])
    assert decision.expert_queried.all()


def test_dropout_dagger_max_norm_ball_is_tau_per_dimension() -> None:
    expert = np.zeros((2, 6))
    # State 0: every sample 0.25 off in all six dimensions (L2 0.61 > 0.3, max 0.25 <= 0.3); state 1:
    # one dimension 0.35 off.
    samples = np.zeros((4, 2, 6))
    samples[:, 0] = 0.25
    samples[:, 1, 0] = 0.35
    q = _query(np.zeros((2, 6)), expert, samples)
    assert not rules.DropoutDAgger(tau=0.3, p=0.6, n=4).novice_acts(q).any()
    np.testing.assert_array_equal(rules.make_rule("dropout_dagger", tau=0.3, p=0.6, n=4, norm="max").novice_acts(q),
                                  [True, False])
    assert rules.DropoutDAgger().params()["norm"] == "l2"  # an identity records it; names leave the default out
    from dropdagger.loop.identity import name_form
    assert "norm" not in name_form({"rule": "dropout_dagger", "rule_params": rules.DropoutDAgger().params()})["rule_params"]
    assert rules.DropoutDAgger(norm="max").params()["norm"] == "max"
    with pytest.raises(ValueError, match="norm"):
        rules.DropoutDAgger(norm="l1")


def test_safe_dagger_star_and_boundaries() -> None:
    decision = rules.SafeDAggerStar(tau=0.5).decide(_query([[0.3, 0.4], [0.3, 0.41]], [[0, 0], [0, 0]]))
    np.testing.assert_array_equal(decision.novice_acted, [True, False])  # distance 0.5 <= tau


def test_behavior_cloning_and_expert_labels_only() -> None:
    q = _query(np.ones((4, 2)), np.zeros((4, 2)))
    bc, elo = rules.BehaviorCloning().decide(q), rules.ExpertLabelsOnly().decide(q)
    assert not bc.novice_acted.any() and (bc.action == 0).all()
    assert elo.novice_acted.all() and (elo.action == 1).all()


def test_vanilla_dagger_schedule() -> None:
    rule = rules.VanillaDAgger(beta_0=1.0, decay=0.63)
    assert rule.beta(0) == 1.0 and rule.beta(9) == pytest.approx(0.63**9)
    assert rule.beta(10) == pytest.approx(0.0098, abs=1e-4)  # "down to 0.01 by the tenth epoch"
    for epoch in (0, 2, 5):
        q = _query(np.ones((20000, 1)), np.zeros((20000, 1)), epoch=epoch)
        fraction = rule.decide(q).novice_acted.mean()
        assert fraction == pytest.approx(1 - rule.beta(epoch), abs=0.015)


def test_ensemble_dagger() -> None:
    expert = np.zeros((2, 1))
    samples = np.zeros((4, 2, 1))
    samples[:, 0, 0] = [0.1, 0.1, 0.1, 0.1]   # close and certain
    samples[:, 1, 0] = [-0.5, 0.5, -0.5, 0.5]  # mean on the expert, but spread 0.5
    decision = rules.EnsembleDAgger(tau=0.2, chi=0.1, n=4).decide(_query(np.zeros((2, 1)), expert, samples))
    np.testing.assert_array_equal(decision.novice_acted, [True, False])


def _trained_novice(dropout: float) -> tuple[Novice, np.ndarray]:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 3))
    novice = Novice(3, 2, NoviceConfig(train_epochs=3, dropout=dropout))
    novice.fit(x, np.tanh(x[:, :2]))
    return novice, rng.normal(size=(64, 3))


def _dropout_query(novice: Novice, obs: np.ndarray, n: int, expert: np.ndarray) -> Query:
    return Query(0, obs, novice.act(obs), expert, novice.sample(obs, n), np.random.default_rng(0))


def test_limit_d0_is_safe_dagger_star() -> None:
    novice, obs = _trained_novice(dropout=0.0)
    expert = np.tanh(obs[:, :2]) + np.random.default_rng(1).normal(0, 0.3, (64, 2))
    q = _dropout_query(novice, obs, 20, expert)
    dropout = rules.DropoutDAgger(tau=0.3, p=0.6, n=20).decide(q)
    star = rules.SafeDAggerStar(tau=0.3).decide(q)
    np.testing.assert_array_equal(dropout.novice_acted, star.novice_acted)
    assert 0 < star.novice_acted.mean() < 1
    np.testing.assert_allclose(dropout.action, star.action, atol=1e-6)


def test_limit_tau0_is_behavior_cloning_and_p0_is_expert_labels_only() -> None:
    novice, obs = _trained_novice(dropout=0.1)
    expert = np.tanh(obs[:, :2])
    q = _dropout_query(novice, obs, 30, expert)
    assert not rules.DropoutDAgger(tau=0.0, p=0.6, n=30).decide(q).novice_acted.any()
    assert rules.DropoutDAgger(tau=0.3, p=0.0, n=30).decide(q).novice_acted.all()


def test_a_new_rule_in_a_few_lines() -> None:
    @dataclasses.dataclass
    class FirstDimension(rules.DecisionRule):
        id: ClassVar[str] = "first_dimension"
        tau: float = 0.1

        def novice_acts(self, q: Query) -> np.ndarray:
            return np.abs(q.novice_action[:, 0] - q.expert_action[:, 0]) <= self.tau

    rules.register(FirstDimension)
    try:
        decision = make_rule("first_dimension", tau=0.2).decide(_query([[0.1, 5.0], [0.5, 0.0]], [[0, 0], [0, 0]]))
        np.testing.assert_array_equal(decision.novice_acted, [True, False])
    finally:
        del rules.RULES["first_dimension"]


def test_safe_dagger_learns_where_to_trust_the_novice() -> None:
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(2000, 3))
    novice = Novice(3, 1, NoviceConfig(train_epochs=1, dropout=0.0))
    expert = np.where(obs[:, :1] > 0, 2.0, 0.0) + novice.act(obs)  # the novice is off where x0 > 0
    rule = rules.SafeDAgger(tau=0.5, epochs=30)
    q0 = Query(0, obs, novice.act(obs), expert, None, rng)
    assert not rule.decide(q0).novice_acted.any()  # untrained: never trusted
    rule.fit(novice, obs, expert, seed=0)
    decision = rule.decide(q0)
    truth = obs[:, 0] <= 0
    assert (decision.novice_acted == truth).mean() > 0.95
    np.testing.assert_array_equal(decision.expert_queried, ~decision.novice_acted)
    clone = rules.SafeDAgger(tau=0.5)
    clone.load_state_dict(rule.state_dict())
    np.testing.assert_array_equal(clone.decide(q0).novice_acted, decision.novice_acted)


@pytest.mark.parametrize("rule_id, params, match", [
    ("dropout_dagger", {"tau": -0.1}, "tau"),
    ("dropout_dagger", {"p": 1.5}, "p must"),
    ("dropout_dagger", {"p": -0.1}, "p must"),
    ("dropout_dagger", {"n": 0}, "n"),
    ("safe_dagger_star", {"tau": -1}, "tau"),
    ("vanilla_dagger", {"decay": 0.0}, "lambda"),
    ("vanilla_dagger", {"decay": 1.5}, "lambda"),
    ("vanilla_dagger", {"beta_0": 2.0}, "beta_0"),
    ("ensemble_dagger", {"chi": -1}, "chi"),
    ("dropout_dagger", {"d": 0.1}, "valid"),
    ("dropout", {}, "valid rules"),
])
def test_bad_hyperparameters(rule_id: str, params: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_rule(rule_id, **params)


LEVELS = rules.DiscreteActions((-1.0, 0.0, 1.0))


def _discrete_query(novice_action, expert_action, samples=None) -> Query:
    return Query(0, np.zeros((len(expert_action), 3)), np.asarray(novice_action), np.asarray(expert_action),
                 None if samples is None else np.asarray(samples), np.random.default_rng(0), LEVELS)


def test_discrete_dropout_dagger_exact_decisions() -> None:
    samples = np.array([[0, 2, 1], [0, 2, 1], [0, 1, 1], [1, 1, 2], [0, 1, 1]])  # (N=5, B=3)
    expert = np.array([0, 2, 1])
    q = _discrete_query(np.array([0, 0, 0]), expert, samples)
    # state 0: 4/5 samples pick the expert's action 0; state 1: 2/5 pick 2; state 2: 4/5 pick 1.
    np.testing.assert_allclose(rules.DropoutDAgger.p_hat(samples, expert, 0.5, LEVELS), [0.8, 0.4, 0.8])
    decision = rules.DropoutDAgger(tau=0.5, p=0.6, n=5).decide(q)
    np.testing.assert_array_equal(decision.novice_acted, [True, False, True])
    np.testing.assert_array_equal(decision.action, [0, 2, 1])  # the majority acts; the expert elsewhere
    # tau over the metric on the action set: level 1 (0 rad/s) is within 1.0 of level 2 (+1 rad/s).
    wide = rules.DropoutDAgger(tau=1.0, p=0.6, n=5).decide(q)
    np.testing.assert_array_equal(wide.novice_acted, [True, True, True])
    np.testing.assert_array_equal(wide.action, [0, 1, 1])


def test_discrete_majority_and_spread() -> None:
    samples = np.array([[2, 0], [2, 1], [1, 1], [2, 0]])
    np.testing.assert_array_equal(LEVELS.center(samples), [2, 0])  # ties go to the lowest index
    np.testing.assert_allclose(LEVELS.spread(samples), [0.25, 0.5])
    np.testing.assert_allclose(LEVELS.distance(np.array([0, 2]), np.array([2, 2])), [2.0, 0.0])


def test_discrete_safe_dagger_star_vanilla_bc_elo() -> None:
    q = _discrete_query(np.array([1, 2, 0]), np.array([2, 2, 2]))
    np.testing.assert_array_equal(rules.SafeDAggerStar(tau=1.0).decide(q).novice_acted, [True, True, False])
    np.testing.assert_array_equal(rules.BehaviorCloning().decide(q).action, [2, 2, 2])
    np.testing.assert_array_equal(rules.ExpertLabelsOnly().decide(q).action, [1, 2, 0])
    assert rules.VanillaDAgger().decide(q).action.shape == (3,)


@pytest.mark.parametrize("rule, params, match", [
    ("dropout_dagger", {"tau": "0.3"}, "tau"), ("dropout_dagger", {"tau": None}, "tau"),
    ("dropout_dagger", {"n": True}, "n"), ("vanilla_dagger", {"decay": "x"}, "lambda"),
    ("safe_dagger", {"epochs": 0}, "epochs"), ("safe_dagger", {"epochs": 2.5}, "epochs"),
])
def test_non_numbers_are_refused_with_the_name(rule: str, params: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_rule(rule, **params)

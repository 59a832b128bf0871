"""The checkers of notebook 6's exercises (re-exported by `dropdagger.teaching.tutorial`). Each tests an
answer by differential testing: it draws many random cases the notebook does not show, runs
the student's answer and a reference implementation on every one, and raises AssertionError
naming the first case where they differ (or the contract the answer breaks); otherwise it
returns a one-line verdict. Exercise 2's checker lives in `dropdagger.teaching.task_checker`."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dropdagger.teaching.task_checker import check_exercise_2  # noqa: F401 - one place for the three checkers

CASES = 400
"""The random cases exercise 1's checker draws (besides the rule's own setting at every epoch)."""


# --- exercise 1: a rule with a schedule -------------------------------------------------------------
def reference_threshold(p: float, p_min: float, decay: float, epoch: int) -> float:
    """The annealed threshold p_i = max(p_min, p * decay**epoch)."""
    return max(p_min, p * decay**epoch)


def reference_p_hat(samples: np.ndarray, expert_action: np.ndarray, tau: float) -> np.ndarray:
    """The share of samples (N, B, A) within L2 distance tau of the expert's action (B, A)."""
    return (np.sqrt(((samples - expert_action[None]) ** 2).sum(-1)) <= tau).mean(0)


def _floor_epoch(p: float, p_min: float, decay: float) -> int:
    """The first epoch whose threshold is the floor p_min (200 where it is never reached)."""
    return next((e for e in range(200) if p * decay**e <= p_min), 200)


def _setting(rng: np.random.Generator) -> dict[str, float | int]:
    """Random hyperparameters and an epoch: ties-prone round values as often as arbitrary ones,
    epoch 0, the floor's epoch and the ones around it as often as any other."""
    tau = float(rng.choice([0.0, 0.125, 0.25, 0.5, 1.0, 0.3, rng.uniform(0.05, 1.5)]))
    p = float(rng.choice([0.0, 0.25, 0.5, 0.6, 0.75, 1.0, rng.uniform(0.0, 1.0)]))
    p_min = float(rng.choice([0.0, 0.125, 0.2, p, min(1.0, p + 0.25), rng.uniform(0.0, p)]))
    decay = float(rng.choice([1.0, 0.5, 0.7, 0.9, rng.uniform(0.2, 1.0)]))
    floor = _floor_epoch(p, p_min, decay)
    epoch = int(rng.choice([0, 0, floor, floor + 1, max(floor - 1, 0), rng.integers(1, 30), 60]))
    return {"tau": tau, "p": p, "p_min": p_min, "decay": decay, "n": int(rng.choice([1, 2, 5, 16, 50])), "epoch": epoch}


def _query(rng: np.random.Generator, tau: float, threshold: float, n: int, epoch: int) -> Any:
    """A query of a few states, each with a chosen number of its n samples inside the tau-ball
    (often the count that ties the threshold, or one off it), some exactly on its boundary
    (dyadic tau and actions make the distance exact); the samples lean to one side, so their
    mean is neither the expert's action nor the novice's deterministic one (2 away)."""
    from dropdagger import rules

    b, a = int(rng.choice([1, 2, 5, 16])), int(rng.choice([1, 2, 3, 6]))
    expert = rng.integers(-8, 9, (b, a)) / 8.0
    tie = int(np.ceil(threshold * n - 1e-9))
    inside = np.clip([rng.choice([0, n, tie, tie - 1, tie + 1, rng.integers(0, n + 1)]) for _ in range(b)], 0, n)
    lean = rng.normal(size=(b, a))
    direction = lean[None] / np.linalg.norm(lean, axis=-1)[None, :, None] + 0.6 * rng.normal(size=(n, b, a))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    radius = np.where(np.arange(n)[:, None] < inside[None], rng.uniform(0.0, 0.97, (n, b)), rng.uniform(1.03, 3.0, (n, b)))
    samples = expert[None] + (radius * max(tau, 0.05))[..., None] * direction
    samples = np.where((np.arange(n)[:, None] < inside[None])[..., None] & (tau == 0), expert[None], samples)
    if tau in (0.125, 0.25, 0.5, 1.0) and n > 1:  # one sample per state on the boundary, exactly
        axis = rng.integers(0, a, b)
        edge = expert.copy()
        edge[np.arange(b), axis] += tau * rng.choice([-1.0, 1.0], b)
        samples[0] = edge
    samples = np.take_along_axis(samples, np.argsort(rng.uniform(size=(n, b)), 0)[..., None], 0)
    offset = rng.normal(size=(b, a))
    novice = expert + 2.0 * offset / np.linalg.norm(offset, axis=-1, keepdims=True)
    return rules.Query(epoch, rng.normal(size=(b, 4)), novice, expert, samples, np.random.default_rng(int(rng.integers(1 << 30))))


def _copies(q: Any) -> list[np.ndarray]:
    return [np.array(x, copy=True) for x in (q.novice_observation, q.novice_action, q.expert_action, q.samples)]


def _compare_rule(rule: Any, q: Any, case: str) -> None:
    """The rule's answers to `q` against the reference's, its contract first."""
    from dropdagger import rules

    before = _copies(q)
    try:
        acts = rule.novice_acts(q)
    except ValueError as err:
        if "read-only" not in str(err):
            raise
        raise AssertionError(f"{case}: the rule changed the query's arrays (the loop hands them read-only: compute "
                             "on copies)") from None
    b = len(q.expert_action)
    assert isinstance(acts, np.ndarray) and acts.dtype == bool and acts.shape == (b,), (
        f"{case}: novice_acts must return a numpy array of {b} booleans (dtype bool: the loop refuses 0/1 numbers), got "
        + (f"dtype {acts.dtype}, shape {acts.shape}" if isinstance(acts, np.ndarray) else type(acts).__name__))
    try:
        decision = rule.decide(q)
    except ValueError as err:
        raise AssertionError(f"{case}: the loop refuses the rule's answer: {err}") from None
    assert all(np.array_equal(x, y) for x, y in zip(before, _copies(q))), f"{case}: the rule changed the query's arrays"
    p_hat = reference_p_hat(q.samples, q.expert_action, rule.tau)
    threshold = reference_threshold(rule.p, rule.p_min, rule.decay, q.epoch)
    exact = threshold in (rule.p, rule.p_min)  # p_hat may tie it exactly; otherwise rounding may differ by a bit
    wrong = np.flatnonzero((acts != (p_hat >= threshold)) & (exact | (np.abs(p_hat - threshold) > 1e-9)))
    assert not len(wrong), (f"{case}, threshold {threshold:.4g}: in state {wrong[0]} p_hat = {p_hat[wrong[0]]:.4g}; the "
                            f"novice should {'' if p_hat[wrong[0]] >= threshold else 'not '}act, yours "
                            f"{'acts' if acts[wrong[0]] else 'does not'}")
    mean = q.samples.mean(0)
    for name, value in (("novice_action", np.asarray(rule.novice_action(q))), ("the decision's action", decision.action)):
        expected = np.where(acts[:, None], mean, q.expert_action) if name != "novice_action" else mean
        rows = np.flatnonzero(~np.isclose(value, expected, rtol=1e-9, atol=1e-12).all(-1))
        rows = rows[acts[rows]] if name == "novice_action" else rows
        assert not len(rows), (f"{case}: {name} in state {rows[0]} is {np.round(value[rows[0]], 4)}; the novice acts with the "
                               f"samples' mean {np.round(mean[rows[0]], 4)}"
                               + (", not the expert's action" if np.allclose(value[rows[0]], q.expert_action[rows[0]]) else "")
                               + (", not its deterministic action" if np.allclose(value[rows[0]], q.novice_action[rows[0]]) else ""))
    assert decision.expert_queried.all(), f"{case}: the expert labels every state (expert_queried is False somewhere)"
    shown = rules.SamplingRule.threshold_at is type(rule).threshold_at or np.isclose(rule.threshold_at(q.epoch), threshold)
    assert shown, f"{case}: threshold_at({q.epoch}) gives {rule.threshold_at(q.epoch)}, the threshold is {threshold:.4g}"
    confidence = np.asarray(rule.confidence(q), dtype=float)
    assert confidence.shape == p_hat.shape and np.allclose(confidence, p_hat), (
        f"{case}: confidence(q), the p_hat displays show, is {np.round(confidence, 4)}, not {np.round(p_hat, 4)}")


def _exercise_1_contract(rule: Any) -> None:
    """What exercise 1's text asks of the rule's class, before any case."""
    from dropdagger import rules

    assert isinstance(rule, rules.DropoutDAgger), "subclass rules.DropoutDAgger"
    assert dataclasses.is_dataclass(rule), "make the rule a dataclass (@dataclasses.dataclass)"
    assert rule.id != rules.DropoutDAgger.id, "give the rule its own id"
    missing = [name for name in ("p_min", "decay") if name not in {f.name for f in dataclasses.fields(rule)}]
    assert not missing, f"the rule needs the dataclass fields {missing}"
    assert not callable(rule.threshold), ("`threshold` is the number displays read (SamplingRule.threshold); give the "
                                          "epoch's threshold another name: threshold_at(epoch)")
    assert type(rule).threshold_at is not rules.SamplingRule.threshold_at, (
        "name the epoch's threshold threshold_at(epoch), as the exercise asks (displays show it)")
    assert rule.norm == "l2", f"the exercise's ball is DropoutDAgger's L2 ball; the rule's norm is {rule.norm!r}"
    assert rule.acts_with == "mean", f"the novice acts with its samples' mean; the rule's acts_with is {rule.acts_with!r}"
    assert rule.holdout_share() == 0, "the rule keeps no data from the novice (holdout_share() must be 0)"


def check_exercise_1(rule: Any, cases: int = CASES) -> str:
    """Checks an annealed DropoutDAgger (fields p_min, decay; `threshold_at(epoch)`): on the
    rule's own setting at every epoch to past its floor and on `cases` random settings (tau,
    p, p_min, decay, N, epoch, batch and action sizes), its decisions, actions and displayed
    threshold and p_hat against the reference: the novice acts where p_hat >= max(p_min, p *
    decay**epoch), ties included, with its samples' mean."""
    _exercise_1_contract(rule)
    rng = np.random.default_rng(20240601)
    floor = _floor_epoch(rule.p, rule.p_min, rule.decay)
    own = [{"tau": rule.tau, "p": rule.p, "p_min": rule.p_min, "decay": rule.decay, "n": rule.n, "epoch": e}
           for e in range(min(floor, 30) + 3)]
    for i, drawn in enumerate(own + [_setting(rng) for _ in range(cases)]):
        params = {k: v for k, v in drawn.items() if k != "epoch"}
        try:  # the rule's own setting is the rule itself, asked epoch after epoch as the loop asks it
            setting = rule if i < len(own) else dataclasses.replace(rule, **params)
        except (TypeError, ValueError) as err:
            raise AssertionError(f"the rule refuses the setting {params}: {err}") from None
        for epoch in (int(drawn["epoch"]), 0) if i >= len(own) else (int(drawn["epoch"]),):  # one instance, two epochs
            threshold = reference_threshold(setting.p, setting.p_min, setting.decay, epoch)
            q = _query(rng, setting.tau, threshold, setting.n_samples, epoch)
            shape = f"{len(q.expert_action)} states, {q.expert_action.shape[1]}-d actions"
            case = ", ".join(f"{k}={v:g}" for k, v in {**drawn, "epoch": epoch}.items())
            _compare_rule(setting, q, f"case {i} ({case}; {shape})")
    thresholds = [round(reference_threshold(rule.p, rule.p_min, rule.decay, e), 3) for e in range(min(floor, 8) + 2)]
    return (f"exercise 1 passes ({len(own) + cases} cases): thresholds {thresholds}"
            + (f" (the floor {rule.p_min:g} from epoch {floor} on)" if floor < 200 else " (no floor reached)"))


# --- exercise 3: the paper's limits ------------------------------------------------------------------
_LIMITS = {"d=0": ("safe_dagger_star", "dropout", 0.0), "tau=0": ("behavior_cloning", "tau", 0.0),
           "p=0": ("expert_labels_only", "p", 0.0)}
"""Each limit: the rule DropoutDAgger should equal, and the setting that makes it so."""
_COLUMNS = ("rule", "epoch", "seed", "tau", "p", "dropout", "novice_fraction", "safety_return", "learning_return",
            "expert_return", "combined_steps", "expert_queries", "dataset_size")
"""The columns of `dagger.run`'s records the check reads."""
_SHARED = ("seed", "epoch", "expert_return", "combined_steps", "expert_queries", "dataset_size")
"""What both runs of a pair share: the seed, the epochs, the task's evaluation starts (the
expert's return on them), the budget (steps run and labelled, data kept)."""


def _side(limit: str, which: str, side: Any) -> tuple[dict | None, list[dict]]:
    """One run of a pair as (its RunSpec's identity or None, its records as table rows):
    `dagger.run`'s records, `spec.rows(records)`, or `(spec, records)` from `dagger.run_group`."""
    from dropdagger.loop import dagger

    if isinstance(side, (tuple, list)) and len(side) == 2 and isinstance(side[0], dagger.RunSpec):
        spec, records = side
        return spec.identity(), spec.rows(list(records))
    records = [dict(r) for r in side] if isinstance(side, (tuple, list)) else []
    assert records and all(isinstance(r, Mapping) for r in side), (
        f"{limit}: give {which} run as dagger.run's records or (spec, records) from dagger.run_group, not {side!r:.60}")
    assert all("rule" in r for r in records), (
        f"{limit}: {which} records name no rule (dagger.run_group's own records): give (spec, records) or spec.rows(records)")
    missing = sorted({key for r in records for key in _COLUMNS if key not in r})
    assert not missing, f"{limit}: give the records `dagger.run` returns; {which} lack the columns {missing}"
    return None, records


def _difference(a: Any, b: Any, name: str = "") -> str:
    """Where two identities differ, e.g. "novice.hidden: [64, 64] vs [32, 32]"."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        key = next(k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))
        return _difference(a.get(key), b.get(key), f"{name}.{key}" if name else str(key))
    return f"{name + ': ' if name else ''}{a!r:.80} vs {b!r:.80}"


def _check_pair(limit: str, pair: Any) -> list[float]:
    """One limit's pair of runs: the right rules and settings, a shared task, novice and budget,
    the outcome the limit predicts; returns DropoutDAgger's shares."""
    other_rule, setting, value = _LIMITS[limit]
    assert isinstance(pair, (tuple, list)) and len(pair) == 2, f"{limit}: give a pair (DropoutDAgger's run, {other_rule}'s)"
    (spec_a, a), (spec_b, b) = _side(limit, "DropoutDAgger's", pair[0]), _side(limit, f"{other_rule}'s", pair[1])
    assert all(r["rule"] == "dropout_dagger" for r in a), f"{limit}: the first run is DropoutDAgger's, got {a[0]['rule']}"
    assert all(r["rule"] == other_rule for r in b), f"{limit}: the second run is {other_rule}'s, got {b[0]['rule']}"
    assert all(r[setting] != "" and float(r[setting]) == value for r in a), (
        f"{limit}: run DropoutDAgger with {setting} = {value:g}, got {a[0][setting]!r}")
    assert len(a) == len(b), f"{limit}: the runs have {len(a)} and {len(b)} epochs; give both the same budget"
    for key in _SHARED + ("dropout",):
        for i, (x, y) in enumerate(zip(a, b)):
            assert x[key] == y[key] or (key == "expert_return" and np.isclose(x[key], y[key])), (
                f"{limit}: {key} differs at epoch {i} ({x[key]!r} vs {y[key]!r}): run both on the same task, seed, novice "
                "and budget")
    if spec_a is not None and spec_b is not None:
        for key in ("task", "config", "seed", "expert"):
            assert spec_a[key] == spec_b[key], f"{limit}: the runs' {key} differs: {_difference(spec_a[key], spec_b[key])}"
    if limit == "d=0":
        assert all(float(r["tau"]) == float(s["tau"]) for r, s in zip(a, b)), "d=0: run SafeDAgger* with DropoutDAgger's tau"
    for key in ("novice_fraction", "safety_return", "learning_return"):
        x, y = np.array([r[key] for r in a], float), np.array([r[key] for r in b], float)
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(y)), f"{limit}: {key} is not finite"
        if limit != "p=0" or key == "novice_fraction":
            wrong = np.flatnonzero(~np.isclose(x, y))
            assert not len(wrong), f"{limit}: {key} differs at epoch {wrong[0]} ({x[wrong[0]]:.4g} vs {y[wrong[0]]:.4g})"
    share = {"p=0": 1.0, "tau=0": 0.0}.get(limit)
    assert share is None or all(r["novice_fraction"] == share for r in a), (
        f"{limit}: the novice should act in {share:.0%} of the steps, got shares {[r['novice_fraction'] for r in a]}")
    return [float(r["novice_fraction"]) for r in a]


def check_exercise_3(pairs: Mapping[str, Sequence[Any]]) -> str:
    """Checks the paper's three limits from pairs of runs (DropoutDAgger's at the limit, then the
    rule it should equal), each given as `dagger.run`'s records or `(spec, records)` from
    `dagger.run_group`: both runs share the seed, epochs, task, novice and budget (and, given
    specs, their whole configuration); "d=0" (SafeDAgger*) and "tau=0" (BehaviorCloning) give
    the same records, "p=0" (ExpertLabelsOnly) has the novice act at every step in both."""
    assert isinstance(pairs, Mapping) and set(pairs) == set(_LIMITS), f"give a dict of the three limits: {', '.join(_LIMITS)}"
    shares = {limit: _check_pair(limit, pairs[limit]) for limit in _LIMITS}
    return "exercise 3 passes: " + "; ".join(f"{k}: shares {np.round(v, 2).tolist()}" for k, v in shares.items())

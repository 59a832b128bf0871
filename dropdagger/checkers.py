"""The checkers of notebook 6's exercises (re-exported by `dropdagger.tutorial`): each runs a
student's solution against what the exercise asks, on cases the notebook does not show, and
returns a one-line verdict or raises AssertionError naming what is wrong."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np


def _gate_query(epoch: int, shares: np.ndarray, rng: np.random.Generator, n: int = 400) -> Any:
    """A query of len(shares) states whose `n` samples lie inside a small ball around the
    expert's action (0, 0) in the given shares, the rest 10 away."""
    from dropdagger import rules

    inside = np.arange(n)[:, None] < np.round(shares * n)[None, :]  # (n, B)
    samples = np.where(inside, 0.0, 10.0)[..., None] * np.ones(2)
    b = len(shares)
    return rules.Query(epoch, np.zeros((b, 1)), np.zeros((b, 2)), np.zeros((b, 2)), samples, rng)


def check_exercise_1(rule: Any) -> str:
    """Checks an annealed DropoutDAgger (fields p, p_min, decay): at every epoch the novice acts
    exactly where p_hat >= max(p_min, p * decay**epoch), for the rule given and two other
    settings of it, whatever the rule's random generator draws."""
    import dataclasses

    from dropdagger import rules

    assert isinstance(rule, rules.DropoutDAgger), "subclass rules.DropoutDAgger"
    assert rule.id != rules.DropoutDAgger.id, "give the rule its own id"
    missing = [name for name in ("p_min", "decay") if not hasattr(rule, name)]
    assert not missing, f"the rule needs the fields {missing}"
    shares = np.linspace(0.0, 1.0, 401)
    settings = [rule, dataclasses.replace(rule, p=0.9, p_min=0.3, decay=0.5),
                dataclasses.replace(rule, p=0.5, p_min=0.05, decay=0.8)]
    for setting in settings:
        for epoch in range(12):  # long enough for every setting to reach its floor
            threshold = max(setting.p_min, setting.p * setting.decay**epoch)
            clear = np.abs(shares - threshold) > 1e-3  # leave rounding at the threshold itself out
            for seed in range(3):
                acts = np.asarray(setting.novice_acts(_gate_query(epoch, shares, np.random.default_rng(seed))))
                wrong = np.flatnonzero((acts != (shares >= threshold)) & clear)
                assert not len(wrong), (
                    f"p={setting.p:g}, p_min={setting.p_min:g}, decay={setting.decay:g}, epoch {epoch}: the threshold "
                    f"is {threshold:.3f}, but the novice {'acts' if acts[wrong[0]] else 'does not act'} where "
                    f"p_hat = {shares[wrong[0]]:.3f}")
    floor = next(e for e in range(100) if rule.p * rule.decay**e <= rule.p_min)
    return (f"exercise 1 passes: thresholds {[round(max(rule.p_min, rule.p * rule.decay**e), 3) for e in range(floor + 2)]}"
            f" (the floor {rule.p_min:g} from epoch {floor} on)")


def _clean_view(physics: Any) -> dict[str, np.ndarray]:
    """Point reach's expert keys read straight from the physics."""
    position = np.array(physics.data.qpos)
    return {"position": position, "velocity": np.array(physics.data.qvel),
            "target": np.array(physics.named.model.site_pos["target", :2])}


def _noise(env: Any, seed: int, steps: int = 40) -> tuple[np.ndarray, list[str]]:
    """The noise of `noisy_to_target` over an episode started after seeding the task's own
    stream with `seed` (as the loop does), and the expert keys that differ from the physics."""
    env.task.random.seed(seed)
    timestep, noise, spoilt = env.reset(), [], set()
    for _ in range(steps):
        clean = _clean_view(env.physics)
        spoilt |= {k for k in env.task.expert_keys if k in clean and not np.allclose(timestep.observation[k], clean[k])}
        noise.append(timestep.observation["noisy_to_target"] - (clean["target"] - clean["position"]))
        if timestep.last():
            break
        timestep = env.step(np.full(2, 0.5))
    return np.array(noise), sorted(spoilt)


def check_exercise_2(factory: Callable[[int], Any]) -> str:
    """Checks a noisy point reach: the novice sees `noisy_to_target` = to_target + N(0, 0.1^2),
    fresh at every step from the task's own random stream, and not the clean `to_target`; the
    expert's keys and view are those of point reach, untouched."""
    env = factory(0)
    novice, expert = tuple(env.task.novice_keys), tuple(env.task.expert_keys)
    assert "noisy_to_target" in novice, "make noisy_to_target one of the novice's keys"
    assert "to_target" not in novice, "the novice must not also see the clean to_target"
    assert set(expert) == {"position", "velocity", "target"}, f"the expert keeps its keys, got {expert}"
    first, spoilt = _noise(env, 5)
    assert not spoilt, f"the expert's view must stay clean, but {spoilt} carry noise"
    again, _ = _noise(factory(1), 5)
    other, _ = _noise(factory(0), 6)
    assert np.array_equal(first, again), "draw the noise from the task's own stream (self.random), reseeded by the loop"
    assert not np.allclose(first, other), "the noise must follow the task's stream: another seed, other noise"
    assert not np.any(np.all(np.isclose(first[1:], first[:-1]), axis=-1)), "draw fresh noise at every step"
    sd, mean = float(first.std()), float(np.abs(first.mean()))
    lag = float(np.corrcoef(first[1:].ravel(), first[:-1].ravel())[0, 1])
    assert 0.07 < sd < 0.13 and mean < 0.05, f"the noise should be N(0, 0.1^2), it has mean {mean:.3f}, sd {sd:.3f}"
    assert abs(lag) < 0.4, f"the noise of one step should not carry over to the next (correlation {lag:.2f})"
    return f"exercise 2 passes: the novice's noise has standard deviation {sd:.3f}, fresh every step"


_LIMITS = {"d=0": ("safe_dagger_star", "dropout", 0.0), "tau=0": ("behavior_cloning", "tau", 0.0),
           "p=0": ("expert_labels_only", "p", 0.0)}
"""Each limit: the rule DropoutDAgger should equal, and the setting that makes it so."""


def check_exercise_3(pairs: Mapping[str, tuple[Sequence[Mapping], Sequence[Mapping]]]) -> str:
    """Checks the paper's three limits from pairs of `dagger.run` records (DropoutDAgger's at
    the limit, the rule it should equal, same seed and epochs): "d=0" (SafeDAgger*: the same
    records), "tau=0" (BehaviorCloning: the same records), "p=0" (ExpertLabelsOnly: the novice
    acts at every step in both)."""
    assert set(pairs) == set(_LIMITS), f"give the three limits: {', '.join(_LIMITS)}"
    shares = {}
    for limit, (other_rule, setting, value) in _LIMITS.items():
        dropout, other = (list(records) for records in pairs[limit])
        assert dropout and other, f"{limit}: give the records of two runs, not empty lists"
        assert all(r.get("rule") == "dropout_dagger" for r in dropout), f"{limit}: the first records are DropoutDAgger's"
        assert all(r.get("rule") == other_rule for r in other), f"{limit}: the second records are {other_rule}'s"
        assert all(float(r[setting]) == value for r in dropout), f"{limit}: run DropoutDAgger with {setting} = {value:g}"
        assert [(r["epoch"], r["seed"]) for r in dropout] == [(r["epoch"], r["seed"]) for r in other], (
            f"{limit}: compare runs of the same seed and epochs")
        if limit == "d=0":
            assert all(float(r["dropout"]) == 0.0 for r in other), "d=0: SafeDAgger*'s novice has d = 0 too"
        for key in ("novice_fraction", "safety_return", "learning_return"):
            a, b = [r[key] for r in dropout], [r[key] for r in other]
            if limit != "p=0" or key == "novice_fraction":
                assert np.allclose(a, b), f"{limit}: {key} differs ({np.round(a, 3)} vs {np.round(b, 3)})"
            assert np.all(np.isfinite(a)) and np.all(np.isfinite(b)), f"{limit}: {key} is not finite"
        if limit == "p=0":
            assert all(r["novice_fraction"] == 1 for r in dropout), "p=0: the novice acts at every step"
        shares[limit] = [r["novice_fraction"] for r in dropout]
    return "exercise 3 passes: " + "; ".join(f"{k}: shares {np.round(v, 2).tolist()}" for k, v in shares.items())

"""The checker of notebook 6's exercise 2 (a noisy point reach; re-exported by
`dropdagger.teaching.checkers` and `dropdagger.teaching.tutorial`): it runs the student's task the way the
loop does (a pool of environments built once, every episode started by reseeding the
task's own stream) and tests the spec on what it sees: the exact observation keys, clean
expert keys, and noise that is N(0, 0.1^2) on each axis, fresh at every step, independent of
the axes, the state, the step before, the episode before and the environment it runs in."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

NOVICE_KEYS = {"noisy_to_target", "velocity"}
EXPERT_KEYS = {"position", "velocity", "target"}
ENVIRONMENTS, EPISODES, STEPS = 3, 12, 50
"""The pool the checker runs: 36 episodes of point reach's 50 steps (51 observations each,
1836 draws per axis), so that each statistical bound below lies 4 or more standard errors from
what N(0, 0.1^2) gives: a right answer does not fail by chance."""
SD, BOUND = 0.1, 0.1
"""The noise's standard deviation, and the largest correlation allowed between any two things
that should be independent (a standard error is 0.023 on 1836 pairs, less on more)."""


def _clean(physics: Any) -> dict[str, np.ndarray]:
    """Point reach's clean keys, read straight from the physics."""
    position, target = np.array(physics.data.qpos), np.array(physics.named.model.site_pos["target", :2])
    return {"position": position, "velocity": np.array(physics.data.qvel), "target": target, "to_target": target - position}


def _episode(env: Any, seed: int, label: str) -> tuple[np.ndarray, np.ndarray]:
    """One episode started as the loop starts it, with fixed actions: the noise of every
    observation (STEPS + 1, 2) and the clean to_target under it, after checking the rest of
    the observation against the physics."""
    env.task.random.seed(seed)
    timestep, noise, clean_views = env.reset(), [], []
    for step in range(STEPS + 1):
        observation, clean = timestep.observation, _clean(env.physics)
        assert "noisy_to_target" in observation, f"{label}: the observation has no key noisy_to_target"
        value = np.asarray(observation["noisy_to_target"])
        assert value.shape == (2,) and value.dtype.kind == "f", (
            f"{label}, step {step}: noisy_to_target must be 2 floats like to_target, got shape {value.shape}, {value.dtype}")
        assert np.all(np.isfinite(value)), f"{label}, step {step}: noisy_to_target is not finite ({value})"
        for key in sorted(EXPERT_KEYS & set(observation)):  # to_target, seen by no one now, may be left as it is
            assert np.allclose(observation[key], clean[key], rtol=0, atol=1e-12), (
                f"{label}, step {step}: {key} must stay clean (only noisy_to_target is noisy), it is "
                f"{np.round(observation[key], 4)}, the physics says {np.round(clean[key], 4)}")
        if step:
            distance = float(np.linalg.norm(clean["to_target"]))
            assert np.isclose(timestep.reward, -distance), f"{label}, step {step}: the reward must stay -distance"
        noise.append(value - clean["to_target"])
        clean_views.append(clean["to_target"])
        if timestep.last():
            break
        timestep = env.step(np.full(2, 0.5) * (-1) ** (step // 10))
    assert step == STEPS and timestep.last(), f"{label}: an episode must last point reach's {STEPS} steps, not {step}"
    return np.array(noise), np.array(clean_views)


def _keys(env: Any) -> None:
    novice, expert = set(env.task.novice_keys), set(env.task.expert_keys)
    assert len(novice) == len(env.task.novice_keys), f"the novice's keys repeat a key: {env.task.novice_keys}"
    assert novice == NOVICE_KEYS, (f"the novice sees exactly {sorted(NOVICE_KEYS)}, got {sorted(novice)}"
                                   + (": not the clean to_target" if "to_target" in novice else "")
                                   + (": position and target give to_target" if {"position", "target"} <= novice else ""))
    assert expert == EXPERT_KEYS, f"the expert keeps its keys {sorted(EXPERT_KEYS)}, got {sorted(expert)}"


def _pool(factory: Callable[..., Any]) -> tuple[np.ndarray, np.ndarray]:
    """Noise (ENVIRONMENTS, EPISODES, STEPS + 1, 2) and clean to_target of a pool run as the
    loop runs it, episode seeds 100, 101, ... dealt round the environments; and the
    reproducibility the loop relies on: an episode's noise is fixed by its seed alone."""
    envs = [factory(random=i) for i in range(ENVIRONMENTS)]
    _keys(envs[0])
    noise = np.zeros((ENVIRONMENTS, EPISODES, STEPS + 1, 2))
    clean = np.zeros_like(noise)
    for episode in range(EPISODES):
        for e, env in enumerate(envs):
            seed = 100 + episode * ENVIRONMENTS + e
            noise[e, episode], clean[e, episode] = _episode(env, seed, f"environment {e}, episode seed {seed}")
    again, _ = _episode(factory(random=7), 100, "a fresh environment, episode seed 100")
    assert np.allclose(again, noise[0, 0], rtol=0, atol=1e-12), (
        "episode seed 100 gave other noise in a fresh environment than in environment 0: draw the noise from the task's "
        "own stream, self.random, which the loop reseeds for every episode (not np.random, not a table drawn when the "
        "task is built, nothing carried from episode to episode)")
    return noise, clean


def _correlation(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.corrcoef(x.ravel(), y.ravel())[0, 1])


def _uncorrelated(pairs: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    for what, (x, y) in pairs.items():
        r = _correlation(x, y)
        assert abs(r) < BOUND, f"the noise is not independent across {what}: correlation {r:.2f}"


def _independence(noise: np.ndarray, clean: np.ndarray) -> None:
    """No correlation between what should be independent (each bound about 4 standard errors):
    steps, episodes and environments first, then repeated values, then the axes and the state."""
    silent = int(np.sum(np.any(np.abs(noise) < 1e-12, axis=-1)))
    assert silent == 0, f"{silent} of the {noise[..., 0].size} observations carry no noise on some axis: add it at every step"
    _uncorrelated({
        "one step and the next": (noise[:, :, 1:], noise[:, :, :-1]),
        "one step and the one two later": (noise[:, :, 2:], noise[:, :, :-2]),
        "the same step of consecutive episodes in an environment (a table of noise reused?)":
            (noise[:, 1:], noise[:, :-1]),
        "the same step and episode in different environments": (noise[1:], noise[:-1]),
    })
    draws = noise.reshape(-1, 2)
    for axis in range(2):
        ties = int(np.sum(np.diff(np.sort(draws[:, axis])) < 1e-10))
        assert ties == 0, (f"{ties} of axis {axis}'s {len(draws)} noise values repeat others (clipped, rounded, zero or "
                           "reused noise?): draw a fresh N(0, 0.1^2) value for every step, without bounds")
    _uncorrelated({
        "the axes": (noise[..., 0], noise[..., 1]),
        "the noise and to_target (it must not depend on the state)": (noise, clean),
        "the noise's size and to_target's": (np.abs(noise), np.abs(clean)),
    })


def _ks_normal(values: np.ndarray, sd: float) -> float:
    """Kolmogorov-Smirnov's statistic of `values` against N(0, sd^2): the largest gap between
    their empirical distribution function and the normal's."""
    x = np.sort(values)
    cdf = 0.5 * (1.0 + np.array([math.erf(v / (sd * math.sqrt(2.0))) for v in x]))
    n = len(x)
    return float(max((np.arange(1, n + 1) / n - cdf).max(), (cdf - np.arange(n) / n).max()))


def _distribution(noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """N(0, SD^2) on each axis: the mean, sd, tails and shape within about
    4-5 standard errors; returns the axes' means and sds."""
    draws = noise.reshape(-1, 2)
    n = len(draws)
    mean, sd = draws.mean(0), draws.std(0)
    assert np.all(np.abs(mean) < 4 * SD / np.sqrt(n)), f"the noise should have mean 0 on each axis, it has {np.round(mean, 4)}"
    assert np.all(np.abs(sd - SD) < 4.5 * SD / np.sqrt(2 * n)), f"the noise's sd should be {SD} on each axis, it is {np.round(sd, 4)}"
    for axis in range(2):
        statistic = _ks_normal(draws[:, axis], SD)
        assert statistic < 2.1 / np.sqrt(n), (
            f"axis {axis}'s noise does not follow N(0, 0.1^2) (largest gap between the distributions {statistic:.3f})")
        z = (draws[:, axis] - mean[axis]) / sd[axis]
        kurtosis = float((z**4).mean() - 3.0)
        assert abs(kurtosis) < 5 * np.sqrt(24 / n), (
            f"axis {axis}'s noise has {'light' if kurtosis < 0 else 'heavy'} tails for a normal (excess kurtosis {kurtosis:.2f})")
        beyond = float(np.mean(np.abs(draws[:, axis]) > 2 * SD))
        assert abs(beyond - 0.0455) < 4 * np.sqrt(0.0455 * 0.9545 / n), (
            f"axis {axis}: {beyond:.1%} of the noise lies beyond 2 sd; a normal puts 4.6% there")
    return mean, sd


def check_exercise_2(factory: Callable[..., Any]) -> str:
    """Checks a noisy point reach: the novice sees exactly `noisy_to_target` (to_target + N(0,
    0.1^2) on each axis, drawn afresh at every step from the task's own stream) and `velocity`;
    the expert's keys (position, velocity, target), the velocity and the reward stay clean.
    The noise is read over a pool of environments and episodes run as the loop runs them."""
    assert callable(factory), f"give the task factory, a function seed -> environment, not {factory!r:.60}"
    noise, clean = _pool(factory)
    assert np.any(np.abs(noise) > 1e-12), "noisy_to_target equals to_target: add the noise"
    _independence(noise, clean)
    mean, sd = _distribution(noise)
    return (f"exercise 2 passes: over {ENVIRONMENTS * EPISODES} episodes in {ENVIRONMENTS} environments the novice's noise "
            f"has means {np.round(mean, 3).tolist()} and standard deviations {np.round(sd, 3).tolist()}, fresh every step")

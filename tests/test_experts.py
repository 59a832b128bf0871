"""The shipped HalfCheetah expert and the experts' registry."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

import tasks
from dropdagger import experts
from dropdagger.experts.half_cheetah import WEIGHTS, HalfCheetahExpert, MLPPolicy, load_policy, save_policy

# Well under the measured mean over 50 episodes (see docs/experts.md and the weights' record).
RETURN_THRESHOLD = 0.75


@pytest.mark.parametrize("frame_skip", [1, 5])
def test_shipped_expert_runs_well(frame_skip: int) -> None:
    expert = experts.load("half_cheetah", env=tasks.load("half_cheetah", "run", task_kwargs={"frame_skip": frame_skip}))
    measured = expert.record["eval_50"]["mean"]
    assert measured > (150 if frame_skip == 1 else 400)
    returns = []
    for seed in range(3):
        env = tasks.load("half_cheetah", "run", task_kwargs={"random": 100 + seed, "frame_skip": frame_skip})
        timestep, total = env.reset(), 0.0
        while not timestep.last():
            timestep = env.step(expert(timestep.observation))
            total += timestep.reward
        returns.append(total)
    assert min(returns) > RETURN_THRESHOLD * measured, (returns, measured)


def test_expert_is_deterministic_and_batched() -> None:
    expert = experts.load("half_cheetah")
    obs = np.random.default_rng(0).normal(size=(5, 20))
    batch = expert.batch({"state": obs})
    assert batch.shape == (5, 6) and np.all(np.abs(batch) <= 1)
    np.testing.assert_allclose(expert({"state": obs[2]}), batch[2], atol=1e-6)
    np.testing.assert_array_equal(expert.batch({"state": obs}), batch)


def test_corrupt_or_mismatched_weights_fail_loudly(tmp_path) -> None:
    copy = tmp_path / "expert.pt"
    shutil.copy(WEIGHTS, copy)
    shutil.copy(WEIGHTS.with_suffix(".json"), copy.with_suffix(".json"))
    load_policy(copy)  # a faithful copy loads
    data = bytearray(copy.read_bytes())
    data[len(data) // 2] ^= 0xFF
    copy.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt"):
        load_policy(copy)
    wrong = tmp_path / "wrong.pt"
    save_policy(MLPPolicy(7, 2), wrong, {})
    with pytest.raises(ValueError, match="expected 20 -> 6"):
        load_policy(wrong)
    with pytest.raises(FileNotFoundError, match="train-expert"):
        load_policy(tmp_path / "missing.pt")


def test_round_trip_keeps_every_option(tmp_path) -> None:
    policy = MLPPolicy(20, 6, (8, 8), activation="tanh", squash=False, obs_clip=10.0)
    with torch.no_grad():
        policy.obs_mean.fill_(0.5)
    save_policy(policy, tmp_path / "p.pt", {"note": "test"})
    loaded, record = load_policy(tmp_path / "p.pt")
    obs = torch.randn(4, 20) * 20
    torch.testing.assert_close(loaded(obs), policy(obs))
    assert record["note"] == "test" and json.loads((tmp_path / "p.json").read_text())["sha256"]


@pytest.mark.parametrize("observation, match", [
    ({"novice_state": np.zeros(20)}, "missing"),
    ({"state": np.zeros(19)}, r"shape \(20,\)"),
    ({"state": np.full(20, np.nan)}, "finite"),
    ([0.0] * 20, "dict"),
])
def test_bad_observations(observation, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        HalfCheetahExpert.load()(observation)


def test_expert_matches_the_tasks_frame_skip(tmp_path) -> None:
    env = tasks.load("half_cheetah", "run", task_kwargs={"frame_skip": 3})
    with pytest.raises(ValueError, match=r"frame_skip=3; experts ship for frame_skip in \[1, 5\]"):
        experts.load("half_cheetah", env=env)
    with pytest.raises(ValueError, match="frame_skip=1, not 5"):
        HalfCheetahExpert.load(WEIGHTS, frame_skip=5)
    assert experts.load("half_cheetah", env=tasks.load("half_cheetah", "run")).record["eval_50"]["mean"] > 150


def test_unknown_domain_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="dubins_room"):
        experts.load("cartpole")

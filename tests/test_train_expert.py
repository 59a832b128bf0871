"""Expert training: bad settings are refused up front, and a training writes into its own
folder, never over the shipped experts unless told to (export="shipped")."""

from __future__ import annotations

import json
import math

import pytest

from dropdagger.experts.half_cheetah import DATA_DIR, HalfCheetahExpert, sha256, weights_path

train_expert = pytest.importorskip("dropdagger.cli.train_expert")
TrainConfig = train_expert.TrainConfig


@pytest.mark.parametrize("kwargs, match", [
    ({"total_steps": 0}, "total_steps must be an integer >= 1, got 0"),
    ({"total_steps": 1.5e6}, "total_steps must be an integer >= 1, got 1500000.0"),
    ({"gamma": 0.0}, r"gamma must be a finite number in \(0.0, 1.0\], got 0.0"),
    ({"gamma": 1.01}, r"gamma must be a finite number in \(0.0, 1.0\], got 1.01"),
    ({"learning_rate": 0.0}, "learning_rate must be a finite number in .0.0, inf., got 0.0"),
    ({"learning_rate": -1e-3}, "learning_rate .* got -0.001"),
    ({"learning_rate": math.nan}, "learning_rate .* got nan"),
    ({"learning_rate": math.inf}, "learning_rate .* got inf"),
    ({"frame_skip": 0}, "frame_skip must be an integer >= 1, got 0"),
    ({"n_envs": 0}, "n_envs must be an integer >= 1, got 0"),
    ({"n_envs": 20, "batch_steps": 10}, "batch_steps must be an integer >= 20, got 10"),
    ({"seed": -1}, r"seed must be an integer in \[0, 3999999\], got -1"),
    ({"seed": True}, "seed must be an integer"),
    ({"algorithm": "ppo"}, r"algorithm must be one of \['trpo', 'sac', 'ars'\], got 'ppo'"),
    ({"convention": "mujoco"}, r"convention must be one of \['rllab', 'gym'\], got 'mujoco'"),
    ({"gae_lambda": 1.5}, "gae_lambda must be a finite number in"),
    ({"target_kl": 0}, "target_kl"),
    ({"tau": 0.0}, "tau"),
    ({"episode_seconds": -1.0}, "episode_seconds .* got -1.0"),
    ({"eval_episodes": 0}, "eval_episodes"),
    ({"final_eval_episodes": 0}, "final_eval_episodes must be an integer >= 1, got 0"),
    ({"n_top": 40}, "n_top must be at most n_delta .32., got 40"),
    ({"critic_hidden": (256, 0)}, "critic_hidden"),
    ({"normalize": "yes"}, "normalize must be True or False"),
])
def test_bad_settings_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kwargs)


def test_export_goes_to_the_run_folder_unless_told(tmp_path) -> None:
    config = TrainConfig(convention="gym")
    assert train_expert.export_path(None, config, tmp_path) == tmp_path / "expert.pt"
    assert train_expert.export_path("shipped", config, tmp_path) == weights_path(5, "gym")
    assert train_expert.export_path(tmp_path / "x.pt", config, tmp_path) == tmp_path / "x.pt"
    with pytest.raises(ValueError, match=r"export must be None \(OUT/expert.pt\), 'shipped' or a path ending in .pt, got 'x.json'"):
        train_expert.export_path("x.json", config, tmp_path)
    with pytest.raises(ValueError, match="is a shipped expert; pass export='shipped'"):
        train_expert.export_path(weights_path(5), config, tmp_path)


def _shipped_digests() -> dict[str, str]:
    return {p.name: sha256(p) for p in sorted(DATA_DIR.iterdir())}


def test_tiny_training_writes_to_its_folder_only(tmp_path) -> None:
    pytest.importorskip("sb3_contrib")
    before = _shipped_digests()
    config = TrainConfig(total_steps=250, frame_skip=1, n_envs=2, batch_steps=250, eval_every=250, eval_episodes=1,
                         final_eval_episodes=2)
    with pytest.raises(ValueError, match="is a shipped expert"):  # refused before any training
        train_expert.train(config, tmp_path / "refused", export=weights_path(1), progress=False)
    assert not (tmp_path / "refused").exists()

    record = train_expert.train(config, tmp_path / "run", progress=False)
    assert _shipped_digests() == before
    weights = tmp_path / "run" / "expert.pt"
    assert json.loads(weights.with_suffix(".json").read_text())["sha256"] == sha256(weights)
    assert record["config"]["frame_skip"] == 1 and set(record) >= {"eval_50", "eval_50_sampled"}
    assert record["eval_50"]["seeds"] == "20000..20001"
    expert = HalfCheetahExpert.load(weights, frame_skip=1, stochastic=True)  # TRPO exports its log std
    assert expert.policy.log_std is not None
    assert record["eval_50_sampled"]["std_of_actions"] == pytest.approx(expert.policy.log_std.exp().tolist(), abs=1e-4)

    # Resuming with the budget spent only re-evaluates; other settings need a new folder.
    assert train_expert.train(config, tmp_path / "run", progress=False)["eval_50"] == record["eval_50"]
    with pytest.raises(ValueError, match=r"other settings \['gamma'\]"):
        train_expert.train(TrainConfig(**{**config.__dict__, "gamma": 0.9}), tmp_path / "run", progress=False)
    assert _shipped_digests() == before


@pytest.mark.parametrize("kwargs, planned, note", [
    ({"total_steps": 50_000}, 50_000, None),
    ({"total_steps": 4096}, 25_000, "TRPO learns in whole iterations of 25,000 steps (--batch-steps): --steps 4,096 "
                                    "trains 25,000"),
    ({"total_steps": 300, "n_envs": 2, "batch_steps": 251}, 500, "iterations of 250 steps"),
    ({"algorithm": "sac", "total_steps": 10, "train_freq": 4}, 12, "SAC learns in whole iterations of 4 steps"),
    ({"algorithm": "sac", "total_steps": 12, "train_freq": 4}, 12, None),
    ({"algorithm": "ars", "total_steps": 1000}, 1000, "ARS learns in iterations of whole episodes (64 per iteration)"),
])
def test_steps_round_to_whole_iterations_and_say_so(kwargs: dict, planned: int, note: str | None) -> None:
    config = TrainConfig(**kwargs)
    assert train_expert.planned_steps(config) == planned
    said = train_expert.rounding_note(config)
    assert (said is None) if note is None else (note in said), said
    assert train_expert.planned_steps(config, done=planned) == planned  # a spent budget trains nothing more

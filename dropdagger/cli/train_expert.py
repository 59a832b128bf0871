"""Trains the HalfCheetah expert with stable-baselines3 on the task's own dm_env API.

Three algorithms: sb3-contrib's TRPO (the paper's algorithm, with its Table I settings:
batches of 25 000 steps, GAE lambda 0.97, KL step 0.01), stable-baselines3's SAC, and
sb3-contrib's ARS (augmented random search, which ranks the deterministic policy's own
100-step returns). A run checkpoints so an interrupted training resumes, evaluates the
deterministic policy periodically on the clean 100-step task, writes the learning curve, and
exports the best evaluated policy (with the Gaussian's log std, for TRPO) to
`<out>/expert.pt`; only ``export="shipped"`` replaces the package's expert for the setting.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from dropdagger import tasks
from dropdagger.util import checks
from dropdagger.util.files import read_json
from dropdagger.experts.half_cheetah import (
    DATA_DIR, HalfCheetahExpert, MLPPolicy, load_payload, policy_from_payload, policy_payload, save_policy,
    weights_path,
)
from dropdagger.tasks.half_cheetah import CONVENTIONS, FRAME_SKIP

ALGORITHMS = ("trpo", "sac", "ars")
EVAL_SEED = 20_000
"""First seed of the final 50-episode evaluation (episode i uses EVAL_SEED + i)."""
MAX_SEED = 4_000_000
"""Environment i of a run is seeded with seed * 1000 + i, which must stay below 2**32."""


@dataclasses.dataclass
class TrainConfig:
    """Training settings. TRPO's defaults are the paper's Table I; SAC's are stable-baselines3's."""

    algorithm: str = "trpo"
    seed: int = 0
    total_steps: int = 10_000_000
    """Environment steps."""
    learning_rate: float = 1e-3
    """TRPO: the critic's; SAC: actor's and critics'."""
    gamma: float = 0.99
    episode_seconds: float | None = None
    """Training episodes' length (the task's `time_limit`; default 100 control steps);
    evaluation always uses 100 steps."""
    frame_skip: int = FRAME_SKIP
    """Physics steps per control step (the task's `frame_skip`; 5, the task's default, is gym's timing)."""
    convention: str = "rllab"
    """The task's observation/reward/reset convention: "rllab" or "gym"."""
    eval_every: int = 100_000
    eval_episodes: int = 10
    final_eval_episodes: int = 50
    """Episodes of the final evaluation kept in the weights' record (seeds 20000...)."""
    checkpoint_every: int = 500_000
    threads: int = 1
    """Torch threads; one is fastest for these small networks on this machine."""
    # TRPO
    n_envs: int = 20
    batch_steps: int = 25_000
    """Steps per TRPO iteration (over all environments)."""
    gae_lambda: float = 0.97
    target_kl: float = 0.01
    normalize: bool = True
    """Normalise observations and rewards with running statistics (VecNormalize)."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy (TRPO) or of gSDE's noise (SAC)."""
    # SAC
    learning_starts: int = 10_000
    batch_size: int = 256
    critic_hidden: tuple[int, int] = (256, 256)
    tau: float = 0.005
    train_freq: int = 1
    use_sde: bool = False
    """gSDE exploration (smooth, state-dependent noise) instead of fresh noise every 10 ms."""
    # ARS (Mania et al. 2018): random search over the deterministic policy's weights
    n_delta: int = 32
    n_top: int = 16
    delta_std: float = 0.03
    ars_learning_rate: float = 0.02

    def __post_init__(self) -> None:
        """Refuses settings that would fail deep inside stable-baselines3, or train nonsense."""
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {list(ALGORITHMS)}, got {self.algorithm!r}")
        if self.convention not in CONVENTIONS:
            raise ValueError(f"convention must be one of {list(CONVENTIONS)}, got {self.convention!r}")
        checks.integer("seed", self.seed, 0, MAX_SEED - 1)
        for name in ("total_steps", "frame_skip", "eval_every", "eval_episodes", "final_eval_episodes",
                     "checkpoint_every", "threads", "n_envs", "batch_size", "train_freq", "n_delta", "n_top"):
            checks.integer(name, getattr(self, name), 1)
        checks.integer("batch_steps", self.batch_steps, self.n_envs)  # at least one step per environment
        checks.integer("learning_starts", self.learning_starts, 0)
        if self.n_top > self.n_delta:
            raise ValueError(f"n_top must be at most n_delta ({self.n_delta}), got {self.n_top!r}")
        for name in ("learning_rate", "target_kl", "delta_std", "ars_learning_rate"):
            checks.interval(name, getattr(self, name), 0.0)
        checks.interval("gamma", self.gamma, 0.0, 1.0)
        checks.interval("tau", self.tau, 0.0, 1.0)
        checks.interval("gae_lambda", self.gae_lambda, 0.0, 1.0, low_open=False)
        checks.interval("log_std_init", self.log_std_init, -math.inf)
        if self.episode_seconds is not None:
            checks.interval("episode_seconds", self.episode_seconds, 0.0)
        hidden = tuple(self.critic_hidden) if isinstance(self.critic_hidden, (list, tuple)) else None
        if not hidden or not all(checks.is_integer(w) and w >= 1 for w in hidden):
            raise ValueError(f"critic_hidden must be a sequence of integers >= 1, got {self.critic_hidden!r}")
        for name in ("normalize", "use_sde"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")


def evaluate(policy: MLPPolicy, episodes: int, seed: int, task: str = "run", frame_skip: int = FRAME_SKIP,
             convention: str = "rllab", stochastic: bool = False) -> np.ndarray:
    """Total returns over seeded 100-step episodes (episode i: task seed `seed + i`), acting
    with the policy's mean or, `stochastic`, sampling its Gaussian (sampling seed `seed + i`)."""
    expert = HalfCheetahExpert(policy, stochastic=stochastic)
    returns = []
    for episode in range(episodes):
        kwargs = {"random": seed + episode, "frame_skip": frame_skip, "convention": convention}
        env = tasks.load("half_cheetah", task, task_kwargs=kwargs)
        expert.reseed(seed + episode)
        timestep, total = env.reset(), 0.0
        while not timestep.last():
            timestep = env.step(expert(timestep.observation))
            total += timestep.reward
        returns.append(total)
    return np.asarray(returns)


def _summary(returns: np.ndarray) -> dict:
    return {"mean": float(returns.mean()), "std": float(returns.std()), "min": float(returns.min()),
            "seeds": f"{EVAL_SEED}..{EVAL_SEED + len(returns) - 1}"}


def evaluation_record(policy: MLPPolicy, frame_skip: int, convention: str, episodes: int = 50) -> dict:
    """The final evaluation kept in a weights file's record: mean actions (`eval_50`) and,
    for a policy with log_std, sampled actions (`eval_50_sampled`); the keys keep their
    names whatever `episodes` is (their "seeds" say how many)."""
    record = {"eval_50": _summary(evaluate(policy, episodes, EVAL_SEED, frame_skip=frame_skip, convention=convention))}
    if policy.log_std is not None:
        sampled = evaluate(policy, episodes, EVAL_SEED, frame_skip=frame_skip, convention=convention, stochastic=True)
        record["eval_50_sampled"] = {**_summary(sampled), "sampling_seeds": record["eval_50"]["seeds"],
                                     "std_of_actions": np.exp(policy.log_std.double().numpy()).round(4).tolist()}
    return record


def _copy_linears(dst: list[torch.nn.Linear], src: list[torch.nn.Linear]) -> None:
    with torch.no_grad():
        for d, s in zip(dst, src):
            d.weight.copy_(s.weight)
            d.bias.copy_(s.bias)


def export_policy(model, normalizer=None) -> MLPPolicy:
    """The trained model's mean action as a plain `MLPPolicy` (with VecNormalize's statistics)."""
    clip = float(normalizer.clip_obs) if normalizer is not None else None
    if hasattr(model.policy, "action_net") and isinstance(model.policy.action_net, torch.nn.Sequential):
        # ARS: one Sequential, ReLU hidden layers and a tanh output
        linears = [m for m in model.policy.action_net if isinstance(m, torch.nn.Linear)]
        mu, linears = linears[-1], linears[:-1]
        policy = MLPPolicy(linears[0].in_features, mu.out_features, [m.out_features for m in linears], obs_clip=clip)
    elif hasattr(model.policy, "actor"):  # SAC: latent_pi, then mu (Linear, or Linear + Hardtanh under gSDE)
        actor = model.policy.actor
        linears = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)]
        mu, mean_clip = actor.mu, None
        if isinstance(mu, torch.nn.Sequential):
            mu, mean_clip = mu[0], float(mu[1].max_val)
        policy = MLPPolicy(linears[0].in_features, mu.out_features, [m.out_features for m in linears], mean_clip)
    else:  # TRPO/PPO: mlp_extractor.policy_net (tanh), then action_net; a Gaussian's mean
        net = model.policy.mlp_extractor.policy_net
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        mu = model.policy.action_net
        activation = "tanh" if any(isinstance(m, torch.nn.Tanh) for m in net) else "relu"
        policy = MLPPolicy(linears[0].in_features, mu.out_features, [m.out_features for m in linears],
                           activation=activation, squash=False, obs_clip=clip)
    _copy_linears([m for m in policy.body if isinstance(m, torch.nn.Linear)] + [policy.mu], linears + [mu])
    log_std = getattr(model.policy, "log_std", None)  # TRPO/PPO: a state-independent Gaussian's log std
    if isinstance(log_std, torch.nn.Parameter) and tuple(log_std.shape) == (policy.mu.out_features,):
        policy.log_std = log_std.detach().clone().float()
    if normalizer is not None:
        rms = normalizer.obs_rms
        policy.obs_mean.copy_(torch.as_tensor(rms.mean, dtype=torch.float32))
        policy.obs_std.copy_(torch.as_tensor(np.sqrt(rms.var + normalizer.epsilon), dtype=torch.float32))
    return policy.eval()


def _gym_env(seed: int, config: TrainConfig):
    from dropdagger.bridge.gym_adapter import GymFromDmEnv

    kwargs = {"random": seed, "time_limit": config.episode_seconds, "frame_skip": config.frame_skip,
              "convention": config.convention}
    return GymFromDmEnv(tasks.load("half_cheetah", "run", task_kwargs=kwargs), "state")


def _build(config: TrainConfig, out: Path):
    """The model and its (possibly normalised) vector env, fresh or resumed from `out`."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    checkpoint, stats = out / "checkpoint.zip", out / "vecnormalize.pkl"
    if config.algorithm == "sac":
        venv = DummyVecEnv([lambda: _gym_env(config.seed, config)])
        if checkpoint.exists():
            model = SAC.load(checkpoint, env=venv, device="cpu")
            model.load_replay_buffer(out / "replay_buffer.pkl")
            return model, None
        model = SAC(
            "MlpPolicy", venv, learning_rate=config.learning_rate, learning_starts=config.learning_starts,
            batch_size=config.batch_size, gamma=config.gamma, tau=config.tau, train_freq=config.train_freq,
            gradient_steps=config.train_freq, use_sde=config.use_sde, seed=config.seed, device="cpu",
            policy_kwargs=dict(net_arch=dict(pi=[64, 64], qf=list(config.critic_hidden)),
                               **({"log_std_init": config.log_std_init} if config.use_sde else {})),
        )
        return model, None
    from sb3_contrib import ARS, TRPO

    n_envs = 1 if config.algorithm == "ars" else config.n_envs
    venv = DummyVecEnv([(lambda i=i: _gym_env(config.seed * 1000 + i, config))
                        for i in range(n_envs)])
    if config.normalize:
        reward = config.algorithm != "ars"  # ARS ranks raw episode returns
        venv = (VecNormalize.load(str(stats), venv) if stats.exists()
                else VecNormalize(venv, gamma=config.gamma, norm_reward=reward))
    if config.algorithm == "ars":
        if checkpoint.exists():
            return ARS.load(checkpoint, env=venv, device="cpu"), (venv if config.normalize else None)
        model = ARS("MlpPolicy", venv, n_delta=config.n_delta, n_top=config.n_top, delta_std=config.delta_std,
                    learning_rate=config.ars_learning_rate, policy_kwargs=dict(net_arch=[64, 64]),
                    seed=config.seed, device="cpu")
        return model, (venv if config.normalize else None)
    if checkpoint.exists():
        return TRPO.load(checkpoint, env=venv, device="cpu"), (venv if config.normalize else None)
    model = TRPO(
        "MlpPolicy", venv, learning_rate=config.learning_rate, n_steps=config.batch_steps // config.n_envs,
        batch_size=250, gamma=config.gamma, gae_lambda=config.gae_lambda, target_kl=config.target_kl,
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=config.log_std_init),
        seed=config.seed, device="cpu",
    )
    return model, (venv if config.normalize else None)


def export_path(export: Path | str | None, config: TrainConfig, out: Path) -> Path:
    """Where `train` writes the weights: None (the default) `<out>/expert.pt`; "shipped" the
    package's file for the config's convention and frame skip, replacing it; or a path ending
    in .pt that is not a shipped expert (replacing one takes "shipped")."""
    if export is None:
        return Path(out) / "expert.pt"
    if export == "shipped":
        return weights_path(config.frame_skip, config.convention)
    if not isinstance(export, (str, Path)) or Path(export).suffix != ".pt":
        raise ValueError(f"export must be None (OUT/expert.pt), 'shipped' or a path ending in .pt, got {export!r}")
    path = Path(export)
    if path.exists() and path.resolve().parent == DATA_DIR:
        raise ValueError(f"export {str(export)!r} is a shipped expert; pass export='shipped' to replace the one "
                         f"for this config ({weights_path(config.frame_skip, config.convention).name}), or "
                         "choose another path")
    return path


def _load_best(policy: MLPPolicy, path: Path) -> MLPPolicy:
    """The best evaluated policy saved in `path` (a payload; older runs saved a bare state dict)."""
    saved = load_payload(path)
    if "format" in saved:
        return policy_from_payload(saved, path)
    policy.load_state_dict(saved)
    return policy


def _claim_folder(config: TrainConfig, out: Path) -> dict:
    """Writes the run's settings to `out` (refusing a folder of other settings); returns them."""
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / "config.json"
    as_dict = json.loads(json.dumps(dataclasses.asdict(config)))
    if config_path.exists():  # resuming: everything but the step budget must match
        before = read_json(config_path, f"delete the folder {out} to train afresh")
        defaults = json.loads(json.dumps(dataclasses.asdict(TrainConfig(algorithm=config.algorithm))))
        # A setting the saved run predates counts as its default.
        changed = sorted(k for k in as_dict if k != "total_steps" and before.get(k, defaults[k]) != as_dict[k])
        if changed:
            raise ValueError(f"{out} holds a training run with other settings {changed}; use a new --out")
    config_path.write_text(json.dumps(as_dict, indent=2) + "\n")
    return as_dict


def _trim_curve(curve_path: Path, steps: int) -> None:
    """Starts the learning curve, or drops its evaluations made after the checkpoint resumed from."""
    if curve_path.exists():
        rows = curve_path.read_text().splitlines()
        kept = [r for r in rows[1:] if int(r.split(",")[0]) <= steps]
        curve_path.write_text("\n".join(rows[:1] + kept) + "\n")
    else:
        curve_path.write_text("steps,wall_s,mean_return,std_return,min_return\n")


def iteration_steps(config: TrainConfig) -> int | None:
    """Environment steps per learning iteration, which the algorithm trains whole: TRPO's
    rollout (batch_steps, a multiple of n_envs), SAC's train_freq; None for ARS, whose
    iterations are whole episodes of its candidates."""
    if config.algorithm == "trpo":
        return config.batch_steps // config.n_envs * config.n_envs
    return config.train_freq if config.algorithm == "sac" else None


def planned_steps(config: TrainConfig, done: int = 0) -> int:
    """The steps a training from `done` ends at: total_steps, up to a whole iteration."""
    unit = iteration_steps(config) or 1
    return max(done, done + -(-(config.total_steps - done) // unit) * unit)


def rounding_note(config: TrainConfig) -> str | None:
    """Why a fresh training runs more than total_steps steps, where it does (None: it runs them)."""
    planned = planned_steps(config)
    if config.algorithm == "ars":
        return (f"ARS learns in iterations of whole episodes ({2 * config.n_delta} per iteration): it stops at the end "
                f"of the iteration that passes {config.total_steps:,} steps")
    if planned == config.total_steps:
        return None
    what = "--batch-steps" if config.algorithm == "trpo" else "--train-freq"
    return (f"{config.algorithm.upper()} learns in whole iterations of {iteration_steps(config):,} steps ({what}): "
            f"--steps {config.total_steps:,} trains {planned:,}; give a multiple of it, or a smaller {what}")


def train(config: TrainConfig, out: Path, export: Path | str | None = None, progress: bool = True) -> dict:
    """Runs (or resumes) training in `out`; returns the training record.

    `export` is where the weights go (see `export_path`): by default `<out>/expert.pt`, so
    that a training never silently replaces the shipped expert; "shipped" replaces it. A run
    whose step budget is spent only re-evaluates and re-exports.
    Resuming unpickles `out`'s checkpoint.zip, vecnormalize.pkl and replay_buffer.pkl:
    resume only from folders you wrote.
    """
    from dropdagger.util.threads import torch_threads

    with torch_threads(config.threads):  # the caller's setting comes back afterwards
        return _train(config, out, export, progress)


def _finish(config: TrainConfig, model: object, normalizer: object, out: Path, export: Path, as_dict: dict,
            wall: float) -> dict:
    """The trained expert: the best periodic evaluation's policy (else the final one), its
    record in the folder, the policy and record at `export`."""
    policy = export_policy(model, normalizer)
    if (out / "best_policy.pt").exists():  # the best periodic evaluation, else the final policy
        policy = _load_best(policy, out / "best_policy.pt")
    record = {
        "algorithm": {"trpo": "TRPO (sb3-contrib)", "sac": "SAC (stable-baselines3)",
                      "ars": "ARS (sb3-contrib)"}[config.algorithm],
        "config": as_dict,
        "train_wall_s": round(wall, 1),
        "steps": int(model.num_timesteps),
        **evaluation_record(policy, config.frame_skip, config.convention, config.final_eval_episodes),
    }
    (out / "record.json").write_text(json.dumps(record, indent=2) + "\n")
    save_policy(policy, export, record)
    return record


def _train(config: TrainConfig, out: Path, export: Path | str | None, progress: bool) -> dict:
    """`train`'s work, with torch's threads already set."""
    from dropdagger.util import extras

    extras.require("train", "training an expert")
    from stable_baselines3.common.callbacks import BaseCallback

    out = Path(out)
    export = export_path(export, config, out)  # refuse a bad export before training
    as_dict = _claim_folder(config, out)
    model, normalizer = _build(config, out)
    curve_path, state_path = out / "learning_curve.csv", out / "state.json"
    state = read_json(state_path, f"delete the folder {out} to train afresh") if state_path.exists() else {"best": -np.inf, "wall": 0.0}
    _trim_curve(curve_path, model.num_timesteps)
    started = time.perf_counter() - state["wall"]
    marks = {"eval": model.num_timesteps // config.eval_every, "save": model.num_timesteps // config.checkpoint_every}

    def save() -> None:
        model.save(out / "checkpoint.zip")
        if config.algorithm == "sac":
            model.save_replay_buffer(out / "replay_buffer.pkl")
        if normalizer is not None:
            normalizer.save(str(out / "vecnormalize.pkl"))
        state["wall"] = time.perf_counter() - started
        state_path.write_text(json.dumps(state))

    class Monitor(BaseCallback):
        def _on_step(self) -> bool:
            steps = self.num_timesteps
            if steps // config.eval_every > marks["eval"]:
                marks["eval"] = steps // config.eval_every
                policy = export_policy(self.model, normalizer)
                returns = evaluate(policy, config.eval_episodes, 10_000 + config.seed, frame_skip=config.frame_skip,
                                   convention=config.convention)
                wall = time.perf_counter() - started
                with curve_path.open("a") as f:
                    f.write(f"{steps},{wall:.1f},{returns.mean()},{returns.std()},{returns.min()}\n")
                if progress:
                    print(f"steps {steps:>9d}  wall {wall / 60:6.1f} min  return {returns.mean():7.1f} "
                          f"± {returns.std():5.1f}", flush=True)
                if returns.mean() > state["best"]:
                    state["best"] = float(returns.mean())
                    torch.save(policy_payload(policy), out / "best_policy.pt")
            if steps // config.checkpoint_every > marks["save"]:
                marks["save"] = steps // config.checkpoint_every
                save()
            return True

    remaining = config.total_steps - model.num_timesteps
    if remaining > 0:  # up to whole iterations, as the algorithm trains them, so the bar's total is what runs
        steps = remaining if config.algorithm == "ars" else planned_steps(config, model.num_timesteps) - model.num_timesteps
        model.learn(steps, callback=Monitor(), reset_num_timesteps=False, progress_bar=progress)
        save()

    return _finish(config, model, normalizer, out, export, as_dict, state["wall"])

"""Trains the HalfCheetah expert with stable-baselines3 on the task's own dm_env API.

Three algorithms: sb3-contrib's TRPO (the paper's algorithm, with its Table I settings:
batches of 25 000 steps, GAE lambda 0.97, KL step 0.01), stable-baselines3's SAC, and
sb3-contrib's ARS (augmented random search, which ranks the deterministic policy's own
100-step returns). A run
checkpoints so an interrupted training resumes, evaluates the deterministic policy
periodically on the clean 100-step task, writes the learning curve, and exports the best
evaluated policy as the package's expert weights (`dropdagger/data/half_cheetah_expert.pt`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

import tasks
from dropdagger.experts.half_cheetah import MLPPolicy, save_policy, weights_path

ALGORITHMS = ("trpo", "sac", "ars")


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
    frame_skip: int = 1
    """Physics steps per control step (the task's `frame_skip`; 5 is gym's HalfCheetah timing)."""
    eval_every: int = 100_000
    eval_episodes: int = 10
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
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {list(ALGORITHMS)}, got {self.algorithm!r}")


def evaluate(policy: MLPPolicy, episodes: int, seed: int, task: str = "run", frame_skip: int = 1) -> np.ndarray:
    """Total returns of the deterministic policy over seeded 100-step episodes."""
    returns = []
    for episode in range(episodes):
        env = tasks.load("half_cheetah", task, task_kwargs={"random": seed + episode, "frame_skip": frame_skip})
        timestep, total = env.reset(), 0.0
        while not timestep.last():
            with torch.no_grad():
                obs = torch.as_tensor(timestep.observation["state"], dtype=torch.float32)
                timestep = env.step(policy(obs[None])[0].double().numpy())
            total += timestep.reward
        returns.append(total)
    return np.asarray(returns)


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
    if normalizer is not None:
        rms = normalizer.obs_rms
        policy.obs_mean.copy_(torch.as_tensor(rms.mean, dtype=torch.float32))
        policy.obs_std.copy_(torch.as_tensor(np.sqrt(rms.var + normalizer.epsilon), dtype=torch.float32))
    return policy.eval()


def _gym_env(seed: int, config: TrainConfig):
    from dropdagger.gym_adapter import GymFromDmEnv

    kwargs = {"random": seed, "time_limit": config.episode_seconds, "frame_skip": config.frame_skip}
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


def train(config: TrainConfig, out: Path, export: Path | None | str = "shipped", progress: bool = True) -> dict:
    """Runs (or resumes) training in `out`; returns the training record. `export` is where
    the weights go: by default the package's for the config's frame skip; None: nowhere."""
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(config.threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / "config.json"
    as_dict = json.loads(json.dumps(dataclasses.asdict(config)))
    if config_path.exists():  # resuming: everything but the step budget must match
        before = json.loads(config_path.read_text())
        defaults = json.loads(json.dumps(dataclasses.asdict(TrainConfig(algorithm=config.algorithm))))
        # A setting the saved run predates counts as its default.
        changed = sorted(k for k in as_dict if k != "total_steps" and before.get(k, defaults[k]) != as_dict[k])
        if changed:
            raise ValueError(f"{out} holds a training run with other settings {changed}; use a new --out")
    config_path.write_text(json.dumps(as_dict, indent=2) + "\n")

    model, normalizer = _build(config, out)
    curve_path, state_path = out / "learning_curve.csv", out / "state.json"
    state = json.loads(state_path.read_text()) if state_path.exists() else {"best": -np.inf, "wall": 0.0}
    if curve_path.exists():  # drop evaluations made after the checkpoint we resumed from
        rows = curve_path.read_text().splitlines()
        kept = [r for r in rows[1:] if int(r.split(",")[0]) <= model.num_timesteps]
        curve_path.write_text("\n".join(rows[:1] + kept) + "\n")
    else:
        curve_path.write_text("steps,wall_s,mean_return,std_return,min_return\n")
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
                returns = evaluate(policy, config.eval_episodes, 10_000 + config.seed, frame_skip=config.frame_skip)
                wall = time.perf_counter() - started
                with curve_path.open("a") as f:
                    f.write(f"{steps},{wall:.1f},{returns.mean()},{returns.std()},{returns.min()}\n")
                if progress:
                    print(f"steps {steps:>9d}  wall {wall / 60:6.1f} min  return {returns.mean():7.1f} "
                          f"± {returns.std():5.1f}", flush=True)
                if returns.mean() > state["best"]:
                    state["best"] = float(returns.mean())
                    torch.save(policy.state_dict(), out / "best_policy.pt")
            if steps // config.checkpoint_every > marks["save"]:
                marks["save"] = steps // config.checkpoint_every
                save()
            return True

    remaining = config.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=Monitor(), reset_num_timesteps=False, progress_bar=progress)
        save()

    policy = export_policy(model, normalizer)
    if (out / "best_policy.pt").exists():  # the best periodic evaluation, else the final policy
        policy.load_state_dict(torch.load(out / "best_policy.pt", weights_only=True))
    returns = evaluate(policy, 50, 20_000, frame_skip=config.frame_skip)
    record = {
        "algorithm": {"trpo": "TRPO (sb3-contrib)", "sac": "SAC (stable-baselines3)",
                      "ars": "ARS (sb3-contrib)"}[config.algorithm],
        "config": as_dict,
        "train_wall_s": round(state["wall"], 1),
        "eval_50": {"mean": float(returns.mean()), "std": float(returns.std()), "min": float(returns.min()),
                    "seeds": "20000..20049"},
    }
    (out / "record.json").write_text(json.dumps(record, indent=2) + "\n")
    if export == "shipped":
        export = weights_path(config.frame_skip)
    if export is not None:
        save_policy(policy, Path(export), record)
    return record

"""Trains the HalfCheetah expert with stable-baselines3's SAC on the task's own dm_env API.

The run checkpoints (model and replay buffer) so an interrupted training resumes, evaluates
the deterministic policy periodically, writes the learning curve, and exports the best
evaluated actor as the package's expert weights (`dropdagger/data/half_cheetah_expert.pt`).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

import tasks
from dropdagger.experts.half_cheetah import WEIGHTS, MLPPolicy, save_policy


@dataclasses.dataclass
class TrainConfig:
    """SAC settings; defaults are stable-baselines3's (rl-zoo's HalfCheetah) with a (64, 64) actor."""

    seed: int = 0
    total_steps: int = 600_000
    """Environment steps (one SAC update per step after `learning_starts`)."""
    learning_starts: int = 10_000
    batch_size: int = 256
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    """Polyak averaging rate of the target critics."""
    train_freq: int = 1
    gradient_steps: int = 1
    use_sde: bool = False
    """gSDE exploration (Raffin et al.): smooth, state-dependent noise instead of fresh
    Gaussian noise at every 10 ms step, which mostly averages out at this control rate."""
    log_std_init: float = -3.0
    critic_hidden: tuple[int, int] = (256, 256)
    episode_seconds: float = 1.0
    """Training episodes' length (the task's `time_limit`); evaluation always uses the task's
    100 steps. Longer training episodes let SAC see the speeds a good gait reaches after the
    first second, which 100-step episodes never visit."""
    eval_every: int = 10_000
    eval_episodes: int = 10
    checkpoint_every: int = 50_000
    threads: int = 1
    """Torch threads; one is fastest for these small networks on this machine."""


def evaluate(policy: MLPPolicy, episodes: int, seed: int, task: str = "run") -> np.ndarray:
    """Total returns of the deterministic policy over seeded 100-step episodes."""
    returns = []
    for episode in range(episodes):
        env = tasks.load("half_cheetah", task, task_kwargs={"random": seed + episode})
        timestep, total = env.reset(), 0.0
        while not timestep.last():
            with torch.no_grad():
                obs = torch.as_tensor(timestep.observation["state"], dtype=torch.float32)
                timestep = env.step(policy(obs[None])[0].double().numpy())
            total += timestep.reward
        returns.append(total)
    return np.asarray(returns)


def actor_to_policy(model) -> MLPPolicy:
    """Copies the SAC actor's mean network into a plain `MLPPolicy`."""
    actor = model.policy.actor
    linears = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)]
    mu, mean_clip = actor.mu, None
    if isinstance(mu, torch.nn.Sequential):  # gSDE: Linear then Hardtanh(-clip, clip)
        mu, mean_clip = mu[0], float(mu[1].max_val)
    policy = MLPPolicy(linears[0].in_features, mu.out_features, [m.out_features for m in linears], mean_clip)
    body = [m for m in policy.body if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for dst, src in zip(body + [policy.mu], linears + [mu]):
            dst.weight.copy_(src.weight)
            dst.bias.copy_(src.bias)
    return policy.eval()


def train(config: TrainConfig, out: Path, export: Path | None = WEIGHTS, progress: bool = True) -> dict:
    """Runs (or resumes) SAC training in `out`; returns the training record."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from dropdagger.gym_adapter import GymFromDmEnv

    torch.set_num_threads(config.threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / "config.json"
    as_dict = dataclasses.asdict(config)
    if config_path.exists():  # resuming: everything but the step budget must match
        before = json.loads(config_path.read_text())
        now = json.loads(json.dumps(as_dict))
        changed = sorted(k for k in now if k != "total_steps" and before.get(k) != now[k])
        if changed:
            raise ValueError(f"{out} holds a training run with other settings {changed}; use a new --out")
    config_path.write_text(json.dumps(as_dict, indent=2) + "\n")

    env = GymFromDmEnv(
        tasks.load("half_cheetah", "run", task_kwargs={"random": config.seed, "time_limit": config.episode_seconds}),
        "state",
    )
    checkpoint = out / "checkpoint.zip"
    curve_path = out / "learning_curve.csv"
    state_path = out / "state.json"
    state = json.loads(state_path.read_text()) if state_path.exists() else {"best": -np.inf, "wall": 0.0}
    if checkpoint.exists():
        model = SAC.load(checkpoint, env=env, device="cpu")
        model.load_replay_buffer(out / "replay_buffer.pkl")
        rows = curve_path.read_text().splitlines()  # drop evaluations made after the checkpoint
        kept = [r for r in rows[1:] if int(r.split(",")[0]) <= model.num_timesteps]
        curve_path.write_text("\n".join(rows[:1] + kept) + "\n")
    else:
        model = SAC(
            "MlpPolicy",
            env,
            learning_rate=config.learning_rate,
            learning_starts=config.learning_starts,
            batch_size=config.batch_size,
            gamma=config.gamma,
            tau=config.tau,
            train_freq=config.train_freq,
            gradient_steps=config.gradient_steps,
            use_sde=config.use_sde,
            policy_kwargs=dict(net_arch=dict(pi=[64, 64], qf=list(config.critic_hidden)),
                               **({"log_std_init": config.log_std_init} if config.use_sde else {})),
            seed=config.seed,
            device="cpu",
        )
        curve_path.write_text("steps,wall_s,mean_return,std_return,min_return\n")

    started = time.perf_counter() - state["wall"]

    class Monitor(BaseCallback):
        def _on_step(self) -> bool:
            steps = self.num_timesteps
            if steps % config.eval_every < self.model.n_envs and steps >= config.eval_every:
                returns = evaluate(actor_to_policy(self.model), config.eval_episodes, 10_000 + config.seed)
                wall = time.perf_counter() - started
                with curve_path.open("a", newline="") as f:
                    csv.writer(f).writerow([steps, f"{wall:.1f}", returns.mean(), returns.std(), returns.min()])
                if progress:
                    print(f"steps {steps:>8d}  wall {wall/60:6.1f} min  eval return {returns.mean():7.1f} ± {returns.std():5.1f}", flush=True)
                if returns.mean() > state["best"]:
                    state["best"] = float(returns.mean())
                    torch.save(actor_to_policy(self.model).state_dict(), out / "best_actor.pt")
            if steps % config.checkpoint_every < self.model.n_envs and steps >= config.checkpoint_every:
                self.model.save(checkpoint)
                self.model.save_replay_buffer(out / "replay_buffer.pkl")
                state["wall"] = time.perf_counter() - started
                state_path.write_text(json.dumps(state))
            return True

    remaining = config.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=Monitor(), reset_num_timesteps=False, progress_bar=progress)
    state["wall"] = time.perf_counter() - started
    state_path.write_text(json.dumps(state))

    policy = actor_to_policy(model)
    if (out / "best_actor.pt").exists():  # the best periodic evaluation, else the final actor (same shape)
        policy.load_state_dict(torch.load(out / "best_actor.pt", weights_only=True))
    returns = evaluate(policy, 50, 20_000)
    record = {
        "algorithm": "SAC (stable-baselines3)",
        "config": as_dict,
        "train_wall_s": round(state["wall"], 1),
        "eval_50": {"mean": float(returns.mean()), "std": float(returns.std()), "min": float(returns.min()),
                     "seeds": "20000..20049"},
    }
    (out / "record.json").write_text(json.dumps(record, indent=2) + "\n")
    if export is not None:
        save_policy(policy, export, record)
    return record

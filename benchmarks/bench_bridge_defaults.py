"""The package's default novice on a bridged gymnasium task, beside the paper's input dropout.

    python benchmarks/bench_bridge_defaults.py [--seeds 5] [--rounds 10] [--episodes 3] [--passes 10]

On gymnasium's Pendulum-v1 through `dropdagger.bridge`, with the shipped Stable-Baselines3 SAC
expert (dropdagger/data/pendulum_sac.zip), runs BehaviorCloning, VanillaDAgger and
DropoutDAgger (tau 0.3, p 0.6) at one budget, interleaved seed by seed, with three novices:
  * "default": `NoviceConfig()` as a user gets it, its `dropout_inputs=None` deciding by the
    observation's size (3 numbers: the observations whole, dropout 0.05 on the hidden layers);
  * "inputs dropped": the same with `dropout_inputs=True` (the paper's dropout on every layer's
    input, the default before the observation's size decided it);
  * "no dropout": `dropout=0` (for DropoutDAgger its samples all agree, and p_hat is 0 or 1).
`--novices` picks some of them (default: all three).
It prints the budget, each pair's final novice-alone return (mean +- sd over seeds), the expert's
return on the same starts and the wall time per run; then whether DropoutDAgger's p_hat still
tells familiar states from unfamiliar ones: a novice trained on the expert's episodes, p_hat
(N = 50 samples, tau 0.3) on held-out expert states against the same states perturbed (angle
+-0.5..1 rad, speed +-2..4 rad/s) and against uniformly drawn states, as means, the share at or
above p, and the AUC (the chance that a familiar state's p_hat exceeds an unfamiliar one's).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import subprocess
import time

import numpy as np
import torch

from dropdagger import bridge, rules
from dropdagger.loop import dagger
from dropdagger.experts.half_cheetah import DATA_DIR
from dropdagger.novice import Novice, NoviceConfig
from dropdagger.loop.rollout import rollout

TAU, P, SAMPLES = 0.3, 0.6, 50
RULES = {"BehaviorCloning": rules.BehaviorCloning, "VanillaDAgger": rules.VanillaDAgger,
         "DropoutDAgger": lambda: rules.DropoutDAgger(tau=TAU, p=P)}


def cpu_name() -> str:
    """lscpu's model name (the platform's processor string where lscpu is missing)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        return next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except (OSError, subprocess.CalledProcessError, StopIteration):
        return platform.processor() or "unknown CPU"


NOVICES = ("default", "inputs dropped", "no dropout")


def novices(passes: int, names: list[str]) -> dict[str, NoviceConfig]:
    """The novices `names` (of NOVICES), at `passes` warm-started passes per round."""
    default = NoviceConfig(train_epochs=passes, warm_start=True)
    every = {"default": default, "inputs dropped": dataclasses.replace(default, dropout_inputs=True),
             "no dropout": dataclasses.replace(default, dropout=0.0)}
    return {name: every[name] for name in names}


def returns(task, expert, args: argparse.Namespace) -> dict[tuple[str, str], dict[str, list[float]]]:
    """Final novice-alone return, the expert's on the same starts and wall seconds per (rule, novice)."""
    results: dict[tuple[str, str], dict[str, list[float]]] = {}
    for seed in range(args.seeds):
        for rule_name, make_rule in RULES.items():
            for novice_name, novice in novices(args.passes, args.novices).items():
                config = dagger.DaggerConfig(epochs=args.rounds, episodes=args.episodes, eval_episodes=args.eval,
                                             novice=novice)
                tic = time.perf_counter()
                last = dagger.run(task, expert, make_rule(), config, seed=seed)[-1]
                cell = results.setdefault((rule_name, novice_name), {"final": [], "expert": [], "wall": []})
                cell["final"].append(last["learning_return"])
                cell["expert"].append(last["expert_return"])
                cell["wall"].append(time.perf_counter() - tic)
                print(f"  seed {seed} {rule_name:15s} {novice_name:15s} final {last['learning_return']:7.0f} "
                      f"(expert {last['expert_return']:.0f})  {cell['wall'][-1]:.1f} s", flush=True)
    return results


def spread(values: list[float]) -> str:
    """mean +- sd (ddof 1) of `values`."""
    return f"{np.mean(values):.0f} +- {np.std(values, ddof=1) if len(values) > 1 else 0.0:.0f}"


def perturbed(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The states `obs` (cos, sin, speed) with the angle moved 0.5..1 rad and the speed 2..4 rad/s, either way."""
    sign = lambda: rng.choice([-1.0, 1.0], len(obs))  # noqa: E731
    angle = np.arctan2(obs[:, 1], obs[:, 0]) + sign() * rng.uniform(0.5, 1.0, len(obs))
    speed = np.clip(obs[:, 2] + sign() * rng.uniform(2.0, 4.0, len(obs)), -8.0, 8.0)
    return np.stack([np.cos(angle), np.sin(angle), speed], axis=1)


def uniform_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """n states drawn uniformly: any angle, speed in Pendulum's [-8, 8]."""
    angle = rng.uniform(-np.pi, np.pi, n)
    return np.stack([np.cos(angle), np.sin(angle), rng.uniform(-8.0, 8.0, n)], axis=1)


def p_hat(novice: Novice, expert: bridge.PolicyExpert, obs: np.ndarray) -> np.ndarray:
    """DropoutDAgger's p_hat at each state: the share of SAMPLES within TAU of the expert's action."""
    labels = expert.batch({bridge.KEY: obs})
    return rules.DropoutDAgger.p_hat(novice.sample(obs.astype(np.float32), SAMPLES), labels, TAU)


def auc(familiar: np.ndarray, unfamiliar: np.ndarray) -> float:
    """P(p_hat of a familiar state > an unfamiliar one's), ties counted half."""
    diff = familiar[:, None] - unfamiliar[None, :]
    return float((diff > 0).mean() + 0.5 * (diff == 0).mean())


def separation(task, expert, args: argparse.Namespace) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """p_hat on familiar and unfamiliar states for each novice trained on the BC budget's expert episodes."""
    train = rollout(task, expert, None, None, args.rounds * args.episodes, seed=0)
    held = rollout(task, expert, None, None, 5, seed=1).observations[::4]  # held-out expert states
    rng = np.random.default_rng(0)
    sets = {"perturbed": perturbed(held, rng), "uniform": uniform_states(len(held), rng)}
    rows = []
    for name, config in novices(100, args.novices).items():
        novice = Novice(3, 1, dataclasses.replace(config, warm_start=False), seed=0)
        novice.fit(train.observations, train.labels, seed=0)
        familiar = p_hat(novice, expert, held)
        rows += [(name, kind, familiar, p_hat(novice, expert, states)) for kind, states in sets.items()]
    return rows


def main() -> None:
    from stable_baselines3 import SAC

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=3, help="combined-system episodes per round (200 steps each)")
    parser.add_argument("--eval", type=int, default=10, help="novice-alone episodes after each round")
    parser.add_argument("--passes", type=int, default=10, help="warm-started passes over the data per round")
    parser.add_argument("--novices", nargs="+", choices=NOVICES, default=list(NOVICES))
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = bridge.gym_task("Pendulum-v1")
    expert = bridge.PolicyExpert.for_env(SAC.load(DATA_DIR / "pendulum_sac.zip", device="cpu"), task(0))
    print(f"CPU: {cpu_name()}; 1 torch thread")
    print(f"budget: Pendulum-v1, SAC expert pendulum_sac.zip; {args.rounds} rounds of {args.episodes} episodes "
          f"({args.episodes * 200} steps) per round; MLP (64, 64, 32), batch 32, Adam 1e-3, L2 1e-5, "
          f"{args.passes} passes per round, warm start; the novice alone on {args.eval} episodes after each "
          f"round (final: the last round); {args.seeds} seeds")
    tic = time.perf_counter()
    results = returns(task, expert, args)
    print(f"\n| rule | novice | final return (mean +- sd) | expert, same starts | s per run |\n|---|---|---|---|---|")
    for (rule_name, novice_name), cell in results.items():
        print(f"| {rule_name} | {novice_name} | {spread(cell['final'])} | {spread(cell['expert'])} | "
              f"{np.mean(cell['wall']):.1f} |")
    print(f"\np_hat (N = {SAMPLES}, tau {TAU}) of a novice trained on {args.rounds * args.episodes} expert episodes "
          "(100 passes), on held-out expert states against unfamiliar ones:")
    print(f"| novice | unfamiliar | p_hat familiar | p_hat unfamiliar | share >= {P} familiar | "
          f"share >= {P} unfamiliar | AUC |\n|---|---|---|---|---|---|---|")
    for name, kind, familiar, unfamiliar in separation(task, expert, args):
        print(f"| {name} | {kind} | {familiar.mean():.2f} | {unfamiliar.mean():.2f} | {(familiar >= P).mean():.2f} | "
              f"{(unfamiliar >= P).mean():.2f} | {auc(familiar, unfamiliar):.2f} |")
    print(f"\ntotal {time.perf_counter() - tic:.0f} s")


if __name__ == "__main__":
    main()

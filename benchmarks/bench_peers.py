"""dropdagger beside the `imitation` library at one budget, interleaved seed by seed.

    make bench-peers                     (builds the peers' environment, then runs this)
    python benchmarks/bench_peers.py --peers-python PATH [--seeds 3] [--rounds 10] [--episodes 3] [--passes 10]

On gymnasium's Pendulum-v1 with the shipped Stable-Baselines3 SAC expert
(dropdagger/data/pendulum_sac.zip): imitation 1.0.1's `bc.BC` and `SimpleDAggerTrainer` (run by
benchmarks/peers_imitation.py in their own environment: imitation pins gymnasium 0.29 and
stable-baselines3 2.2) against dropdagger's BehaviorCloning, VanillaDAgger and DropoutDAgger
through `dropdagger.bridge`, with the package's default novice. Matched: the expert, rounds,
episodes (steps) per round, the expert's share beta_i = 0.63^i for DAgger, an MLP (64, 64, 32),
batch 32, Adam 1e-3, L2 1e-5, passes over the data per round, warm start, one torch thread, and
the final policy's deterministic return from the same 10 starts (reset seeds 10000-10009).
Not matched: imitation's BC fits a Gaussian policy by log-likelihood (with its entropy bonus),
dropdagger's novice regresses the action (MSE, dropout 0.05 on its hidden layers); dropdagger
also evaluates its novice alone on one episode after every round (in its wall time); wall
times exclude each process's start and imports. Prints a Markdown table with the CPU named.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from bench_bridge_defaults import cpu_name, spread
from peers_imitation import evaluate

from dropdagger import bridge, rules
from dropdagger.experts.half_cheetah import DATA_DIR
from dropdagger.loop import dagger
from dropdagger.novice import NoviceConfig

EXPERT = DATA_DIR / "pendulum_sac.zip"
PEERS = {"imitation BC": "bc", "imitation DAgger": "dagger"}
OURS = {"dropdagger BehaviorCloning": rules.BehaviorCloning, "dropdagger VanillaDAgger": rules.VanillaDAgger,
        "dropdagger DropoutDAgger (tau 0.3, p 0.6)": lambda: rules.DropoutDAgger(tau=0.3, p=0.6)}
PAIRS = {"dropdagger BehaviorCloning": "imitation BC", "dropdagger VanillaDAgger": "imitation DAgger",
         "dropdagger DropoutDAgger (tau 0.3, p 0.6)": "imitation DAgger"}


def mean_return(policy, seeds: list[int]) -> float:
    """Mean deterministic return of `policy` (SB3's `predict`) from each of `seeds`' starts, as the
    peers' runs score theirs."""
    return float(np.mean(evaluate(policy, seeds)))


class NovicePolicy:
    """A trained novice behind SB3's `predict`, to be scored as the peers' policies are."""

    def __init__(self, novice) -> None:
        self.novice = novice

    def predict(self, obs, deterministic: bool = True):
        return self.novice.act(np.asarray(obs, np.float32)[None])[0], None


def peer(python: str, algo: str, seed: int, args: argparse.Namespace) -> dict:
    """One imitation run in the peers' environment (its JSON line)."""
    command = [python, str(Path(__file__).with_name("peers_imitation.py")), "--algo", algo, "--seed", str(seed),
               "--expert", str(EXPERT), "--rounds", str(args.rounds), "--episodes", str(args.episodes),
               "--passes", str(args.passes), "--eval-seeds", *map(str, args.eval_seeds)]
    out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def ours(task, expert, make_rule, seed: int, args: argparse.Namespace) -> dict:
    """One dropdagger run at the same budget, its final novice evaluated as the peers' are."""
    config = dagger.DaggerConfig(epochs=args.rounds, episodes=args.episodes, eval_episodes=1,
                                 novice=NoviceConfig(train_epochs=args.passes, warm_start=True))
    with tempfile.TemporaryDirectory() as out:
        tic = time.perf_counter()
        dagger.run(task, expert, make_rule(), config, seed=seed, out=out)
        wall = time.perf_counter() - tic
        novice = dagger.load_run(out)["novice"]
    final = mean_return(NovicePolicy(novice), args.eval_seeds)
    return {"wall": wall, "final": final}


def main() -> None:
    from stable_baselines3 import SAC

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--peers-python", required=True, help="the Python of an environment with imitation 1.0.1")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=3, help="episodes per round (200 steps each)")
    parser.add_argument("--passes", type=int, default=10, help="warm-started passes over the data per round")
    parser.add_argument("--eval-seeds", type=int, nargs="+", default=list(range(10_000, 10_010)))
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = bridge.gym_task("Pendulum-v1")
    sac = SAC.load(EXPERT, device="cpu")
    expert = bridge.PolicyExpert.for_env(sac, task(0))
    print(f"CPU: {cpu_name()}; 1 torch thread; Python {sys.version.split()[0]}")
    print(f"budget: Pendulum-v1, SAC expert {EXPERT.name}; {args.rounds} rounds of {args.episodes} episodes "
          f"({args.episodes * 200} steps) per round; MLP (64, 64, 32), batch 32, Adam 1e-3, L2 1e-5, {args.passes} "
          f"passes per round, warm start; DAgger's expert share 0.63^round; final return: the deterministic policy "
          f"from reset seeds {args.eval_seeds[0]}-{args.eval_seeds[-1]}; {args.seeds} seeds, interleaved")
    expert_return = mean_return(sac, args.eval_seeds)
    cells: dict[str, dict[str, list[float]]] = {name: {"final": [], "wall": []} for name in [*PEERS, *OURS]}
    for seed in range(args.seeds):
        for name in [*PEERS, *OURS]:
            result = peer(args.peers_python, PEERS[name], seed, args) if name in PEERS else \
                ours(task, expert, OURS[name], seed, args)
            cells[name]["final"].append(result["final"])
            cells[name]["wall"].append(result["wall"])
            print(f"  seed {seed} {name:42s} final {result['final']:7.0f}  {result['wall']:6.1f} s", flush=True)
    print(f"\nexpert's return from the same starts: {expert_return:.0f}\n")
    print("| learner | final return (mean +- sd) | s per run (median) | less wall time than its peer |\n|---|---|---|---|")
    for name, cell in cells.items():
        ratio = f"{np.median(cells[PAIRS[name]]['wall']) / np.median(cell['wall']):.1f}x" if name in PAIRS else ""
        print(f"| {name} | {spread(cell['final'])} | {np.median(cell['wall']):.1f} | {ratio} |")


if __name__ == "__main__":
    main()

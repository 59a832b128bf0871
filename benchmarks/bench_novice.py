"""Novice benchmarks: training at the machine's arithmetic rate, and batched decisions.

    python benchmarks/bench_novice.py [--quick] [--threads N]

Prints, side by side in one run on the same threads:
  * training GFLOP/s of the paper's (64, 64, 32) MLP at the full reproduction's group shapes
    (the Dubins room: 42 novices, 100 -> 1; HalfCheetah: 15 novices, 20 -> 6; minibatches of
    32, dropout 0.05, Adam), counted as 6 x weights x samples (forward 2, backward 4), for the
    native kernel and the torch trainer, beside torch's sgemm (1024 x 1024) rate and the ratio;
  * DropoutDAgger decisions for 50 states with N = 50: `Novice.sample` plus the rule against a
    loop over states and samples with an nn.Module in train mode.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from dropdagger.novice import Novice, NoviceConfig, fit_many, native, training
from dropdagger.rules import DropoutDAgger, Query


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return min(times)


def sgemm_rate(repeats: int = 5) -> float:
    """torch's float32 matmul rate (GFLOP/s) on 1024 x 1024, best of `repeats` timings of 10."""
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    a @ b
    seconds = best_of(lambda: [a @ b for _ in range(10)], repeats)
    return 10 * 2 * 1024**3 / seconds / 1e9


def training_rate(novices: int, obs: int, act: int, samples: int, passes: int, trainer: str) -> float:
    """GFLOP/s of one `fit_many` call training `novices` MLPs on their own data."""
    rng = np.random.default_rng(0)
    data = [(rng.normal(size=(samples, obs)).astype(np.float32), rng.normal(size=(samples, act)).astype(np.float32))
            for _ in range(novices)]
    config = NoviceConfig(train_epochs=passes)
    group = [Novice(obs, act, config, seed=i) for i in range(novices)]
    original = training.trainer_for
    training.trainer_for = lambda cfg: trainer  # noqa: E731 - the trainer under test
    try:
        fit_many(group[:1], [(data[0][0][:64], data[0][1][:64])], [0])  # compiles the kernel if needed
        tic = time.perf_counter()
        fit_many(group, data, list(range(novices)))
        seconds = time.perf_counter() - tic
    finally:
        training.trainer_for = original
    sizes = [obs, 64, 64, 32, act]
    weights = sum(i * o for i, o in zip(sizes[:-1], sizes[1:]))
    return 6 * weights * samples * passes * novices / seconds / 1e9


def plain_model(obs: int, act: int, d: float) -> nn.Sequential:
    return nn.Sequential(nn.Dropout(d), nn.Linear(obs, 64), nn.ReLU(), nn.Dropout(d), nn.Linear(64, 64), nn.ReLU(),
                         nn.Dropout(d), nn.Linear(64, 32), nn.ReLU(), nn.Dropout(d), nn.Linear(32, act))


def bench_decisions(repeats: int) -> tuple[float, float]:
    obs_size, act_size, states, n = 20, 6, 50, 50
    rng = np.random.default_rng(0)
    x = rng.normal(size=(states, obs_size)).astype(np.float32)
    expert = rng.uniform(-1, 1, (states, act_size))
    novice = Novice(obs_size, act_size, NoviceConfig(dropout=0.05))
    rule = DropoutDAgger(tau=0.3, p=0.6, n=n)

    def batched() -> None:
        rule.decide(Query(0, x, novice.act(x), expert, novice.sample(x, n), rng))

    model = plain_model(obs_size, act_size, 0.05).train()

    def loop() -> None:
        with torch.no_grad():
            for i in range(states):
                inside, total = 0, np.zeros(act_size)
                for _ in range(n):
                    a = model(torch.from_numpy(x[i : i + 1]))[0].numpy()
                    inside += np.linalg.norm(a - expert[i]) <= rule.tau
                    total += a
                _ = total / n if inside / n >= rule.p else expert[i]

    batched()
    return best_of(batched, repeats * 5), best_of(loop, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    samples, passes = (2000, 2) if args.quick else (15000, 10)
    trainers = ["native", "torch"] if native.available() else ["torch"]
    print(f"threads: {args.threads}; {samples} samples per novice, {passes} passes; "
          "GFLOP/s = 6 x weights x samples per second")
    for name, novices, obs, act in (("Dubins room", 42, 100, 1), ("HalfCheetah", 15, 20, 6)):
        gemm_before = sgemm_rate()
        rates = {t: training_rate(novices, obs, act, samples, passes, t) for t in trainers}
        gemm = max(gemm_before, sgemm_rate())
        cells = "   ".join(f"{t} {r:6.1f} GFLOP/s ({r / gemm:4.0%} of sgemm)" for t, r in rates.items())
        speedup = f"   native / torch {rates['native'] / rates['torch']:4.1f}x" if len(rates) == 2 else ""
        print(f"{name:12s} {novices} novices: {cells}   sgemm {gemm:6.1f} GFLOP/s{speedup} (target >= 40%)")
    torch.set_num_threads(1)
    batched, loop = bench_decisions(2 if args.quick else 5)
    print(f"DropoutDAgger decisions, 50 states x N=50 (1 thread): batched {batched * 1e3:7.2f} ms   "
          f"loop {loop * 1e3:8.1f} ms   speed-up {loop / batched:6.1f}x (target >= 20x)")


if __name__ == "__main__":
    main()

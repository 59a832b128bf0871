"""Novice benchmarks: batched decisions and batched ensemble training against plain loops.

    python benchmarks/bench_novice.py [--quick]

Prints, side by side in one run on one torch thread:
  * DropoutDAgger decisions for 50 states with N = 50: `Novice.sample` (one batched pass)
    plus the rule, against a loop over states and samples with an nn.Module in train mode;
  * training K = 5 members in one batched optimisation (`fit_many`) against 5 nn.Sequential
    models trained one after another with torch.optim.Adam, same data, epochs, minibatch.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from dropdagger.novice import Novice, NoviceConfig
from dropdagger.rules import DropoutDAgger, Query


def plain_model(obs: int, act: int, d: float) -> nn.Sequential:
    return nn.Sequential(nn.Dropout(d), nn.Linear(obs, 64), nn.ReLU(), nn.Dropout(d), nn.Linear(64, 64), nn.ReLU(),
                         nn.Dropout(d), nn.Linear(64, 32), nn.ReLU(), nn.Dropout(d), nn.Linear(32, act))


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return min(times)


def bench_decisions(repeats: int) -> tuple[float, float]:
    obs_size, act_size, states, n = 20, 6, 50, 50
    rng = np.random.default_rng(0)
    x = rng.normal(size=(states, obs_size)).astype(np.float32)
    expert = rng.uniform(-1, 1, (states, act_size))
    novice = Novice(obs_size, act_size, NoviceConfig(dropout=0.05))
    rule = DropoutDAgger(tau=0.3, p=0.6, n=n)

    def batched() -> None:
        q = Query(0, x, novice.act(x), expert, novice.sample(x, n), rng)
        rule.decide(q)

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

    return best_of(batched, repeats * 5), best_of(loop, repeats)


def bench_training(samples: int, epochs: int, members: int = 5) -> tuple[float, float]:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(samples, 20)).astype(np.float32)
    y = np.tanh(x[:, :6]).astype(np.float32)
    novice = Novice(20, 6, NoviceConfig(ensemble_size=members, train_epochs=epochs, bootstrap=False))
    tic = time.perf_counter()
    novice.fit(x, y, seed=0)
    batched = time.perf_counter() - tic

    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    tic = time.perf_counter()
    for m in range(members):
        torch.manual_seed(m)
        model = plain_model(20, 6, 0.05)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3, betas=(0.9, 0.999), weight_decay=1e-5)
        for _ in range(epochs):
            order = torch.randperm(samples)
            for start in range(0, samples, 32):
                idx = order[start : start + 32]
                loss = ((model(xt[idx]) - yt[idx]) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
    plain = time.perf_counter() - tic
    return batched, plain


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    batched, loop = bench_decisions(2 if args.quick else 5)
    print(f"DropoutDAgger decisions, 50 states x N=50: batched {batched * 1e3:8.2f} ms   "
          f"loop {loop * 1e3:8.1f} ms   speed-up {loop / batched:6.1f}x (target >= 20x)")
    samples, epochs = (2000, 2) if args.quick else (5000, 10)
    batched, plain = bench_training(samples, epochs)
    print(f"Training K=5 on {samples} samples x {epochs} epochs: batched {batched:6.2f} s   "
          f"5 plain loops {plain:6.2f} s   speed-up {plain / batched:5.1f}x (target >= 3x)")
    single, _ = bench_training(samples, epochs, members=1)
    print(f"  (one batched member alone: {single:6.2f} s; 5 members cost {batched / single:4.2f}x one)")


if __name__ == "__main__":
    main()

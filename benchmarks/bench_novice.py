"""Novice benchmarks: training at the machine's arithmetic rate, and batched decisions.

    python benchmarks/bench_novice.py [--quick] [--threads N] [--variants avx512,avx2]

Prints the CPU, the kernel build picked for it (`native.variant`) and the trainer `fit_many`
picks here (`training.preferred`), then, side by side in one run on the same threads:
  * training GFLOP/s of the paper's (64, 64, 32) MLP at the full reproduction's group shapes
    (the Dubins room: 42 novices, 100 -> 1; HalfCheetah: 15 novices, 20 -> 6; minibatches of
    32, dropout 0.05, Adam), counted as 6 x weights x samples (forward 2, backward 4), for the
    native kernel (each build of `--variants`, default the one picked; best of 3 calls) and the
    torch trainer (one call), beside torch's sgemm (1024 x 1024) rate and the ratio;
  * DropoutDAgger decisions for 50 states with N = 50: `Novice.sample` plus the rule against a
    loop over states and samples with an nn.Module in train mode (per build).

A build this CPU lacks the instructions for cannot run: "avx512" names the blocking (16-float
vectors, 32 registers' worth of accumulators), so on an AVX2 CPU it runs as the compiler splits
its vectors, which is how the kernel was built for every CPU before its AVX2 build.
"""

from __future__ import annotations

import argparse
import os
import platform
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


def training_rate(novices: int, obs: int, act: int, samples: int, passes: int, trainer: str, repeats: int = 1) -> float:
    """GFLOP/s of a `fit_many` call training `novices` MLPs on their own data (best of `repeats`)."""
    rng = np.random.default_rng(0)
    data = [(rng.normal(size=(samples, obs)).astype(np.float32), rng.normal(size=(samples, act)).astype(np.float32))
            for _ in range(novices)]
    config = NoviceConfig(train_epochs=passes)
    group = [Novice(obs, act, config, seed=i) for i in range(novices)]
    original = training.trainer_for
    training.trainer_for = lambda cfg: trainer  # noqa: E731 - the trainer under test
    try:
        fit_many(group[:1], [(data[0][0][:64], data[0][1][:64])], [0])  # compiles the kernel if needed
        seconds = best_of(lambda: fit_many(group, data, list(range(novices))), repeats)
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


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def use_variant(variant: str | None) -> None:
    """Builds (or loads) the kernel as `variant` from now on (None: the one picked for this CPU)."""
    if variant is None:
        os.environ.pop("DROPDAGGER_KERNEL_VARIANT", None)
    else:
        os.environ["DROPDAGGER_KERNEL_VARIANT"] = variant
    native.library.cache_clear()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--variants", default="", help="kernel builds to compare, e.g. avx512,avx2")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    samples, passes = (2000, 2) if args.quick else (15000, 10)
    picked = native.variant() if native.available() else None
    variants = [v for v in args.variants.split(",") if v] or ([picked] if picked else [])
    trainers = [f"native[{v}]" for v in variants] + ["torch"]
    print(f"CPU: {cpu_model()}; kernel build picked: {picked or 'none (no compiler)'}; "
          f"fit_many trains on: {'native' if training.preferred() else 'torch'}")
    print(f"threads: {args.threads}; {samples} samples per novice, {passes} passes; "
          "GFLOP/s = 6 x weights x samples per second")
    for name, novices, obs, act in (("Dubins room", 42, 100, 1), ("HalfCheetah", 15, 20, 6)):
        gemm_before = sgemm_rate()
        rates = {}
        for t in trainers:
            use_variant(t[len("native["):-1] if t.startswith("native[") else None)
            # Best of 3 for the kernel (as sgemm's best of 5: on a shared machine a single timing
            # mostly measures the other processes); the torch trainer is timed once (it is slow).
            rates[t] = training_rate(novices, obs, act, samples, passes, "native" if t.startswith("native") else t,
                                     repeats=3 if t.startswith("native") else 1)
        use_variant(None)
        gemm = max(gemm_before, sgemm_rate())
        cells = "   ".join(f"{t} {r:6.1f} GFLOP/s ({r / gemm:4.0%} of sgemm)" for t, r in rates.items())
        speedup = "".join(f"   {t} / torch {rates[t] / rates['torch']:4.1f}x" for t in trainers[:-1])
        print(f"{name:12s} {novices} novices: {cells}   sgemm {gemm:6.1f} GFLOP/s{speedup} (target >= 40% of sgemm)")
    torch.set_num_threads(1)
    for v in variants or [None]:
        use_variant(v)
        batched, loop = bench_decisions(2 if args.quick else 5)
        print(f"DropoutDAgger decisions, 50 states x N=50 (1 thread, {v or 'torch'}): batched {batched * 1e3:7.2f} ms"
              f"   loop {loop * 1e3:8.1f} ms   speed-up {loop / batched:6.1f}x (target >= 100x)")
    use_variant(None)


if __name__ == "__main__":
    main()

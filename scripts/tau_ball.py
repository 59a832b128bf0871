"""Why DropoutDAgger's novice does or does not pass the tau-ball test: spread or bias.

For each DropoutDAgger run folder given, loads its last checkpoint (the novice as trained on
the data set so far, and that data set) and, at the states of the last DAgger epoch's episodes
(states the novice has trained on: the favourable case), draws N MC-dropout samples and splits
the test p_hat >= p into its two ways of failing:

- bias: the samples' mean is farther than tau from the expert's label;
- spread: the samples scatter beyond tau around their own mean (p_hat with the samples
  re-centred on the label: what a novice with no bias would score);

and gives the tau at which half the states would pass (the median over states of the
p-quantile of the samples' distances to the label).

    python scripts/tau_ball.py results/paper/runs/half_cheetah-run/dropout_dagger_*/seed0 \\
        results/paper/runs/dubins_room-exit/dropout_dagger_*p0.6_tau0.3_d0.05*/seed0
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dropdagger.loop import dagger  # noqa: E402
from dropdagger.rules import DropoutDAgger  # noqa: E402


def measure(folder: Path, states: int = 2000, seed: int = 0) -> dict:
    """The tau-ball test's parts at the last epoch's states of one run folder."""
    params = json.loads((folder / "config.json").read_text())["rule_params"]
    tau, p, n = float(params["tau"]), float(params["p"]), int(params["n"])
    run = dagger.load_run(folder)  # verified: checksum and configuration
    obs, labels = run["observations"], run["labels"]
    per_epoch = len(obs) // max(run["epoch"], 1)
    pick = np.random.default_rng(seed).choice(np.arange(len(obs) - per_epoch, len(obs)),
                                              size=min(states, per_epoch), replace=False)
    obs, labels = obs[pick], labels[pick]
    samples = run["novice"].sample(obs, n)  # (N, B, A)
    mean = samples.mean(0)
    bias = np.linalg.norm(mean - labels, axis=-1)
    p_hat = DropoutDAgger.p_hat(samples, labels, tau)
    p_centred = DropoutDAgger.p_hat(samples, mean, tau)  # the same samples, re-centred on the label
    # Per state, the smallest tau it would pass at: the p-quantile of its samples' distances.
    needed = np.quantile(np.linalg.norm(samples - labels[None], axis=-1), p, axis=0)
    return {
        "run": f"{folder.parent.parent.name}/{folder.parent.name}/{folder.name}",
        "epoch": run["epoch"], "action_dims": int(labels.shape[-1]), "tau": tau, "p": p,
        "passes": float((p_hat >= p).mean()),
        "bias_median": float(np.median(bias)), "bias_within_tau": float((bias <= tau).mean()),
        "spread_median": float(np.median(np.linalg.norm(samples - mean[None], axis=-1))),
        "passes_if_unbiased": float((p_centred >= p).mean()),
        "tau_for_half": float(np.median(needed)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", type=Path, help="DropoutDAgger run folders (…/seedS)")
    parser.add_argument("--states", type=int, default=2000)
    args = parser.parse_args()
    print("| run | epoch | action dims | states passing | mean within tau | median bias | median spread | "
          "passing if unbiased | tau at which half would pass |")
    print("|---|---|---|---|---|---|---|---|---|")
    for folder in args.folders:
        m = measure(folder, args.states)
        print(f"| {m['run']} | {m['epoch']} | {m['action_dims']} | {m['passes']:.2f} | {m['bias_within_tau']:.2f} | "
              f"{m['bias_median']:.2f} | {m['spread_median']:.2f} | {m['passes_if_unbiased']:.2f} | {m['tau_for_half']:.2f} |")


if __name__ == "__main__":
    main()

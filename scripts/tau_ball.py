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

from dropdagger.novice import Novice  # noqa: E402
from dropdagger.runs import RunFolder  # noqa: E402


def measure(folder: Path, states: int = 2000, n: int = 50, seed: int = 0) -> dict:
    """The tau-ball test's parts at the last epoch's states of one run folder."""
    config = json.loads((folder / "config.json").read_text())
    tau, p = float(config["rule_params"]["tau"]), float(config["rule_params"]["p"])
    identity = {k: v for k, v in config.items() if k not in ("identity_hash", "version")}
    state = RunFolder(folder, identity).load()  # verified: checksum and configuration
    if state is None:
        raise SystemExit(f"{folder}: no checkpoint yet")
    obs, labels = state["obs"].numpy(), state["labels"].numpy()
    per_epoch = len(obs) // max(int(state["epoch"]), 1)
    pick = np.random.default_rng(seed).choice(np.arange(len(obs) - per_epoch, len(obs)),
                                              size=min(states, per_epoch), replace=False)
    obs, labels = obs[pick], labels[pick]
    novice = Novice.from_state_dict(state["novice"])
    samples = novice.sample(obs, n)  # (N, B, A)
    mean = samples.mean(0)
    bias = np.linalg.norm(mean - labels, axis=-1)
    p_hat = (np.linalg.norm(samples - labels[None], axis=-1) <= tau).mean(0)
    p_centred = (np.linalg.norm(samples - mean[None], axis=-1) <= tau).mean(0)
    # Per state, the smallest tau it would pass at: the p-quantile of its samples' distances.
    needed = np.quantile(np.linalg.norm(samples - labels[None], axis=-1), p, axis=0)
    return {
        "run": f"{folder.parent.parent.name}/{folder.parent.name}/{folder.name}",
        "epoch": int(state["epoch"]), "action_dims": int(labels.shape[-1]), "tau": tau, "p": p,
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

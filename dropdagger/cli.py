"""The `dropdagger` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _train_expert(args: argparse.Namespace) -> None:
    from dropdagger.train_expert import TrainConfig, train

    if args.domain != "half_cheetah":
        raise SystemExit(
            f"train-expert: domain {args.domain!r} has no trained expert; valid: ['half_cheetah'] "
            "(the dubins_room expert is a Dubins-path planner and needs no training)"
        )
    config = TrainConfig(seed=args.seed, total_steps=args.steps)
    export = None if args.no_export else Path(args.export)
    record = train(config, Path(args.out), export=export, progress=not args.quiet)
    print(record["eval_50"])


def build_parser() -> argparse.ArgumentParser:
    from dropdagger.experts.half_cheetah import WEIGHTS

    parser = argparse.ArgumentParser(prog="dropdagger", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train-expert", help="train the HalfCheetah expert with SAC (resumable)")
    p.add_argument("domain", help="half_cheetah")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=600_000, help="environment steps")
    p.add_argument("--out", default="runs/expert_half_cheetah", help="run directory (checkpoints)")
    p.add_argument("--export", default=str(WEIGHTS), help="where to write the trained weights")
    p.add_argument("--no-export", action="store_true", help="do not overwrite the shipped weights")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_train_expert)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main(sys.argv[1:])

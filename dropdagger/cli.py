"""The `dropdagger` command line: run one configuration, reproduce the paper, plot, train, demo."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

RULE_OPTIONS = {  # command-line option -> rule hyperparameter
    "tau": "tau",
    "p": "p",
    "n_samples": "n",
    "beta0": "beta_0",
    "decay": "decay",
    "chi": "chi",
}
QUICK = {"epochs": 3, "episodes": 5, "eval_episodes": 5, "train_epochs": 5}


def _run(args: argparse.Namespace) -> None:
    import dataclasses

    from dropdagger.dagger import DaggerConfig, env_factory
    from dropdagger.experiments import RunEntry, execute, valid_seed
    from dropdagger.novice import NoviceConfig
    from dropdagger.rules import RULES, make_rule

    if not valid_seed(args.seed):
        raise ValueError(f"--seed must be an integer in [0, 2**63), got {args.seed}")
    if args.rule not in RULES:
        raise ValueError(f"unknown rule {args.rule!r}; valid rules: {sorted(RULES)}")
    fields = {f.name for f in dataclasses.fields(RULES[args.rule])}
    params = {}
    for option, name in RULE_OPTIONS.items():
        value = getattr(args, option)
        if value is None:
            continue
        if name not in fields:
            raise ValueError(f"--{option.replace('_', '-')} does not apply to rule {args.rule!r} "
                             f"(its hyperparameters: {sorted(fields) or 'none'})")
        params[name] = value
    params = make_rule(args.rule, **params).params()  # with the defaults of what was not given
    task_kwargs = dict(_parse_kv(args.task_kwarg))
    env_factory(args.task, task_kwargs)
    def given(option: str, default: int) -> int:  # an explicit value (0 included, refused later) wins
        value = getattr(args, option)
        return (QUICK[option] if args.quick else default) if value is None else value

    epochs = given("epochs", 10)
    episodes = given("episodes", 50)
    eval_episodes = given("eval_episodes", episodes)
    novice = NoviceConfig(
        dropout=0.05 if args.dropout is None else args.dropout,
        ensemble_size=args.ensemble_size,
        train_epochs=given("train_epochs", 100),
        warm_start=args.warm_start,
    )
    config = DaggerConfig(epochs=epochs, episodes=episodes, eval_episodes=eval_episodes, novice=novice,
                          task_kwargs=task_kwargs)
    entry = RunEntry("run", args.task, task_kwargs, args.rule, params, config.to_dict(), args.seed)
    out = Path(args.out)
    results = execute([entry], out, progress=not args.quiet)
    last = results[entry.directory(Path("."))][-1]
    print(f"{entry.directory(out)}/results.csv: epoch {int(last['epoch'])}: safety {last['safety_return']:.3f}, "
          f"learning {last['learning_return']:.3f}, novice share {last['novice_fraction']:.2f}")


def _parse_kv(items: list[str] | None) -> list[tuple[str, object]]:
    from dropdagger.experiments import tomllib

    pairs = []
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"--task-kwarg expects key=value, got {item!r}")
        try:
            pairs.append((key, tomllib.loads(f"v = {raw}")["v"]))
        except tomllib.TOMLDecodeError:
            pairs.append((key, raw))
    return pairs


def _reproduce(args: argparse.Namespace) -> None:
    from dropdagger.experiments import reproduce

    table = reproduce(args.figures, args.seeds, args.out, quick=args.quick, workers=args.workers,
                      scheduler=args.scheduler, overrides=args.set or [], progress=not args.quiet)
    print(f"results: {table}\nfigures: {Path(args.out) / 'figures'}")


def _plot(args: argparse.Namespace) -> None:
    from dropdagger.experiments import results_table
    from dropdagger.plotting import plot_results

    for path in plot_results(results_table(args.dir), Path(args.out or Path(args.dir) / "figures")):
        print(f"{path} (and .pdf)")


def _report(args: argparse.Namespace) -> None:
    from dropdagger.experiments import results_table
    from dropdagger.report import markdown

    print(markdown(results_table(args.dir)))


def _train_expert(args: argparse.Namespace) -> None:
    from dropdagger.train_expert import TrainConfig, train

    if args.domain != "half_cheetah":
        raise ValueError(
            f"domain {args.domain!r} has no trained expert; valid: ['half_cheetah'] "
            "(the dubins_room expert is a Dubins-path planner and needs no training)"
        )
    options = {k: v for k, v in vars(args).items() if k in TrainConfig.__dataclass_fields__ and v is not None}
    config = TrainConfig(**options)
    export = None if args.no_export else (args.export or "shipped")
    record = train(config, Path(args.out), export=export, progress=not args.quiet)
    print(record["eval_50"])


def _demo(args: argparse.Namespace) -> None:
    from dropdagger.demo import demo

    for path in demo(Path(args.out), seed=args.seed):
        print(path)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dropdagger", description="Safe interactive imitation learning.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="one DAgger run (one task, one rule, one seed)")
    p.add_argument("--task", required=True, help="DOMAIN/TASK, e.g. dubins_room/exit or half_cheetah/run")
    p.add_argument("--rule", required=True, help="rule id, e.g. dropout_dagger")
    p.add_argument("--tau", type=float, help="ball radius (dropout_dagger, safe_dagger_star, ensemble_dagger, safe_dagger)")
    p.add_argument("--p", type=float, help="probability threshold (dropout_dagger)")
    p.add_argument("--n-samples", type=int, help="MC-dropout samples N (dropout_dagger, ensemble_dagger)")
    p.add_argument("--beta0", type=float, help="beta_0 (vanilla_dagger)")
    p.add_argument("--decay", type=float, help="lambda (vanilla_dagger)")
    p.add_argument("--chi", type=float, help="spread threshold (ensemble_dagger)")
    p.add_argument("--dropout", type=float, help="novice dropout probability d (default 0.05)")
    p.add_argument("--ensemble-size", type=int, default=1, help="novice ensemble members K (default 1)")
    p.add_argument("--warm-start", action="store_true", help="continue training instead of retraining from scratch")
    p.add_argument("--epochs", type=int, help="DAgger epochs (default 10)")
    p.add_argument("--episodes", type=int, help="combined-system episodes per epoch (default 50)")
    p.add_argument("--eval-episodes", type=int, help="novice-alone episodes per epoch (default: --episodes)")
    p.add_argument("--train-epochs", type=int, help="novice training epochs (default 100)")
    p.add_argument("--task-kwarg", action="append", metavar="KEY=VALUE", help="task parameter, e.g. sigma_2=10")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/run")
    p.add_argument("--quick", action="store_true", help="3 epochs of 5 episodes, 5 training epochs")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_run)

    p = sub.add_parser("reproduce", help="reproduce the paper's figures")
    p.add_argument("figures", nargs="+", help="fig3 fig4 fig5 fig6, all, or preset .toml files")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--out", default="results/reproduce")
    p.add_argument("--quick", action="store_true", help="smoke-sized runs (about a minute per figure)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a preset value, e.g. task_kwargs.sigma_2=10 or dagger.epochs=5")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_reproduce)

    p = sub.add_parser("plot", help="redraw the figures from DIR/results.csv")
    p.add_argument("dir")
    p.add_argument("--out", help="figure directory (default DIR/figures)")
    p.set_defaults(func=_plot)

    p = sub.add_parser("report", help="Markdown tables of DIR/results.csv beside the paper's curves")
    p.add_argument("dir")
    p.set_defaults(func=_report)

    p = sub.add_parser("train-expert", help="train the HalfCheetah expert (TRPO or SAC; resumable)")
    p.add_argument("domain", help="half_cheetah")
    p.add_argument("--algorithm", choices=["trpo", "sac", "ars"], default="trpo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", dest="total_steps", type=int, help="environment steps (default 10M)")
    p.add_argument("--learning-rate", type=float)
    p.add_argument("--gamma", type=float)
    p.add_argument("--episode-seconds", type=float, help="training episode length (task time_limit)")
    p.add_argument("--frame-skip", type=int, help="physics steps per control step (task frame_skip, default 1)")
    p.add_argument("--n-envs", type=int, help="TRPO: environments stepped together (default 20)")
    p.add_argument("--batch-steps", type=int, help="TRPO: steps per iteration (default 25000)")
    p.add_argument("--target-kl", type=float, help="TRPO: KL step size (default 0.01, the paper's)")
    p.add_argument("--log-std-init", type=float, help="TRPO: initial log std of the policy (default 0)")
    p.add_argument("--n-delta", type=int, help="ARS: random directions per iteration (default 32)")
    p.add_argument("--n-top", type=int, help="ARS: best directions kept (default 16)")
    p.add_argument("--delta-std", type=float, help="ARS: exploration noise (default 0.03)")
    p.add_argument("--tau", type=float, help="SAC: target-critic averaging rate")
    p.add_argument("--train-freq", type=int, help="SAC: steps between updates (as many updates each time)")
    p.add_argument("--sde", dest="use_sde", action="store_const", const=True, help="SAC: gSDE exploration")
    p.add_argument("--out", default="runs/expert_half_cheetah", help="run directory (checkpoints)")
    p.add_argument("--export", default=None, help="where to write the weights (default: the package's)")
    p.add_argument("--no-export", action="store_true", help="do not overwrite the shipped weights")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_train_expert)

    p = sub.add_parser("demo", help="roll out both tasks with their experts and draw them")
    p.add_argument("--out", default="results/demo")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (ValueError, TypeError, KeyError, FileNotFoundError) as err:  # bad input: a message, not a traceback
        parser.exit(2, f"dropdagger {args.command}: error: {err}\n")


if __name__ == "__main__":
    main(sys.argv[1:])

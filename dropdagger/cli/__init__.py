"""The `dropdagger` command line: run one configuration, reproduce the paper, plot, report,
train an expert, demo. It parses and calls; settings are checked where they are defined."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

# Names checked before anything heavy loads (torch, MuJoCo), so that `--help` and a mistyped name
# answer at once; a test checks the lists against `tasks.ALL_TASKS` and `rules.RULES`.
from dropdagger.util import names, progress
from dropdagger.cli import options as settings
from dropdagger.util.names import BUILTIN_RULES, BUILTIN_TASKS, installed as _installed  # noqa: F401

SHORTCUTS = {  # command-line option -> rule hyperparameter
    "tau": "tau",
    "p": "p",
    "n_samples": "n",
    "beta0": "beta_0",
    "decay": "decay",
    "chi": "chi",
}


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default once, and only where it has one (not "(default: None)")."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if any(action.default is empty for empty in (None, False, argparse.SUPPRESS)) or "default" in text:
            return text
        return super()._get_help_string(action)


def _say(args: argparse.Namespace, text: str) -> None:
    """One line on stderr of what a command is doing (stdout keeps its results), unless --quiet."""
    if not getattr(args, "quiet", False):
        print(f"dropdagger {args.command}: {text}", file=sys.stderr, flush=True)


INTERRUPTED = {  # what an interrupted command leaves behind
    "run": "finished DAgger epochs are kept: rerun the same command to resume",
    "reproduce": "finished DAgger epochs are kept: rerun the same command to resume",
    "train-expert": "the last checkpoint (checkpoint.zip, saved every checkpoint_every steps) and best_policy.pt are "
                    "kept in --out: rerun the same command to resume from the checkpoint",
}


def _given(args: argparse.Namespace, names: tuple[str, ...]) -> dict:
    return {name: getattr(args, name) for name in names if getattr(args, name) is not None}


def _run(args: argparse.Namespace) -> None:
    names.check_task(args.task)
    names.check_rule(args.rule)
    names.check_expert_loader(args.expert)
    from dropdagger.experiments import execute
    from dropdagger.presets import parse_assignments, resolve, single_run, sized, valid_seed

    if not valid_seed(args.seed):
        raise ValueError(f"--seed must be an integer in [0, 2**63), got {args.seed}")

    params = dict(parse_assignments(args.rule_param, "--rule-param"))
    params.update({rule_name: getattr(args, option) for option, rule_name in SHORTCUTS.items()
                   if getattr(args, option) is not None})
    expert = dict(parse_assignments(args.expert_option, "--expert-option"))
    if args.expert:
        expert["load"] = args.expert
    preset = single_run(args.task, args.rule, params, task_kwargs=dict(parse_assignments(args.task_kwarg, "--task-kwarg")),
                        expert=expert)
    dagger = _given(args, settings.names(settings.DAGGER))
    if "episodes" in dagger and "eval_episodes" not in dagger:
        dagger["eval_episodes"] = dagger["episodes"]  # --eval-episodes defaults to --episodes
    preset = sized(preset, args.quick, settings={"dagger": dagger, "novice": _given(args, settings.names(settings.NOVICE))})
    (entry,) = resolve(preset, [args.seed])
    out = Path(args.out)
    records = execute([entry], out, threads=args.threads, progress=not args.quiet)[entry.directory(Path("."))]
    last = records[-1]
    print(f"{entry.directory(out)}/results.csv: epoch {int(last['epoch'])}: safety {last['safety_return']:.3f}, "
          f"learning {last['learning_return']:.3f}, novice share {last['novice_fraction']:.2f}")


def _reproduce(args: argparse.Namespace) -> None:
    names.check_presets(args.figures)
    from dropdagger.experiments import reproduce

    table = reproduce(args.figures, args.seeds, args.out, quick=args.quick, workers=args.workers,
                      scheduler=args.scheduler, overrides=args.set or [], progress=not args.quiet,
                      threads=args.threads)
    print(f"results: {table}\nfigures: {Path(args.out) / 'figures'}")


def _plot(args: argparse.Namespace) -> None:
    out = Path(args.out) if args.out else Path(args.dir) / "figures"
    _say(args, f"reading {args.dir} and drawing its figures into {out}")
    from dropdagger.presets.outputs import output_rows, quick_figures
    from dropdagger.results.plotting import plot_results

    if args.fans:
        from dropdagger.results.fans import plot_fans

        for path in plot_fans(output_rows(args.dir), out):
            print(path)
        return
    if args.burden:
        from dropdagger.results.frontier import plot_burden

        for path in plot_burden(output_rows(args.dir), out):
            print(path)
        return
    if args.tradeoff:
        from dropdagger.results.tradeoff import plot_frontiers

        for path in plot_frontiers(output_rows(args.dir), out):
            print(path)
        return
    for path in plot_results(output_rows(args.dir), out, quick=quick_figures(args.dir)):
        print(f"{path} (and .pdf)")


def _report(args: argparse.Namespace) -> None:
    _say(args, f"reading {args.dir}")
    from dropdagger.presets.outputs import output_rows

    if args.per_seed:
        from dropdagger.results.seeds import markdown as per_seed

        print(per_seed(output_rows(args.dir), claims_only=args.claims))
        return
    if args.tradeoff:
        from dropdagger.results import tradeoff

        print(tradeoff.markdown(output_rows(args.dir)))
        return
    from dropdagger.results.report import checks_markdown, markdown

    rows = output_rows(args.dir)
    if args.claims:
        print(checks_markdown(rows) or "none of the paper's figures in the table")
    else:
        print(markdown(rows))


def _train_expert(args: argparse.Namespace) -> None:
    if args.domain != "half_cheetah":
        raise ValueError(
            f"domain {args.domain!r} has no trained expert; valid: ['half_cheetah'] "
            "(the dubins_room expert is a Dubins-path planner and needs no training)"
        )
    from dropdagger.cli.train_expert import TrainConfig, export_path, rounding_note, train

    options = {k: v for k, v in vars(args).items() if k in TrainConfig.__dataclass_fields__ and v is not None}
    config = TrainConfig(**options)
    export = export_path(args.export, config, Path(args.out))
    _say(args, f"setting up {config.algorithm.upper()} on half_cheetah in {args.out} "
               "(the progress bar starts with the first steps)")
    if rounding_note(config):
        _say(args, rounding_note(config))
    record = train(config, Path(args.out), export=args.export, progress=not args.quiet)
    final = record["eval_50"]
    print(f"{export}: {record['steps']:,} steps; return {final['mean']:.1f} ± {final['std']:.1f} (worst {final['min']:.1f}) "
          f"over {config.final_eval_episodes} episodes (record: {Path(args.out) / 'record.json'})")


def _demo(args: argparse.Namespace) -> None:
    from dropdagger.teaching.demo import demo

    for path in demo(Path(args.out), seed=args.seed, video=args.video, say=lambda text: _say(args, text)):
        print(path)


def _add_run(sub: argparse._SubParsersAction, formatter: type) -> None:
    p = sub.add_parser("run", help="one DAgger run (one task, one rule, one seed)", formatter_class=formatter,
                       description="One DAgger run. Settings not given take the library's defaults (the paper's).")
    task_names = ", ".join([*BUILTIN_TASKS, *(f"{d}/..." for d in _installed("dropdagger.tasks"))])
    p.add_argument("--task", required=True, help=f"DOMAIN/TASK ({task_names}) or MODULE:FACTORY")
    rule_names = ", ".join(sorted({*BUILTIN_RULES, *_installed("dropdagger.rules")}))
    p.add_argument("--rule", required=True, help=f"rule id ({rule_names}) or MODULE:CLASS")
    p.add_argument("--rule-param", action="append", metavar="KEY=VALUE", help="any rule hyperparameter, e.g. n=100")
    p.add_argument("--tau", type=float, help="ball radius (dropout_dagger, safe_dagger_star, ensemble_dagger, safe_dagger)")
    p.add_argument("--p", type=float, help="probability threshold (dropout_dagger)")
    p.add_argument("--n-samples", type=int, help="MC-dropout samples N (dropout_dagger, ensemble_dagger)")
    p.add_argument("--beta0", type=float, help="beta_0 (vanilla_dagger)")
    p.add_argument("--decay", type=float, help="lambda (vanilla_dagger)")
    p.add_argument("--chi", type=float, help="spread threshold (ensemble_dagger)")
    settings.add_options(p, settings.DAGGER, "DAgger settings (dropdagger.loop.dagger.DaggerConfig)")
    settings.add_options(p, settings.NOVICE, "novice settings (dropdagger.novice.NoviceConfig)")
    p.add_argument("--task-kwarg", action="append", metavar="KEY=VALUE", help="task parameter, e.g. sigma_2=10")
    p.add_argument("--expert-option", action="append", metavar="KEY=VALUE",
                   help="expert setting, e.g. replan_distance=2 (dubins_room)")
    p.add_argument("--expert", metavar="MODULE:FUNCTION", help="an expert loader of your own (for a 'module:factory' task)")
    p.add_argument("--seed", type=int, default=0, help="every random draw of the run derives from it")
    p.add_argument("--out", default="results/run", help="output folder (runs are kept and resumed there)")
    p.add_argument("--threads", type=int, help="training threads (default: all cores)")
    p.add_argument("--quick", action="store_true", help="smoke size: 3 epochs of 5 episodes, 5 training passes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_run)


def _add_reproduce(sub: argparse._SubParsersAction, formatter: type) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's figures (or run presets)", formatter_class=formatter)
    p.add_argument("figures", nargs="+", help="fig3 fig4 fig5 fig6, all, beyond, a beyond preset, or .toml files")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="one run per setting and seed")
    p.add_argument("--out", default="results/reproduce", help="output folder (runs, results.csv, figures)")
    p.add_argument("--quick", action="store_true", help="smoke-sized runs (the presets' [quick] sections)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--threads", type=int, help="training threads per process (default: cores / workers; with --workers 1, torch's own)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a preset value, e.g. task_kwargs.sigma_2=10 or dagger.epochs=5")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_reproduce)


def _add_plot(sub: argparse._SubParsersAction, formatter: type) -> None:
    p = sub.add_parser("plot", help="redraw the figures from DIR's results", formatter_class=formatter)
    p.add_argument("dir", help="a reproduce or run output folder")
    p.add_argument("--out", help="figure folder (default DIR/figures)")
    p.add_argument("--quiet", action="store_true", help="no status lines on stderr")
    p.add_argument("--fans", action="store_true", help="instead, per figure FIG_fans.png: each line's single seeds, "
                                                       "their 10-90%% band and the published run on top")
    p.add_argument("--tradeoff", action="store_true",
                   help="instead, per figure FIG_tradeoff.png: safety against learning of BehaviorCloning, "
                        "VanillaDAgger and each DropoutDAgger setting, and where the trade-off holds")
    p.add_argument("--burden", action="store_true", help="instead, per figure FIG_burden.png: every line's safety "
                                                         "against learning, sized by the expert's share of the steps")
    p.set_defaults(func=_plot)


def _add_report(sub: argparse._SubParsersAction, formatter: type) -> None:
    p = sub.add_parser("report", help="Markdown tables of DIR's results beside the paper's curves",
                       formatter_class=formatter)
    p.add_argument("dir", help="a reproduce or run output folder (nothing is written there)")
    p.add_argument("--claims", action="store_true", help="only the paper's claims, checked")
    p.add_argument("--quiet", action="store_true", help="no status line on stderr")
    p.add_argument("--per-seed", action="store_true",
                   help="instead, each published point's percentile among the single seeds, and on how many seeds "
                        "each claim holds (with --claims, only the claims)")
    p.add_argument("--tradeoff", action="store_true",
                   help="instead, per DropoutDAgger setting: is it as safe as BehaviorCloning, does its novice "
                        "learn more, is VanillaDAgger less safe (dropdagger.results.tradeoff)")
    p.set_defaults(func=_report)


def _add_train_expert(sub: argparse._SubParsersAction, formatter: type) -> None:
    p = sub.add_parser("train-expert", help="train a HalfCheetah expert (TRPO, SAC or ARS; resumable)",
                       formatter_class=formatter,
                       description="Trains a HalfCheetah expert. Resuming reads checkpoint.zip, vecnormalize.pkl and "
                                   "replay_buffer.pkl from --out with pickle: resume only from folders you wrote.")
    p.add_argument("domain", help="half_cheetah")
    p.add_argument("--algorithm", choices=["trpo", "sac", "ars"], default="trpo",
                   help="trpo (sb3-contrib, the paper's), sac (stable-baselines3) or ars (sb3-contrib)")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--steps", dest="total_steps", type=int, help="environment steps (default 10M)")
    p.add_argument("--learning-rate", type=float)
    p.add_argument("--gamma", type=float, help="discount in (0, 1]")
    p.add_argument("--episode-seconds", type=float, help="training episode length (task time_limit)")
    p.add_argument("--frame-skip", type=int, help="physics steps per control step (task frame_skip, default 5)")
    p.add_argument("--final-eval-episodes", type=int, help="episodes of the final evaluation (default 50)")
    p.add_argument("--convention", choices=["rllab", "gym"], help="the task's convention (observation, reward, reset)")
    p.add_argument("--n-envs", type=int, help="TRPO: environments stepped together")
    p.add_argument("--batch-steps", type=int, help="TRPO: steps per iteration")
    p.add_argument("--target-kl", type=float, help="TRPO: KL step size")
    p.add_argument("--log-std-init", type=float, help="TRPO: initial log std of the policy")
    p.add_argument("--n-delta", type=int, help="ARS: random directions per iteration")
    p.add_argument("--n-top", type=int, help="ARS: best directions kept")
    p.add_argument("--delta-std", type=float, help="ARS: exploration noise")
    p.add_argument("--tau", type=float, help="SAC: target-critic averaging rate")
    p.add_argument("--train-freq", type=int, help="SAC: steps between updates (as many updates each time)")
    p.add_argument("--sde", dest="use_sde", action="store_const", const=True, help="SAC: gSDE exploration")
    p.add_argument("--out", default="runs/expert_half_cheetah", help="run folder (checkpoints, expert.pt)")
    p.add_argument("--export", default=None,
                   help="where to write the weights (default OUT/expert.pt; 'shipped' replaces the package's own)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_train_expert)


def _add_demo(sub: argparse._SubParsersAction, formatter: type) -> None:
    p = sub.add_parser("demo", help="roll out both tasks with their experts and draw them", formatter_class=formatter)
    p.add_argument("--out", default="results/demo", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--video", action="store_true", help="also write mp4 animations (a quick DropoutDAgger novice "
                                                          "in the room, the HalfCheetah expert), who acted on each frame")
    p.add_argument("--quiet", action="store_true", help="no status lines on stderr")
    p.set_defaults(func=_demo)


def _add_notebooks(sub: argparse._SubParsersAction, formatter: type) -> None:
    p = sub.add_parser("notebooks", help="copy the tutorial notebooks out of the installed package into DIR",
                       formatter_class=formatter)
    p.add_argument("dir", help="folder to copy them into (made if missing)")
    p.add_argument("--force", action="store_true", help="overwrite notebooks of the same name in DIR")

    def copy(args: argparse.Namespace) -> None:
        from dropdagger.notebooks import copy_to

        for path in copy_to(Path(args.dir), force=args.force):
            print(path)
    p.set_defaults(func=copy)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dropdagger", description="Safe interactive imitation learning.",
                                     formatter_class=_Formatter)
    sub = parser.add_subparsers(dest="command", required=True)
    formatter = _Formatter
    _add_run(sub, formatter)
    _add_reproduce(sub, formatter)
    _add_plot(sub, formatter)
    _add_report(sub, formatter)
    _add_train_expert(sub, formatter)
    _add_demo(sub, formatter)
    _add_notebooks(sub, formatter)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: local workers ended, what finished kept, one exit line (and
    no multiprocessing warnings after it: the interpreter exits normally)."""


def _terminated(signum: int, frame: object) -> None:
    raise Terminated


TRACKER_QUIET = "ignore::UserWarning:multiprocessing.resource_tracker"
"""A warnings filter for the processes a command starts: multiprocessing's resource tracker (a
process of its own) warns at its end of semaphores that workers ended by a signal or a death left
behind, after the command's one exit line; the command has already said what happened."""


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    if TRACKER_QUIET not in os.environ.get("PYTHONWARNINGS", ""):
        os.environ["PYTHONWARNINGS"] = ",".join(filter(None, (os.environ.get("PYTHONWARNINGS"), TRACKER_QUIET)))
    if os.getcwd() not in sys.path:  # "module:attribute" names from the current folder, as with `python -m`
        sys.path.insert(0, os.getcwd())
    previous = signal.signal(signal.SIGTERM, _terminated) if threading.current_thread() is threading.main_thread() \
        else None
    try:
        args.func(args)
    except KeyboardInterrupt as err:
        progress.close_all()  # a bar left open would be redrawn below the last line
        how, code = ("terminated", 143) if isinstance(err, Terminated) else ("interrupted", 130)
        parser.exit(code, f"dropdagger {args.command}: {how}; {INTERRUPTED.get(args.command, 'files already written are kept')}\n")
    except Exception as err:  # the library's errors are one line; anything else is a bug, shown whole
        experiments = sys.modules.get("dropdagger.experiments")  # where it is not loaded, no worker ran
        expected = (ValueError, OSError, ImportError,  # RunFolderError is a ValueError; a TypeError is a bug
                    *((experiments.Stopped,) if experiments else ()))
        if not isinstance(err, expected) or os.environ.get("DROPDAGGER_DEBUG"):
            raise
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        parser.exit(2, f"dropdagger {args.command}: error: {message}\n")
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)

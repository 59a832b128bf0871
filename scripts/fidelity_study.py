"""What shapes the learning curves: each hypothesis a variant of the paper's presets, run at a
reduced size on 3 seeds, ranked by its distance to the published curves and the checks of
the paper's claims that hold (dropdagger.results.claims).

    python scripts/fidelity_study.py                    # run (or read) every hypothesis, write the table
    python scripts/fidelity_study.py --only D0 D10      # some of them
    python scripts/fidelity_study.py --table-only       # the table from what has run
    python scripts/fidelity_study.py --list             # the hypotheses

Runs go to results/study/ (all hypotheses in one folder, figures named FIGURE.ID, so a run two
hypotheses share runs once; finished runs are read, not recomputed); the table to
docs/results/study/table.md and table.csv, the trade-off rows' (ids T0, T1, ...: is DropoutDAgger
as safe as BehaviorCloning while its novice learns more and VanillaDAgger is less safe?) to
docs/results/tradeoff/. Reduced size: 6 DAgger epochs of 25 combined and 25
novice-alone episodes (the published curves are compared over the same epochs 0-5).
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dropdagger import experiments, presets  # noqa: E402
from dropdagger.results import claims
from dropdagger.results.tradeoff import verdicts as tradeoff_verdicts  # noqa: E402
from dropdagger.util.tables import read_results, write_csv  # noqa: E402

SEEDS = (0, 1, 2)
REDUCED = ["dagger.epochs=6", "dagger.episodes=25", "dagger.eval_episodes=25"]
# The study's baseline is the literal reading of the paper: 100 passes over the data from scratch,
# Table II's lidar noise (the presets moved from it to what this study found).
LITERAL = ["novice.train_steps=", "novice.warm_start=false"]
DUBINS = ["task_kwargs.sigma_2=1.0"]  # the study's Dubins baseline noise (Table II's 10 is D1)
WARM_100 = ["novice.train_steps=100", "novice.warm_start=true"]  # the presets' budget (D7, H3)
SCAN = 'task_kwargs.noise_draw="scan"'

# id, what it tests, figures, --set overrides, changes to some [[runs]] entries {rule: {param: value}}
HYPOTHESES: list[tuple[str, str, tuple[str, ...], list[str], dict]] = [
    ("D0", "Dubins baseline: sigma_2 = 1, 100 passes from scratch, expert re-plans every step", ("fig5",), DUBINS, {}),
    ("D1", "sigma_2 = 10 (Table II)", ("fig5",), ["task_kwargs.sigma_2=10.0"], {}),
    ("D2", "sigma_2 = 0.5", ("fig5",), ["task_kwargs.sigma_2=0.5"], {}),
    ("D3", "sigma_2 = 2", ("fig5",), ["task_kwargs.sigma_2=2.0"], {}),
    ("D4", "sigma_2 = 0.3", ("fig5",), ["task_kwargs.sigma_2=0.3"], {}),
    ("D5", "Table II's sigmas read as variances (std sqrt(10) = 3.16 each)", ("fig5",),
     ["task_kwargs.sigma_1=3.1623", "task_kwargs.sigma_2=3.1623"], {}),
    ("D6", "100 minibatch updates per training, from scratch", ("fig5",), DUBINS + ["novice.train_steps=100"], {}),
    ("D7", "100 minibatch updates per training, warm start", ("fig5",),
     DUBINS + ["novice.train_steps=100", "novice.warm_start=true"], {}),
    ("D16", "500 minibatch updates per training, warm start", ("fig5",),
     DUBINS + ["novice.train_steps=500", "novice.warm_start=true"], {}),
    ("D8", "1 pass per training, warm start", ("fig5",), DUBINS + ["novice.train_epochs=1", "novice.warm_start=true"], {}),
    ("D9", "10 passes per training, from scratch", ("fig5",), DUBINS + ["novice.train_epochs=10"], {}),
    ("D10", "expert follows its plan, re-plans beyond 2 m", ("fig5",), DUBINS + ["expert.replan_distance=2.0"], {}),
    ("D11", "expert follows its plan, re-plans beyond 5 m", ("fig5",), DUBINS + ["expert.replan_distance=5.0"], {}),
    ("D12", "expert follows its initial plan (never re-plans off it)", ("fig5",),
     DUBINS + ["expert.replan_distance=inf"], {}),
    ("D13", "DropoutDAgger's novice acts with its deterministic action, not the samples' mean", ("fig5",), DUBINS,
     {"dropout_dagger": {"acts_with": "deterministic"}}),
    ("D14", "DropoutDAgger with N = 10 samples", ("fig5",), DUBINS, {"dropout_dagger": {"n": 10}}),
    ("D15", "the novice evaluated with dropout on (one MC sample per step)", ("fig5",),
     DUBINS + ["dagger.eval_policy=\"sample\""], {}),
    ("D17", "lidar noise drawn once per scan (z1, z2 shared by the 100 rays), sigma_2 = 1", ("fig5",),
     DUBINS + [SCAN], {}),
    ("D18", "lidar noise drawn once per scan, sigma_2 = 10 (Table II)", ("fig5",), ["task_kwargs.sigma_2=10.0", SCAN], {}),
    ("D19", "lidar noise drawn once per scan, sigma_2 = 1, the presets' budget (D7: 100 updates, warm start)",
     ("fig5",), DUBINS + WARM_100 + [SCAN], {}),
    ("D20", "lidar noise drawn once per scan, sigma_2 = 10, the presets' budget (D7)", ("fig5",),
     ["task_kwargs.sigma_2=10.0", SCAN] + WARM_100, {}),
    ("D21", "dropout on the hidden layers only (the observations whole), d = 0.05", ("fig5",),
     DUBINS + ["novice.dropout_inputs=false"], {}),
    ("D22", "dropout on the hidden layers only, d = 0.1", ("fig5",),
     DUBINS + ["novice.dropout_inputs=false", "novice.dropout=0.1"], {}),
    ("D23", "the novice's output bounded by tanh to the action range (+-1 rad/s), not linear and clipped",
     ("fig5",), DUBINS + ["novice.output_bound=1.0"], {}),
    ("H0", "HalfCheetah baseline: frame skip 5, rllab task, deterministic expert, 100 passes from scratch",
     ("fig3",), [], {}),
    ("H1", "gym's HalfCheetah-v1 as rllab ran it (17 observations, root velocity reward, uniform reset), "
     "its own TRPO expert", ("fig3",), ["task_kwargs.convention=\"gym\""], {}),
    ("H2", "100 minibatch updates per training, from scratch", ("fig3",), ["novice.train_steps=100"], {}),
    ("H3", "100 minibatch updates per training, warm start", ("fig3",),
     ["novice.train_steps=100", "novice.warm_start=true"], {}),
    ("H4", "1 pass per training, warm start", ("fig3",), ["novice.train_epochs=1", "novice.warm_start=true"], {}),
    ("H5", "5 passes per training, from scratch", ("fig3",), ["novice.train_epochs=5"], {}),
    ("H6", "a stochastic expert (TRPO's Gaussian, retrained with its log-std) acting and labelling with samples",
     ("fig3",), ["expert.variant=\"stochastic\"", "expert.stochastic=true", "expert.labels=\"sample\""], {}),
    ("H7", "the stochastic expert acting with samples, labelling with its mean", ("fig3",),
     ["expert.variant=\"stochastic\"", "expert.stochastic=true"], {}),
    ("H8", "the novice evaluated with dropout on (one MC sample per step)", ("fig3",),
     ["dagger.eval_policy=\"sample\""], {}),
    ("H9", "the retrained expert of H6 acting with its mean (the effect of the weights alone)", ("fig3",),
     ["expert.variant=\"stochastic\""], {}),
    ("H10", "H3 (100 updates, warm start) on gym's HalfCheetah-v1 (H1)", ("fig3",),
     ["novice.train_steps=100", "novice.warm_start=true", "task_kwargs.convention=\"gym\""], {}),
    ("H11", "H3 with the stochastic expert acting and labelling with samples (H6)", ("fig3",),
     ["novice.train_steps=100", "novice.warm_start=true", "expert.variant=\"stochastic\"", "expert.stochastic=true",
      "expert.labels=\"sample\""], {}),
    ("H12", "H3 with the stochastic expert acting with samples, labelling with its mean (H7)", ("fig3",),
     ["novice.train_steps=100", "novice.warm_start=true", "expert.variant=\"stochastic\"", "expert.stochastic=true"],
     {}),
    ("H13", "H3 with DropoutDAgger's tau at 0.6, where half the states pass its test", ("fig3",),
     ["novice.train_steps=100", "novice.warm_start=true"], {"dropout_dagger": {"tau": 0.6}}),
    ("H14", "10 passes per training, from scratch", ("fig3",), ["novice.train_epochs=10"], {}),
    ("H15", "5 passes per training, warm start", ("fig3",), ["novice.train_epochs=5", "novice.warm_start=true"], {}),
    ("H16", "H5 (5 passes from scratch) on gym's HalfCheetah-v1 (H1)", ("fig3",),
     ["novice.train_epochs=5", "task_kwargs.convention=\"gym\""], {}),
    ("H17", "20 passes per training, from scratch", ("fig3",), ["novice.train_epochs=20"], {}),
    ("H18", "dropout on the hidden layers only (the observations whole), d = 0.05", ("fig3",),
     ["novice.dropout_inputs=false"], {}),
    ("H19", "dropout on the hidden layers only, d = 0.1", ("fig3",),
     ["novice.dropout_inputs=false", "novice.dropout=0.1"], {}),
    ("H20", "the novice's output bounded by tanh to the action range (+-1), not linear and clipped", ("fig3",),
     ["novice.output_bound=1.0"], {}),
]

# Trade-off rows: a setting where DropoutDAgger is as safe as BehaviorCloning, its novice learns
# more than BehaviorCloning's and VanillaDAgger is less safe (`tradeoff`). Only those three rules
# run; the same reduced size and literal reading underneath, the hypotheses' ids start with T.
THREE = ("behavior_cloning", "dropout_dagger", "vanilla_dagger")
SMALL = ["dagger.episodes=5"]  # 5 combined episodes per epoch (the novice-alone ones stay 25)
TAU_SQRT6 = round(0.3 * math.sqrt(6), 3)  # tau = 0.3 per action dimension, as an L2 radius in six
TRADEOFF: list[tuple[str, str, tuple[str, ...], list[str], dict]] = [
    ("T0", "Dubins sigma_2 = 1 with 5 combined episodes per epoch", ("fig5",), DUBINS + SMALL, {}),
    ("T1", "Dubins sigma_2 = 0.5 with 5 combined episodes per epoch", ("fig5",), ["task_kwargs.sigma_2=0.5"] + SMALL,
     {}),
    ("T2", "Dubins sigma_2 = 1, the car at 5 m/s, time limit 60 s", ("fig5",),
     DUBINS + ["task_kwargs.speed=5.0", "task_kwargs.time_limit=60.0"], {}),
    ("T3", "Dubins sigma_2 = 1, the car at 2 m/s, time limit 150 s", ("fig5",),
     DUBINS + ["task_kwargs.speed=2.0", "task_kwargs.time_limit=150.0"], {}),
    ("T4", f"HalfCheetah, H3's budget, DropoutDAgger's tau x sqrt(6) = {TAU_SQRT6} (L2)", ("fig3",), WARM_100,
     {"dropout_dagger": {"tau": TAU_SQRT6}}),
    ("T5", "HalfCheetah, H3's budget, DropoutDAgger's tau-ball per dimension (max-norm, tau = 0.3)", ("fig3",),
     WARM_100, {"dropout_dagger": {"norm": "max"}}),
    ("T6", f"noisy HalfCheetah (fig4), H3's budget, tau = {TAU_SQRT6} (L2)", ("fig4",), WARM_100,
     {"dropout_dagger": {"tau": TAU_SQRT6}}),
    ("T7", f"HalfCheetah, H3's budget, tau = {TAU_SQRT6} (L2), 5 combined episodes per epoch", ("fig3",),
     WARM_100 + SMALL, {"dropout_dagger": {"tau": TAU_SQRT6}}),
    ("T9", "HalfCheetah, H3's budget, DropoutDAgger's tau = 0.65 (L2), between H13's 0.6 and T4's", ("fig3",),
     WARM_100, {"dropout_dagger": {"tau": 0.65}}),
    ("T8", "gym's HalfCheetah-v1, 5 passes from scratch (H16), 5 combined episodes per epoch", ("fig3",),
     ["novice.train_epochs=5", "task_kwargs.convention=\"gym\""] + SMALL, {}),
    ("T10", "HalfCheetah, H3's budget, dropout on the hidden layers only (d = 0.05), tau = 0.3 (L2)", ("fig3",),
     WARM_100 + ["novice.dropout_inputs=false"], {}),
    ("T11", "HalfCheetah, H3's budget, dropout on the hidden layers only (d = 0.05), tau = 0.6 (L2)", ("fig3",),
     WARM_100 + ["novice.dropout_inputs=false"], {"dropout_dagger": {"tau": 0.6}}),
    ("T12", "HalfCheetah, H3's budget, dropout on the hidden layers only (d = 0.05), tau = 0.7 (L2)", ("fig3",),
     WARM_100 + ["novice.dropout_inputs=false"], {"dropout_dagger": {"tau": 0.7}}),
    ("T13", "HalfCheetah, H3's budget, dropout on the hidden layers only (d = 0.05), tau = 0.8 (L2)", ("fig3",),
     WARM_100 + ["novice.dropout_inputs=false"], {"dropout_dagger": {"tau": 0.8}}),
    ("T14", "HalfCheetah, H3's budget, dropout on the hidden layers only (d = 0.1), tau = 0.6 (L2)", ("fig3",),
     WARM_100 + ["novice.dropout_inputs=false", "novice.dropout=0.1"], {"dropout_dagger": {"tau": 0.6}}),
    ("T15", "HalfCheetah, H3's budget, dropout on the hidden layers only (d = 0.1), tau = 0.8 (L2)", ("fig3",),
     WARM_100 + ["novice.dropout_inputs=false", "novice.dropout=0.1"], {"dropout_dagger": {"tau": 0.8}}),
]


def presets_of(hid: str, figures: tuple[str, ...], overrides: list[str], run_changes: dict) -> list[dict]:
    """The hypothesis's presets: the paper's figures with its changes, at the reduced size,
    named FIGURE.ID (all hypotheses share one output folder, so identical runs are shared);
    a trade-off row's with only the rules its verdict reads."""
    out = []
    for figure in figures:
        literal = LITERAL + (["task_kwargs.sigma_2=10.0"] if figure in ("fig5", "fig6") else [])
        preset = copy.deepcopy(presets.apply_overrides(presets.load_preset(figure), literal + REDUCED + overrides))
        preset["figure"] = f"{figure}.{hid}"
        if hid.startswith("T"):
            preset["runs"] = [run for run in preset["runs"] if run["rule"] in THREE]
        for run in preset["runs"]:
            run.update(run_changes.get(run["rule"], {}))
        out.append(preset)
    return out


def command(hid: str) -> str:
    return f"python scripts/fidelity_study.py --only {hid}"


def distances(rows: list[dict]) -> dict[str, dict[str, float]]:
    """Per figure: |measured mean - published| over lines and common epochs, for safety and
    learning, in units of the paper's expert return on HalfCheetah (its BehaviorCloning
    safety, about 400) and in returns on the Dubins room."""
    mine, paper = claims.means_of(rows), claims.published_means()
    out = {}
    for figure, lines in mine.items():
        scale = float(np.mean(paper[figure]["behavior_cloning"]["safety"])) if figure in ("fig3", "fig4") else 1.0
        gaps = {"safety": [], "learning": []}
        for key, curves in lines.items():
            for metric, values in curves.items():
                published = paper.get(figure, {}).get(key, {}).get(metric)
                if published is not None:
                    n = min(len(values), len(published))
                    gaps[metric].append(np.abs(values[:n] - np.asarray(published[:n])).mean() / scale)
        out[figure] = {m: float(np.mean(v)) if v else math.nan for m, v in gaps.items()}
    return out


def rows_of(hid: str, out: Path) -> list[dict]:
    """The hypothesis's finished records, figure names without the ".ID"."""
    suffix = f".{hid}"
    return [{**r, "figure": r["figure"][: -len(suffix)]} for r in read_results(out / "results.csv")
            if str(r["figure"]).endswith(suffix)]


def summary(hid: str, note: str, out: Path) -> list[dict]:
    rows = rows_of(hid, out)
    if not rows:
        return []
    checks = claims.evaluate(claims.means_of(rows))
    table = []
    for figure, gap in distances(rows).items():
        mine = [c for c in checks if c.figure == figure]
        table.append({
            "id": hid, "hypothesis": note, "figure": figure,
            "distance_safety": round(gap["safety"], 3), "distance_learning": round(gap["learning"], 3),
            **hand_over([r for r in rows if r["figure"] == figure]),
            "checks_held": f"{sum(c.holds is True for c in mine)}/{sum(c.holds is not None for c in mine)}",
            "held": " ".join(c.id for c in mine if c.holds),
            "command": command(hid),
        })
    return table


def hand_over(rows: list[dict]) -> dict[str, float]:
    """The tension the study measures: how good the novices are before any DAgger data (epoch
    0's learning return, over every rule; on HalfCheetah as a fraction of the expert's return) and
    how much DropoutDAgger's novice drives at the last epoch."""
    first = [r for r in rows if int(r["epoch"]) == 0]
    start = float(np.mean([float(r["learning_return"]) for r in first]))
    if str(rows[0].get("task", "")).startswith("half_cheetah"):
        # The expert's return on the evaluation starts; runs that predate that column: on its
        # own starts (BehaviorCloning's safety, where the expert drives every step).
        known = [float(r["expert_return"]) for r in first if r.get("expert_return") not in (None, "")]
        start /= float(np.mean(known or [float(r["safety_return"]) for r in first if r["rule"] == "behavior_cloning"]))
    dropout = [r for r in rows if r["rule"] == "dropout_dagger"]
    last = max(int(r["epoch"]) for r in dropout) if dropout else 0
    share = [float(r["novice_fraction"]) for r in dropout if int(r["epoch"]) == last]
    return {"epoch0_learning": round(start, 3), "dropout_drives_last": round(float(np.mean(share)), 3) if share else math.nan}


def tradeoff(hid: str, note: str, out: Path) -> list[dict]:
    """The trade-off verdict (`dropdagger.results.tradeoff`) of the row's DropoutDAgger run, with the
    wall minutes of the runs' recorded phases (on a shared machine, not CPU time)."""
    rows = rows_of(hid, out)
    found = tradeoff_verdicts(rows) if rows else []
    if not found:
        return []
    (v,) = found
    return [{
        "id": hid, "setting": note, "figure": rows[0]["figure"], "seeds": len(v.seeds),
        "epochs": max(int(float(r["epoch"])) for r in rows) + 1, "margin": round(v.margin, 3),
        **{f"{rule}_{metric}": round(values[rule], 3) for metric, values in (("safety", v.safety), ("learning", v.learning))
           for rule in THREE},
        "dropout_drives": round(v.drives, 3),
        "dropout_as_safe": v.held[0], "dropout_learns_more": v.held[1], "vanilla_less_safe": v.held[2],
        "verdict": "trade-off" if v.holds else f"{sum(v.held)}/3",
        "seeds_all_three": v.seeds_holding,
        "run_minutes": round(sum(float(r[c]) for r in rows for c in r if c.startswith("time_")) / 60, 1),
        "command": command(hid),
    }]


def tradeoff_markdown(table: list[dict]) -> str:
    lines = ["| id | setting | margin | safety: BC / DropoutDAgger / VanillaDAgger | learning: BC / DropoutDAgger / VanillaDAgger | "
             "(1) DropoutDAgger as safe | (2) its novice learns more | (3) VanillaDAgger less safe | verdict | "
             "seeds holding all three | DropoutDAgger's novice drives | run min |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    yes = {True: "yes", False: "no", "True": "yes", "False": "no"}
    for r in sorted(table, key=lambda r: int(r["id"][1:])):
        lines.append(
            f"| {r['id']} | {r['setting']} | {float(r['margin']):.2f} | {float(r['behavior_cloning_safety']):.2f} / "
            f"{float(r['dropout_dagger_safety']):.2f} / {float(r['vanilla_dagger_safety']):.2f} | "
            f"{float(r['behavior_cloning_learning']):.2f} / {float(r['dropout_dagger_learning']):.2f} / "
            f"{float(r['vanilla_dagger_learning']):.2f} | "
            f"{yes[r['dropout_as_safe']]} | {yes[r['dropout_learns_more']]} | {yes[r['vanilla_less_safe']]} | "
            f"{r['verdict']} | {int(float(r['seeds_all_three']))}/{int(float(r['seeds']))} | {float(r['dropout_drives']):.2f} | "
            f"{float(r['run_minutes']):.1f} |")
    lines.append("")
    lines.append("Safety: the combined system's return, mean over DAgger epochs 0-5; learning: the novice alone, mean "
                 "over epochs 1-5; each the mean over seeds (reduced size: 6 epochs of 25 novice-alone episodes, 25 "
                 "combined unless the row says otherwise). The trade-off holds where (1) DropoutDAgger's safety >= "
                 "BehaviorCloning's - margin, (2) DropoutDAgger's learning >= BehaviorCloning's + margin and (3) "
                 "VanillaDAgger's safety <= BehaviorCloning's - margin; margin 0.1 on the Dubins room, 5% of the "
                 "expert's return on HalfCheetah. Seeds holding all three: the same test on each seed's own means. "
                 "DropoutDAgger's novice drives: its share of the combined system's steps, mean over epochs. Run min: "
                 "the wall minutes of the runs' recorded phases (rollout, labels, training, evaluation) on a 2-core "
                 "machine shared with other jobs, not CPU time. Each row: `python scripts/fidelity_study.py --only ID`; "
                 "`--table-only` rebuilds this table and the study's from finished runs.")
    return "\n".join(lines) + "\n"


def _cell(value: object) -> str:
    return "-" if value in (None, "") or not math.isfinite(float(value)) else f"{float(value):.2f}"


def markdown(table: list[dict]) -> str:
    lines = ["| id | hypothesis | figure | distance: safety | distance: learning | checks held | which | "
             "epoch-0 learning | DropoutDAgger's novice drives, last epoch |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(table, key=lambda r: (r["figure"], r["distance_learning"])):
        lines.append(f"| {r['id']} | {r['hypothesis']} | {r['figure']} | {r['distance_safety']:.3f} | "
                     f"{r['distance_learning']:.3f} | {r['checks_held']} | {r['held'] or '-'} | "
                     f"{_cell(r.get('epoch0_learning'))} | {_cell(r.get('dropout_drives_last'))} |")
    lines.append("")
    lines.append("Distance: |measured mean - published| over the figure's lines and DAgger epochs 0-5, in units "
                 "of the paper's expert return (about 400) on HalfCheetah and in returns on the Dubins room; rows "
                 "sorted by the learning distance within each figure. Epoch-0 learning: the novices' mean "
                 "return before any DAgger data, over every rule (HalfCheetah: as a fraction of the expert's; the "
                 "paper's is 0.16-0.39). Each row: "
                 "`python scripts/fidelity_study.py --only ID`.")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", help="hypothesis ids")
    parser.add_argument("--table-only", action="store_true", help="write the table from finished runs")
    parser.add_argument("--list", action="store_true", help="list the hypotheses")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default=str(ROOT / "results" / "study"))
    parser.add_argument("--docs", default=str(ROOT / "docs" / "results" / "study"))
    parser.add_argument("--tradeoff-docs", default=str(ROOT / "docs" / "results" / "tradeoff"))
    args = parser.parse_args()
    every = HYPOTHESES + TRADEOFF
    by_id = {h[0]: h for h in every}
    unknown = sorted(set(args.only or ()) - set(by_id))
    if unknown:
        raise SystemExit(f"unknown hypotheses {unknown}; valid: {list(by_id)}")
    chosen = [by_id[h] for h in args.only] if args.only else every  # in the order asked
    if args.list:
        for hid, note, figures, overrides, changes in chosen:
            print(f"{hid:4s} {','.join(figures):5s} {note}  {' '.join(overrides)} {changes or ''}")
        return
    study, trade = [], []
    out = Path(args.out)
    for hid, note, figures, overrides, changes in chosen:
        if not args.table_only:
            tic = time.perf_counter()
            experiments.reproduce(presets_of(hid, figures, overrides, changes), SEEDS, out, workers=args.workers,
                                  progress=False, plot=False)
            print(f"{hid}: {time.perf_counter() - tic:.0f} s", flush=True)
        if (out / "results.csv").exists():
            if hid.startswith("T"):
                trade += tradeoff(hid, note, out)
            else:
                study += summary(hid, note, out)
    for docs, table, render in ((Path(args.docs), study, markdown), (Path(args.tradeoff_docs), trade, tradeoff_markdown)):
        if table:
            write_table(docs, table, render)


def write_table(docs: Path, table: list[dict], render) -> None:
    """Writes `table` to docs/table.csv and table.md; the rows already there of hypotheses with no
    finished runs here stay."""
    docs.mkdir(parents=True, exist_ok=True)
    if (docs / "table.csv").exists():
        fresh = {r["id"] for r in table}
        table = [r for r in read_results_any(docs / "table.csv") if r["id"] not in fresh] + table
    write_csv(docs / "table.csv", table)
    (docs / "table.md").write_text(render(table))
    print(render(table))


def read_results_any(path: Path) -> list[dict]:
    from dropdagger.util.tables import read_csv

    return read_csv(path)


if __name__ == "__main__":
    main()

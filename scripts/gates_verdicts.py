"""Which gate wins where: per task of a `gates` results folder, the lines as safe as
BehaviorCloning, and among them the best on learning and on the expert's burden, with every line
that does not differ from the best beyond the seed spread.

    python scripts/gates_verdicts.py results/gates > docs/results/gates/verdicts.md

Measures are means over epochs, then over seeds, as `dropdagger report` gives them. A line is as
safe as BehaviorCloning where its safety is at least BehaviorCloning's less the trade-off's
margin (`tradeoff.margin_of`: 0.1 on the room, 5% of the expert's return on HalfCheetah). Two
lines differ beyond the seed spread where their means differ by more than the larger of their
two standard deviations over seeds; a line within that of the best ties with it, and ties do
not count as wins. BehaviorCloning (the expert always drives) and ExpertLabelsOnly (never) are
the ends of the range, not gates, and are left out of the comparisons.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping, Sequence

from dropdagger.presets.outputs import output_rows
from dropdagger.results.report import summarise
from dropdagger.results.tradeoff import margin_of

ENDS = ("BehaviorCloning", "ExpertLabelsOnly")


def value(line: Mapping, key: str) -> tuple[float, float]:
    """A line's mean and standard deviation over seeds of one measure."""
    return (line[key], line[f"{key}_sd"]) if key in ("safety_mean", "learning_mean") else line[key]


def best(pool: Sequence[Mapping], key: str, pick: Callable) -> str:
    """The best line of `pool` on `key` and the lines that tie with it, as Markdown."""
    top = pick(pool, key=lambda line: value(line, key)[0])
    mean, sd = value(top, key)
    ties = [line for line in pool if line is not top and abs(value(line, key)[0] - mean) <= max(sd, value(line, key)[1])]
    text = f"{top['line']} ({mean:.2f} +- {sd:.2f})"
    return text + (f", tied within the seed spread by {'; '.join(_shown(line, key) for line in ties)}" if ties
                   else ", ahead of every other line beyond the seed spread")


def _shown(line: Mapping, key: str) -> str:
    mean, sd = value(line, key)
    return f"{line['line']} ({mean:.2f} +- {sd:.2f})"


def verdicts(lines: Sequence[Mapping], margin: float) -> list[str]:
    """The figure's bullets: who is as safe as BehaviorCloning, and the best of them."""
    cloning = next(line for line in lines if line["line"] == "BehaviorCloning")
    gates = [line for line in lines if line["line"] not in ENDS]
    safe = [line for line in gates if line["safety_mean"] >= cloning["safety_mean"] - margin]
    out = [f"- **as safe as BehaviorCloning** (safety >= {cloning['safety_mean']:.2f} - {margin:.2f}): "
           + ("; ".join(_shown(line, "safety_mean") for line in safe) if safe else "none")]
    if safe:
        out += [f"- **learns best among them**: {best(safe, 'learning_mean', max)}",
                f"- **asks least of the expert among them** (its share of the steps): {best(safe, 'expert_share', min)}",
                f"- **fewest interventions among them** (per episode): {best(safe, 'interventions', min)}"]
    out.append(f"- **learns best of every rule** (the ends aside), whatever its safety: {best(gates, 'learning_mean', max)}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dir", help="a results folder of the gates preset")
    args = parser.parse_args()
    rows = output_rows(args.dir)
    for figure, lines in summarise(rows).items():
        seeds = "/".join(map(str, sorted({line["seeds"] for line in lines})))
        margin = margin_of([r for r in rows if r["figure"] == figure])
        print(f"### {figure}\n\n{seeds} seeds; means over epochs, +- the standard deviation over seeds:\n")
        print("\n".join(verdicts(lines, margin)) + "\n")


if __name__ == "__main__":
    main()

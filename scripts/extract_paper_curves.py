"""Extracts the published curves (pgfplots coordinates) from the paper's LaTeX source.

Writes dropdagger/data/paper_curves.json, which `dropdagger plot` draws faintly beside the
reproduced curves. Usage:

    python scripts/extract_paper_curves.py ../shared/seed/000_4090fcb362226a96.txt
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

# The paper's figures in order of appearance, and the rule ids of their legend entries.
FIGURES = ["fig3", "fig4", "fig5", "fig6"]
LEGEND_TO_RULE = {
    "DropoutDAgger": "dropout_dagger",
    "VanillaDAgger": "vanilla_dagger",
    "SafeDAgger*": "safe_dagger_star",
    "Behavior Cloning": "behavior_cloning",
    "ExpertLabelsOnly": "expert_labels_only",
}


def parse(text: str) -> dict:
    figures = re.split(r"\\begin\{tikzpicture\}", text)[1:]
    figures = [f for f in figures if "addplot" in f]
    if len(figures) != len(FIGURES):
        raise ValueError(f"expected {len(FIGURES)} plotted figures, found {len(figures)}")
    out: dict = {}
    for name, body in zip(FIGURES, figures):
        panels = re.split(r"\\nextgroupplot", body)[1:] or [body]
        curves: dict = {}
        for panel_index, panel in enumerate(panels):
            panel_name = ("safety", "learning")[panel_index] if len(panels) == 2 else "learning"
            plots = re.findall(r"\\addplot\+\s*\[([^\]]*)\]\s*coordinates\s*\{([^}]*)\}", panel)
            legends = re.findall(r"\\addlegendentry\{([^}]*)\}", panel)
            for i, (style, coords) in enumerate(plots):
                points = [tuple(map(float, p)) for p in re.findall(r"\(([-\d.e]+),\s*([-\d.e]+)\)", coords)]
                key = legend_key(name, legends[i] if i < len(legends) else None, i, legends_of(body))
                curves.setdefault(key, {})[panel_name] = [y for _, y in sorted(points)]
        out[name] = curves
    return out


def legends_of(body: str) -> list[str]:
    return re.findall(r"\\addlegendentry\{([^}]*)\}", body)


def legend_key(figure: str, legend: str | None, index: int, all_legends: list[str]) -> str:
    legend = legend if legend is not None else all_legends[index]
    if figure == "fig6":
        m = re.match(r"\$\\tau=([\d.]+), p=([\d.]+), d=([\d.]+)\$", legend)
        tau, p, d = m.groups()
        return f"dropout_dagger tau={tau} p={p} d={d}"
    return LEGEND_TO_RULE[legend]


def main(argv: list[str]) -> None:
    source = Path(argv[0])
    curves = parse(source.read_text())
    target = Path(__file__).resolve().parent.parent / "dropdagger" / "data" / "paper_curves.json"
    payload = {"source": "Menda, Driggs-Campbell, Kochenderfer (2017), LaTeX source, pgfplots coordinates",
               "figures": curves}
    target.write_text(json.dumps(payload, indent=1) + "\n")
    print(f"wrote {target}: " + ", ".join(f"{k}: {len(v)} curves" for k, v in curves.items()))


if __name__ == "__main__":
    main(sys.argv[1:])

"""The one colour, line style and marker each line of a figure has in every panel and picture
of it: curves (`plotting`), fans (`fans`) and the trade-off's points (`tradeoff`) alike."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence

import matplotlib

from dropdagger.results.curves import NAMES, by_setting, lines

COLORS = dict(zip(NAMES, matplotlib.colormaps["tab10"].colors))
"""Each named rule's colour."""


def _styles(order: Sequence[str], info: Mapping[str, tuple[str, str, str]], per_setting: bool) -> dict[str, dict]:
    """Colour by rule (or by (tau, p), the line style telling d), and a marker per line, so
    lines that lie on top of each other stay visible."""
    colors = matplotlib.colormaps["tab10"].colors
    markers = ["o", "s", "^", "D", "v", "P", "X", "*", "<", ">"]
    styles = {}
    named = [line for line in order if not per_setting or "tau=" not in info[line][1]]
    dashes = ["-", "--", "-.", (0, (1, 1))]
    seen: dict[str, int] = defaultdict(int)  # a rule's later lines (two configurations): other dashes
    for i, line in enumerate(named):  # by rule: the rule's colour and marker
        rule = info[line][0]
        styles[line] = {"color": COLORS.get(rule, colors[i % 10]), "linestyle": dashes[seen[rule] % len(dashes)],
                        "marker": markers[((list(NAMES).index(rule) if rule in NAMES else i) + seen[rule]) % len(markers)]}
        seen[rule] += 1
    if len(named) == len(order):
        return styles
    taken = {styles[line]["color"] for line in named}
    colors = [c for c in colors if c not in taken]  # settings' colours apart from the named rules'
    labels = {line: info[line][1] for line in order if line not in styles}
    heads = sorted({lab.rsplit(",", 1)[0] for lab in labels.values()})
    rates = sorted({lab.rsplit("d=", 1)[-1].split(" ")[0] for lab in labels.values()}, key=lambda d: (d == "concrete", d))
    for line, lab in labels.items():
        head, rate = lab.rsplit(",", 1)[0], lab.rsplit("d=", 1)[-1].split(" ")[0]
        styles[line] = {"color": colors[heads.index(head) % len(colors)], "linestyle": dashes[rates.index(rate) % len(dashes)],
                        "marker": markers[rates.index(rate) % len(markers)]}
    return styles


def line_styles(rows: Sequence[Mapping]) -> tuple[list[str], dict[str, tuple[str, str, str]], dict[str, dict]]:
    """A figure's lines in legend order, their (rule, label, key) and their styles: the one
    colour and marker each line has in every panel and picture of the figure (curves, fans and
    the trade-off's points alike)."""
    info = lines(rows)
    order = sorted(info, key=lambda line: (list(NAMES).index(info[line][0]) if info[line][0] in NAMES else 99,
                                           info[line][1]))
    return order, info, _styles(order, info, by_setting(rows))

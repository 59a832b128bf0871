"""Writes the notebooks without their solutions, for students: every cell tagged `solution` becomes
an empty cell to fill in, and the exercise's checker call.

    python scripts/student_notebooks.py [--out results/student-notebooks]    (make student-notebooks)
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def student_version(notebook: dict) -> tuple[dict, int]:
    """The notebook with its solution cells replaced; returns it and how many were replaced."""
    cells, replaced = [], 0
    for cell in notebook["cells"]:
        if "solution" not in cell.get("metadata", {}).get("tags", []):
            cells.append(cell)
            continue
        replaced += 1
        source = "".join(cell["source"])
        number = re.search(r"[Ss]olution to exercise (\d+)", source)
        n = number.group(1) if number else str(replaced)
        checker = re.search(r"(tutorial\.check_exercise_\d+\(.*\))", source)
        stub = f"# Exercise {n}: your solution here\n\n"
        if checker:
            stub += f"# When it is done, check it:\n# print({checker.group(1)})\n"
        cells.append({"cell_type": "code", "metadata": {"tags": ["exercise"]}, "execution_count": None,
                      "outputs": [], "source": stub.splitlines(keepends=True)})
    return {**notebook, "cells": cells}, replaced


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(ROOT / "results" / "student-notebooks"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        notebook, replaced = student_version(json.loads(path.read_text()))
        (out / path.name).write_text(json.dumps(notebook, indent=1) + "\n")
        print(f"{out / path.name}: {replaced} solution(s) removed")


if __name__ == "__main__":
    main()

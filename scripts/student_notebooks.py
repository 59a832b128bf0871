"""Writes the notebooks without their solutions, for students: every cell tagged `solution`
becomes a cell to fill in with the exercise's checker call (commented out), and every cell
tagged `teacher` (the discussion of a solution) is left out.

    python scripts/student_notebooks.py [--out results/student-notebooks]    (make student-notebooks)
"""

from __future__ import annotations

import argparse
import ast
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REMOVED = "teacher"
SOLUTION = "solution"


def checker_call(source: str) -> str | None:
    """The solution's statement that prints an exercise checker's verdict, as written."""
    lines = [line for line in source.splitlines() if not line.lstrip().startswith(("%", "!"))]
    code = "\n".join(lines)
    for node in ast.walk(ast.parse(code)):
        if (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)
                and re.search(r"check_exercise_\d+", ast.get_source_segment(code, node) or "")):
            return ast.get_source_segment(code, node)
    return None


def stub(source: str, number: str) -> str:
    """The student's empty cell for an exercise whose solution is `source`."""
    text = f"# Exercise {number}: your solution here\n\n"
    call = checker_call(source)
    if call:
        text += "# When it is done, check it:\n" + "".join(f"# {line}\n" for line in call.splitlines())
    return text


def student_version(notebook: dict) -> tuple[dict, int]:
    """The notebook with its solution cells replaced by stubs and its teacher cells removed;
    returns it and how many solutions were replaced."""
    cells, replaced = [], 0
    for cell in notebook["cells"]:
        tags = cell.get("metadata", {}).get("tags", [])
        if REMOVED in tags:
            continue
        if SOLUTION not in tags:
            cells.append(cell)
            continue
        replaced += 1
        source = "".join(cell["source"])
        number = re.search(r"[Ss]olution to exercise (\d+)", source)
        cells.append({"cell_type": "code", "id": cell.get("id", f"exercise-{replaced}"),
                      "metadata": {"tags": ["exercise"]}, "execution_count": None, "outputs": [],
                      "source": stub(source, number.group(1) if number else str(replaced)).splitlines(keepends=True)})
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

"""CSV tables of results: one dict per row, written with the union of the rows' columns."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path


def write_csv(path: str | Path, rows: Sequence[dict], first: Sequence[str] = ()) -> Path:
    """Writes `rows` with the columns in `first` leading, then any others in order of appearance."""
    fields = list(first)
    for row in rows:
        fields += [k for k in row if k not in fields]
    path = Path(path)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return path


def read_csv(path: str | Path) -> list[dict]:
    """Reads a table back, numbers as floats and empty cells as ""."""
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for key, value in row.items():
            try:
                row[key] = float(value) if value != "" else ""
            except ValueError:
                pass
    return rows

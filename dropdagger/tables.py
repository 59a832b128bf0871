"""CSV tables of results: one dict per row, written with the union of the rows' columns."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from dropdagger.files import atomic_write


def csv_text(rows: Sequence[Mapping], first: Sequence[str] = ()) -> str:
    """The rows as CSV text, the columns in `first` leading, then any others in order of appearance."""
    fields = list(first)
    for row in rows:
        fields += [k for k in row if k not in fields]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def write_csv(path: str | Path, rows: Sequence[Mapping], first: Sequence[str] = ()) -> Path:
    """Writes `rows` to `path` atomically (a temporary file renamed into place)."""
    path = Path(path)
    atomic_write(path, csv_text(rows, first).encode())
    return path


def read_csv(path: str | Path, required: Sequence[str] = ()) -> list[dict]:
    """Reads a table back, numbers as floats and empty cells as "".

    Raises:
      ValueError: for a file that is not a CSV table, lacks a `required` column, or has a
        row with missing cells or a NaN in a required column, naming the file and row.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as err:
        raise ValueError(f"{path} is not a text CSV table ({err.reason})") from err
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        raise ValueError(f"{path} is empty: no header row")
    missing = [c for c in required if c not in reader.fieldnames]
    if missing:
        raise ValueError(f"{path} lacks the columns {missing} (it has {reader.fieldnames})")
    rows = []
    for number, row in enumerate(reader, start=2):
        if None in row or any(v is None for v in row.values()):
            raise ValueError(f"{path}, line {number}: the row has {'more' if None in row else 'fewer'} cells "
                             f"than the header (a truncated or damaged table)")
        for key, value in row.items():
            try:
                row[key] = float(value) if value != "" else ""
            except ValueError:
                pass
        for key in required:
            value = row[key]
            if value == "" or (isinstance(value, float) and math.isnan(value)):
                raise ValueError(f"{path}, line {number}: column {key!r} is empty or NaN")
        rows.append(row)
    return rows


RESULT_COLUMNS = ("figure", "rule", "tau", "p", "dropout", "seed", "epoch", "safety_return", "learning_return",
                  "novice_fraction", "crashes", "dataset_size")
"""The leading columns of a results table (one row per figure, rule setting, seed and epoch)."""
REQUIRED = ("figure", "rule", "seed", "epoch", "safety_return", "learning_return", "novice_fraction")
"""Columns every row of a results table must fill."""


def read_results(path: str | Path) -> list[dict]:
    """Rows of a results table, numbers as floats (checked: a damaged table is an error)."""
    return read_csv(path, REQUIRED)

"""CSV tables of results: one dict per row, written with the union of the rows' columns."""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

from dropdagger.util.files import atomic_write

INTEGER = re.compile(r"^[+-]?[0-9]+$")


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


def _cell(text: str) -> int | float | str:
    """A cell read back as written: whole numbers as ints (exact at any size, so a seed above
    2**53 stays itself and a count stays a count), other numbers as floats, the rest as text."""
    if INTEGER.match(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def read_csv(path: str | Path, required: Sequence[str] = ()) -> list[dict]:
    """Reads a table back, whole numbers as ints, other numbers as floats, empty cells as "".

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
    repeated = sorted({c for c in reader.fieldnames if reader.fieldnames.count(c) > 1})
    if repeated:
        raise ValueError(f"{path}, line 1: the columns {repeated} appear more than once (a damaged or pasted header)")
    missing = [c for c in required if c not in reader.fieldnames]
    if missing:
        raise ValueError(f"{path} lacks the columns {missing} (it has {reader.fieldnames})")
    rows = []
    for number, row in enumerate(reader, start=2):
        if None in row or any(v is None for v in row.values()):
            raise ValueError(f"{path}, line {number}: the row has {'more' if None in row else 'fewer'} cells "
                             f"than the header (a truncated or damaged table)")
        for key, value in row.items():
            row[key] = _cell(value)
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


COUNTS = ("seed", "epoch", "crashes", "dataset_size", "combined_steps", "expert_queries", "learning_crashes")
"""Columns that count something: integers >= 0 where filled."""
SHARES = ("novice_fraction", "expert_share")
"""Columns that are shares of steps: in [0, 1]."""


def line_of(row: Mapping) -> str:
    """What makes a row part of one line: its setting column (the rule's full settings and
    the configuration's hash) where the table has one, else rule, tau, p and d."""
    return str(row.get("setting") or f"{row['rule']}|{row.get('tau')}|{row.get('p')}|{row['dropout']}")


def _check_cells(row: Mapping, where: str) -> None:
    """Refuses an empty required cell, a non-finite number, a count that is not an integer >= 0
    and a share outside [0, 1]."""
    for key in REQUIRED:
        if row.get(key, "") in ("", None):
            raise ValueError(f"{where}: column {key!r} is empty or missing")
    for key, value in row.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{where}: column {key!r} is {value} (a finite number expected)")
    for key in COUNTS:
        value = row.get(key, "")
        if value != "" and not (isinstance(value, (int, float)) and float(value).is_integer() and value >= 0):
            raise ValueError(f"{where}: column {key!r} is {value!r} (an integer >= 0 expected)")
    for key in SHARES:
        value = row.get(key, "")
        if value != "" and not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
            raise ValueError(f"{where}: column {key!r} is {value!r} (a share in [0, 1] expected)")


def check_results(rows: Sequence[Mapping], places: Sequence[str] | None = None) -> list[dict]:
    """Returns `rows` if they form a results table that can be averaged, else raises.

    Every reader of results (`read_results`, `report`, `plot`) goes through this check, so a
    table is refused alike everywhere. `places` name each row in errors ("FILE, line N").

    Raises:
      ValueError: naming the row's place, for a non-finite or out-of-range cell, a second row
        of one (figure, line, seed, epoch) (a duplicated or pasted row), a figure whose rows
        come from two tasks (rows pasted from another figure), or a line whose seeds do not
        all hold the epochs 0..K-1 (a missing row).
    """
    rows = [dict(r) for r in rows]
    places = list(places) if places is not None else [f"the results table, row {i + 1}" for i in range(len(rows))]
    first: dict[tuple, int] = {}
    tasks: dict[object, int] = {}
    runs: dict[tuple, list[int]] = {}
    for i, row in enumerate(rows):
        _check_cells(row, places[i])
        figure, line = row["figure"], line_of(row)
        key = (figure, line, row["seed"], row["epoch"])
        if key in first:
            raise ValueError(f"{places[i]}: a second row of figure {figure}, line {line}, seed {row['seed']:g}, epoch "
                             f"{row['epoch']:g} (the first is {places[first[key]]}): a duplicated or pasted row")
        first[key] = i
        task = tasks.setdefault(figure, i)
        if row.get("task", "") != rows[task].get("task", ""):
            raise ValueError(f"{places[i]}: a row of task {row.get('task')!r} in figure {figure}, whose rows are of task "
                             f"{rows[task].get('task')!r} ({places[task]}): a row pasted from another figure, or two "
                             "experiments of one figure name")
        runs.setdefault((figure, line, row["seed"]), []).append(i)
    counts: dict[tuple, tuple[int, int]] = {}
    for (figure, line, seed), members in runs.items():
        epochs = sorted(rows[i]["epoch"] for i in members)
        if epochs != list(range(len(epochs))):
            raise ValueError(f"{places[members[-1]]}: figure {figure}, line {line}, seed {seed:g} holds the epochs "
                             f"{[int(e) for e in epochs]}, not 0..{len(epochs) - 1}: a row is missing")
        other = counts.setdefault((figure, line), (len(epochs), members[-1]))
        if other[0] != len(epochs):
            raise ValueError(f"{places[members[-1]]}: figure {figure}, line {line}: seed {seed:g} has {len(epochs)} epochs, "
                             f"another seed {other[0]} ({places[other[1]]}): a row is missing, so means would mix epochs")
    return rows


def placed_rows(path: str | Path, required: Sequence[str] = REQUIRED, **columns: object) -> tuple[list[dict], list[str]]:
    """A table's rows with `columns` added to each (e.g. the figure of a run's own table), and
    their places ("FILE, line N") for `check_results`."""
    rows = [{**columns, **row} for row in read_csv(path, required)]
    return rows, [f"{path}, line {n}" for n in range(2, len(rows) + 2)]


def read_results(path: str | Path) -> list[dict]:
    """Rows of a results table, numbers as floats, checked by `check_results` (a damaged
    table is an error naming the file and line)."""
    return check_results(*placed_rows(path))

"""An output folder's results, without torch: the tidy table `reproduce` writes (merged under
the folder's lock), read back by `report` and `plot`, and the log of the invocations that
wrote it. `dropdagger.experiments` runs the folder's runs; this module only reads and writes
its tables, so a report imports neither torch nor MuJoCo."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from dropdagger.loop.identity import identity_columns
from dropdagger.util import checks
from dropdagger.util.files import atomic_write, read_json
from dropdagger.loop.runs import folder_lock, in_progress, prepare_folder
from dropdagger.util.tables import REQUIRED, RESULT_COLUMNS, check_results, line_of, placed_rows, read_results, write_csv

if TYPE_CHECKING:  # the entries' module builds runs (torch); reading tables needs none
    from dropdagger.presets import RunEntry

read_table = read_results


def output_rows(out: str | Path) -> list[dict]:
    """The results in `out` read back (`tidy_rows` makes them), written to nothing:
    DIR/results.csv as `reproduce` wrote it, or in a folder of `dropdagger run` outputs, the rows
    gathered from their per-run tables (one line per run setting and configuration, `figure`
    the task).

    Raises:
      ValueError: where `out` holds neither, or a table is damaged.
    """
    out = Path(out)
    table = out / "results.csv"
    if (out / "reproduce.json").exists():
        if not table.exists():
            raise ValueError(f"{out}/reproduce.json exists but {table} does not: rerun the `dropdagger reproduce` "
                             f"command that wrote {out} (finished runs are read, not recomputed)")
        rows = read_table(table)
        if not rows:
            raise ValueError(f"{table} holds no results (only a header)")
        return rows
    if (out / "checkpoint.pt").exists() and table.exists():  # one run's folder
        identity = _identity(out)
        return check_results(*_final_rows(table, identity, figure=str(identity.get("task", "run")).replace("/", "-")))
    rows, places = [], []
    for path in sorted(out.glob("runs/*/*/seed*/results.csv")):
        setting_dir = path.parent.parent
        more, where = _final_rows(path, _identity(path.parent), figure=setting_dir.parent.name, setting=setting_dir.name)
        rows, places = rows + more, places + where
    rows = check_results(rows, places)
    if not rows and table.exists():  # a results table on its own
        rows = read_table(table)
    if not rows:
        raise ValueError(f"{out} holds no results: neither {table} nor runs/; run `dropdagger reproduce ... --out "
                         f"{out}` or `dropdagger run ... --out {out}` first")
    return rows


def _identity(run: Path) -> dict:
    """A run folder's identity as its config.json records it ({} where it has none)."""
    config = run / "config.json"
    identity = read_json(config, "rerun the run that wrote it") if config.exists() else {}
    return identity if isinstance(identity, dict) else {}


def _final_rows(table: Path, identity: Mapping, **columns: object) -> tuple[list[dict], list[str]]:
    """A run's own table's rows (with `columns`) and places, where the run is finished: no
    process is writing it and it holds every epoch its identity names.

    Raises:
      ValueError: for the table of a run in progress, or of one whose process stopped early.
    """
    if in_progress(table.parent):
        raise ValueError(f"{table.parent} is a run in progress (another process holds its lock): its table holds "
                         "only the epochs finished so far, not final results; wait for the run to finish")
    rows, places = placed_rows(table, REQUIRED[1:], **columns)
    epochs = identity.get("config", {}).get("epochs") if isinstance(identity.get("config"), dict) else None
    if checks.is_integer(epochs) and len(rows) < epochs:
        raise ValueError(f"{table.parent} is unfinished: {len(rows)} of its {epochs} DAgger epochs are done (the "
                         "process running it stopped); rerun the command that started it to resume from its last "
                         "checkpoint")
    return rows, places


def write_table(rows: Sequence[dict], out: Path, merge: bool = True) -> Path:
    """Writes DIR/results.csv (and results.parquet when pandas and pyarrow are installed);
    with `merge`, rows of other figures already in the table are kept."""
    out = prepare_folder(Path(out))
    path = out / "results.csv"
    with folder_lock(out, wait=True):  # two reproductions finishing together both keep their rows
        if merge and path.exists():
            runs = {_run_of(r) for r in rows}
            rows = [r for r in read_table(path) if _run_of(r) not in runs] + list(rows)
        check_results(rows, [f"{path} as merged, row {i + 1}" for i in range(len(rows))])  # never write what readers refuse
        write_csv(path, rows, RESULT_COLUMNS)
        try:
            import pandas as pd

            table = pd.read_csv(path, dtype={"tau": str, "p": str, "dropout": str}, keep_default_na=False)
            table.to_parquet(out / "results.parquet")
        except ImportError:
            pass
    return path


def _run_of(row: Mapping) -> tuple:
    """The run a table row belongs to: its figure, line and seed."""
    return row["figure"], line_of(row), int(row["seed"])


def _invocations(out: Path) -> list:
    """The invocations DIR/reproduce.json records; none where it is missing or damaged (it is a
    record, so nothing computed depends on it)."""
    log = out / "reproduce.json"
    try:
        history = read_json(log, "").get("invocations", []) if log.exists() else []
    except (ValueError, AttributeError):
        return []
    return [i for i in history if isinstance(i, Mapping)] if isinstance(history, list) else []


def quick_figures(out: str | Path) -> set[str]:
    """The figures of DIR that only `--quick` invocations wrote (their figures say so)."""
    sizes: dict[str, set] = {}
    for invocation in _invocations(Path(out)):
        for figure in invocation.get("figures") or ():
            sizes.setdefault(str(figure), set()).add(bool(invocation.get("quick")))
    return {figure for figure, quick in sizes.items() if quick == {True}}


def log_invocation(out: Path, invocation: Mapping) -> None:
    """Appends `invocation` to DIR/reproduce.json (under the folder's lock: none is lost)."""
    with folder_lock(out, wait=True):
        history = _invocations(out)  # a damaged log is started afresh
        atomic_write(out / "reproduce.json",
                     (json.dumps({"invocations": [*history, dict(invocation)]}, indent=2) + "\n").encode())


def tidy_rows(entries: Sequence[RunEntry], results: Mapping[Path, list[dict]]) -> list[dict]:
    """The tidy table's rows of finished runs (`execute`'s results): one per (figure, rule
    setting, seed, epoch). `output_rows` reads them back from a folder."""
    rows = []
    for e in entries:
        ident = identity_columns(e.rule, e.rule_params, e.settings.novice, e.seed)
        for record in results[e.directory(Path("."))]:
            rows.append({"figure": e.figure, **ident, **{k: v for k, v in record.items() if k != "unit_seconds"},
                         "setting": e.key(), "task": e.task})
    return rows

"""The results table of a sweep: one row per run, ``sweep.parquet`` (and ``sweep.csv``).

Rows are dicts (:func:`table_row`: the run's id, index and values, then its outcome);
:func:`table_frame` orders them into a pandas DataFrame, :func:`write_table` replaces the
files atomically (:func:`lic.results.write_atomic`), :func:`read_table` reads them back and
:func:`resumable_rows` picks the rows of an earlier sweep that a resumed one keeps.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..results.atomic import write_atomic
from .keys import SweepSpecError
from .plan import PlannedRun

TABLE_PARQUET = "sweep.parquet"

TABLE_CSV = "sweep.csv"


def cell(value):
    """A table cell: numbers, bools and strings as they are, anything else as JSON text."""
    if isinstance(value, (bool, str)) or value is None:
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return value.item() if hasattr(value, "item") else value
    if isinstance(value, np.ndarray):
        value = value.tolist()
    try:
        return json.dumps(value)
    except TypeError:
        return str(value)


def table_row(run: PlannedRun, result: dict) -> dict:
    row = {"run_id": run.run_id, "index": run.index}
    row.update({key: cell(value) for key, value in run.values.items()})
    row.update({k: v for k, v in result.items() if k not in ("run_id", "index")})
    row["overrides"] = json.dumps(run.values, sort_keys=True)
    return row


def table_frame(rows: list, parameters=()):
    """The results table as a pandas DataFrame, rows in plan order."""
    import pandas as pd
    first = ["run_id", "index", "status", "error", "diverged", *parameters]
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=first)
    df = df.sort_values("index", kind="stable").reset_index(drop=True)
    ordered = [c for c in first if c in df.columns]
    return df[ordered + [c for c in df.columns if c not in ordered]]


def write_table(out_dir, rows: list, parameters=(), csv: bool = True) -> Path:
    """Write ``sweep.parquet`` (and ``sweep.csv``) atomically: temporary file, fsync, rename."""
    out_dir = Path(out_dir)
    df = table_frame(rows, parameters)
    target = out_dir / TABLE_PARQUET
    write_atomic(target, lambda tmp: df.to_parquet(tmp, index=False, engine="pyarrow"), ".parquet")
    if csv:
        write_atomic(out_dir / TABLE_CSV, lambda tmp: df.to_csv(tmp, index=False), ".csv")
    return target


def read_table(out_dir):
    """The results table of a sweep folder (pandas DataFrame), or ``None`` if there is none."""
    path = Path(out_dir) / TABLE_PARQUET
    if not path.exists():
        return None
    import pandas as pd
    return pd.read_parquet(path)


def resumable_rows(out_dir: Path, plan) -> dict:
    """Rows of an earlier sweep into ``out_dir`` for the runs of ``plan``."""
    try:
        table = read_table(out_dir)
    except Exception as exc:  # noqa: BLE001 - never overwrite a table we cannot read
        raise SweepSpecError(f"cannot read the results table in {str(out_dir)!r} ({exc}); "
                             "move it away or choose another --out") from None
    if table is None or "run_id" not in table:
        return {}
    by_id = {r.run_id: r for r in plan}
    rows = {}
    for record in table.to_dict("records"):
        run = by_id.get(record["run_id"])
        if run is not None:  # same id, same scenario: its values as this spec names them
            record.update({key: cell(value) for key, value in run.values.items()})
            record.update(index=run.index, overrides=json.dumps(run.values, sort_keys=True))
            rows[run.run_id] = record
    return rows

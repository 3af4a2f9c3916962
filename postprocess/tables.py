"""Reading the CSV results of a case into columns of floats (empty cells → NaN)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from solver.output import complete_lines

#: columns that hold text even when every cell is empty (a run without snaps has an empty
#: ``event`` column, which must not read as NaN: NaN is truthy, every state a snap)
TEXT_COLUMNS = ("state", "event")


def cell_float(value) -> float:
    """One cell of a row (sweep.csv, a summary's value) as a float: NaN when it is empty,
    None or not a number."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV file: numeric columns as float arrays (NaN for empty cells),
    the others (TEXT_COLUMNS and any non-numeric one) as arrays of strings. A torn last
    line is dropped."""
    rows = list(csv.reader(complete_lines(Path(path).read_text(encoding="utf-8")).splitlines()))
    if not rows:
        return {}
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        col = [r[j] for r in body]
        if name in TEXT_COLUMNS:
            out[name] = np.array(col, dtype=object)
            continue
        try:
            out[name] = np.array([float(v) if v != "" else np.nan for v in col], dtype=float)
        except ValueError:
            out[name] = np.array(col, dtype=object)
    return out


def read_optional(path: str | Path) -> dict[str, np.ndarray] | None:
    path = Path(path)
    return read_table(path) if path.exists() else None


#: the tables a run leaves in results/, by model
CASE_TABLES = {"fe": "history.csv", "rod": "rod.csv", "biphasic": "biphasic.csv"}


def case_tables(results: str | Path) -> dict[str, dict[str, np.ndarray] | None]:
    """{'fe', 'rod', 'biphasic'}: the tables of a results folder (CASE_TABLES), each
    None when its file is absent or has no rows."""
    tables = {k: read_optional(Path(results) / f) for k, f in CASE_TABLES.items()}
    return {k: (v if v and len(v.get("n", [])) else None) for k, v in tables.items()}

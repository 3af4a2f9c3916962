"""What a case directory holds after a run, read back as arrays: :class:`Result`.

Nothing is computed here: every value is read from the files the stages wrote
(docs/outputs.md gives their columns, units and signs), so a part-finished directory
gives a part-filled Result.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from casemodel.case import Case, CaseError, load_case
from casemodel.layout import CaseDir

__all__ = ["Result", "open_results", "read_result_table"]


@dataclass(frozen=True, repr=False)
class Result:
    """The results of one case directory.

    Attributes
    ----------
    directory : pathlib.Path
        The case directory.
    case : casemodel.Case
        Its case (case.toml).
    history : dict of str to numpy.ndarray, or None
        Every column of results/history.csv, one entry per stable FE state: ``n``
        (turns), ``z`` (mm), ``torque`` (N·mm), ``tension`` (N), ``energy`` (N·mm),
        ``alpha``, ``perversions``, ``event``... Numeric columns are float arrays (NaN
        for empty cells), ``event`` and ``event_kind`` arrays of strings. None before
        the solve.
    events : list of dict
        The rows of ``history`` with an event (an injection or absorption), each as
        {column: value}, in order.
    summary : dict or None
        results/summary.json (the models' events, plateau and energy balance), None
        before the post stage.
    rod, biphasic : dict of str to numpy.ndarray, or None
        The Kirchhoff models' tables, results/rod.csv and results/biphasic.csv, None
        before the kirchhoff stage.
    solve : dict or None
        results/solve.json: the solve's statistics (steps, Newton iterations, wall
        time, ``completed``) and its sessions.
    solution_pvd : pathlib.Path or None
        results/solution.pvd, the ParaView collection of the FE states; None when absent.
    """

    directory: Path
    case: Case
    history: dict[str, np.ndarray] | None = None
    events: list[dict] = field(default_factory=list)
    summary: dict | None = None
    rod: dict[str, np.ndarray] | None = None
    biphasic: dict[str, np.ndarray] | None = None
    solve: dict | None = None
    solution_pvd: Path | None = None

    def __repr__(self) -> str:
        parts = [f"{len(self.history['n'])} FE states, {len(self.events)} events"
                 if self.history is not None else "no FE history"]
        parts += [name for name in ("rod", "biphasic", "summary")
                  if getattr(self, name) is not None]
        return f"Result('{self.directory}': {', '.join(parts)})"


def open_results(directory: str | Path) -> Result:
    """Read the results of a finished or part-finished case directory (no solve).

    Parameters
    ----------
    directory : str or pathlib.Path
        A case directory: case.toml and what the stages wrote next to it.

    Returns
    -------
    Result
        The tables and summaries found; each one missing is None.

    Raises
    ------
    CaseError
        ``directory`` does not exist or holds no valid case.toml, or one of its result
        files cannot be read (the message names it).
    """
    cdir = CaseDir(Path(directory))
    if not cdir.root.is_dir():
        raise CaseError(f"case directory '{cdir.root}' does not exist")
    case = load_case(cdir.root)
    res = cdir.results
    history = _read(cdir.history, _table)
    pvd = res / "solution.pvd"
    return Result(
        directory=cdir.root,
        case=case,
        history=history,
        events=event_rows(history),
        summary=_read(res / "summary.json", _json),
        rod=_read(res / "rod.csv", _table),
        biphasic=_read(res / "biphasic.csv", _table),
        solve=_read(res / "solve.json", _json),
        solution_pvd=pvd if pvd.exists() else None,
    )


def event_rows(history: dict[str, np.ndarray] | None) -> list[dict]:
    """The rows of a history table whose ``event`` cell is not empty, as dicts of plain
    Python values (float or str)."""
    if not history or "event" not in history:
        return []
    rows = np.flatnonzero(np.asarray(history["event"], dtype=str) != "")
    return [{k: _plain(v[i]) for k, v in history.items()} for i in rows]


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def _table(path: Path) -> dict[str, np.ndarray]:
    from postprocess.tables import read_table

    return read_table(path)


def _json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _read(path: Path, reader):
    """``reader(path)``, None when there is no such file; CaseError naming a file that
    cannot be read."""
    if not path.exists():
        return None
    from helixfem.damaged import unreadable

    try:
        return reader(path)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CaseError(f"'{path}' cannot be read ({unreadable(exc)}): restore it, or run "
                        "the stage that writes it again") from None


def read_result_table(path: str | Path) -> dict[str, np.ndarray] | None:
    """A CSV table a stage or a sweep wrote, as columns (postprocess.tables.read_table);
    None when there is no such file; CaseError naming a file that cannot be read."""
    return _read(Path(path), _table)

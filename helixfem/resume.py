"""What ``--resume`` reads before it continues a solve, checked: the checkpoint (or the
previous one), the case it was made from, the history, the frame list and a snap's
saved descent.

Each file that cannot be read, or does not fit the checkpoint, stops the resume with a
CaseError (exit status 2) naming the file and what to do; nothing is changed on disk
before all of them have been read. When the newest checkpoint cannot be read, or holds
a state that the history does not reach, the previous one (solver.output keeps it) is
used, and the resume says so.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from casemodel.case import Case, CaseError
from casemodel.case_diff import KeyChange
from casemodel.layout import CaseDir
from helixfem.damaged import NPZ_ERRORS, check_pvd, unreadable
from helixfem.provenance import read_run_json, stage_case
from helixfem.same_case import check_resume_case
from solver.output import (
    atomic_write_bytes,
    complete_lines,
    history_header_known,
    previous_checkpoint,
    read_checkpoint,
)

__all__ = ["ResumeFrom", "check_resume", "read_descent"]

Say = Callable[[str], None]

#: what a checkpoint must hold (solver.records.record_to_arrays)
CHECKPOINT_KEYS = ("x", "step", "n", "z", "history_rows", "frames", "x_previous", "event",
                   "event_info")
DESCENT_KEYS = ("x", "step", "n", "z")


@dataclass
class ResumeFrom:
    """The checkpoint a resume starts from: its arrays ``ck``, the file ``path`` they
    came from, and the run-only ``changes`` of the case since (the session records
    them)."""

    ck: dict
    path: Path
    changes: list[KeyChange]


def _read(path: Path) -> dict:
    ck = read_checkpoint(path)
    missing = [k for k in CHECKPOINT_KEYS if k not in ck]
    if missing:
        raise KeyError(f"no {', '.join(missing)}")
    return ck


def _history_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """The header and the complete rows of history.csv; CaseError if it cannot be read."""
    try:
        text = complete_lines(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"'{path}' cannot be read ({unreadable(exc)}): restore it, or start "
                        "again with --overwrite") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not history_header_known(tuple(rows[0])):
        raise CaseError(f"'{path}' has no history header (damaged or not a helixfem "
                        "history): restore it, or start again with --overwrite")
    return rows[0], rows[1:]


def _fits(ck: dict, header: list[str], rows: list[list[str]]) -> str:
    """'' when the history reaches the checkpoint's state row for row, else why not."""
    need = int(ck["history_rows"])
    good = 0
    for row in rows[:need]:  # the rows before the checkpoint's: complete, step by step
        if len(row) != len(header):
            break
        good += 1
    if good < need:
        return (f"it holds {good} whole rows, the checkpoint (step {int(ck['step'])}) "
                f"needs {need}")
    last = dict(zip(header, rows[need - 1], strict=True)) if need else {}
    if need and _int(last.get("step")) != int(ck["step"]):
        return (f"its row {need} is step {last.get('step')!r}, the checkpoint's state is step "
                f"{int(ck['step'])}")
    return ""


def _int(cell):
    try:
        return int(float(cell))
    except (TypeError, ValueError):
        return None


def check_resume(cdir: CaseDir, case: Case, say: Say, dry: bool = False) -> ResumeFrom:
    """Read and check everything a resume of ``cdir`` needs, before anything is written
    (``dry``: nothing written and nothing said, a check made ahead of the stages).

    Returns
    -------
    ResumeFrom
        The checkpoint to start from (checkpoint.npz, or checkpoint.previous.npz when
        the newest cannot be read or the history does not reach it; the resume says
        which and restores checkpoint.npz from it) and the run-only changes of the
        case since the run started.

    Raises
    ------
    CaseError
        No checkpoint; no readable checkpoint that the history reaches; a physics key
        changed since the run started; history.csv, solution.pvd or descent.npz that
        cannot be read. The message names the file and what to do.
    """
    newest = cdir.checkpoint
    if not newest.exists():
        raise CaseError(f"'{cdir.results}' has no checkpoint.npz to resume from: "
                        "run with --overwrite to start again")
    if not cdir.history.exists():
        raise CaseError(f"'{cdir.history}' is missing: the checkpoint's states are not "
                        "all there; restore it, or start again with --overwrite")
    header, rows = _history_rows(cdir.history)
    problems = []
    chosen = None
    for path in (newest, previous_checkpoint(newest)):
        if not path.exists():
            continue
        try:
            ck = _read(path)
        except NPZ_ERRORS as exc:
            problems.append(f"'{path}' cannot be read ({unreadable(exc)})")
            continue
        why = _fits(ck, header, rows)
        if why:
            problems.append(f"'{cdir.history}' does not reach '{path}': {why}")
            continue
        chosen = (path, ck)
        break
    if chosen is None:
        raise CaseError(f"cannot resume: {'; '.join(problems)}: restore them, or start "
                        "again with --overwrite")
    path, ck = chosen
    recorded, source = _recorded_case(ck, path, cdir)
    changes = check_resume_case(recorded, source, case, cdir)
    check_pvd(cdir.results / "solution.pvd", "restore it, or remove it to resume (the frames "
              "so far stay on disk, unlisted; the new ones are listed)")
    read_descent(cdir.results / "descent.npz")
    if dry:
        return ResumeFrom(ck, path, changes)
    if path != newest:
        say(f"solve: {problems[0]}; resuming from the previous checkpoint '{path}' (step "
            f"{int(ck['step'])}), copied to '{newest}'")
        atomic_write_bytes(newest, path.read_bytes())
    if recorded is None:
        say(f"solve: no record of the case '{cdir.results}' was made from (a run of an "
            "older version): resuming without comparing it with case.toml")
    return ResumeFrom(ck, path, changes)


def _recorded_case(ck: dict, path: Path, cdir: CaseDir) -> tuple[dict | None, Path]:
    """The case the checkpoint's run started from: its own record, else (a checkpoint
    of an older version) run.json's record of the solve."""
    if "case" in ck:
        try:
            return json.loads(str(ck["case"])), path
        except ValueError:
            raise CaseError(f"'{path}': its record of the case cannot be read: restore "
                            "it, or start again with --overwrite") from None
    return stage_case(read_run_json(cdir.run_json), "solve"), cdir.run_json


def read_descent(path: Path) -> dict | None:
    """A snap's saved descent (helixfem.descent_file), None when there is none.

    Raises
    ------
    CaseError
        The file cannot be read or lacks its arrays: the message says to remove it (the
        descent then starts again from the snap's start).
    """
    if not path.exists():
        return None
    try:
        d = read_checkpoint(path)
        missing = [k for k in DESCENT_KEYS if k not in d]
        if missing:
            raise KeyError(f"no {', '.join(missing)}")
    except NPZ_ERRORS as exc:
        raise CaseError(f"'{path}' (the saved progress of a snap's descent) cannot be read "
                        f"({unreadable(exc)}): remove it to resume, the descent then starts "
                        "again from the snap's start") from None
    return d

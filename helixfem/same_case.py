"""Results are continued or combined only with the case they were made from.

A solve resumes, and kirchhoff and post work next to existing results, only when
case.toml has the same value as the results' case for every physics key (one that
changes the equilibria: casemodel.case.resume_rows); otherwise the stage stops with a
CaseError naming each changed key with its old and new value. Keys that only change how
the run proceeds may differ: a resume records them in its session (solve.json).
"""

from __future__ import annotations

from pathlib import Path

from casemodel.case import Case, CaseError
from casemodel.case_diff import KeyChange, case_changes, format_changes
from casemodel.layout import CaseDir
from helixfem.provenance import read_run_json, stage_case

__all__ = ["check_resume_case", "check_results_case", "results_of"]


def check_resume_case(recorded: dict | None, source: Path, case: Case,
                      cdir: CaseDir) -> list[KeyChange]:
    """The run-only changes from the ``recorded`` case of a run (read from ``source``)
    to ``case``; a physics change raises CaseError. None: no record (a run of an older
    version), nothing to compare."""
    if recorded is None:
        return []
    changes = case_changes(recorded, case)
    physics = [c for c in changes if c.physics]
    if physics:
        raise CaseError(
            f"'{cdir.case_file}' differs from the case this run started from ({source}) in "
            f"keys that change the equilibria: {format_changes(physics)}; restore them to "
            "resume, or start again with --overwrite")
    return changes


def results_of(cdir: CaseDir) -> dict[str, list[Path]]:
    """The results a case directory holds, by the stage that made them: 'solve'
    (history.csv, the checkpoint) and 'kirchhoff' (rod.csv, biphasic.csv)."""
    files = {"solve": [cdir.history, cdir.checkpoint],
             "kirchhoff": [cdir.results / "rod.csv", cdir.results / "biphasic.csv"]}
    return {stage: found for stage, paths in files.items()
            if (found := [p for p in paths if p.exists()])}


_REDO = {"solve": "solve again with `helixfem solve CASE --overwrite`",
         "kirchhoff": "recompute them with `helixfem kirchhoff CASE --overwrite`"}


def check_results_case(cdir: CaseDir, case: Case, stages=("solve", "kirchhoff")) -> None:
    """Raise CaseError when results of ``stages`` in ``cdir`` were made from a case
    whose physics keys differ from ``case`` (their record in run.json); results without
    a record (older versions, a removed run.json) are taken as they are."""
    present = {s: p for s, p in results_of(cdir).items() if s in stages}
    if not present:
        return
    data = read_run_json(cdir.run_json)
    for stage, paths in present.items():
        recorded = stage_case(data, stage)
        physics = [c for c in case_changes(recorded, case) if c.physics] if recorded else []
        if physics:
            raise CaseError(
                f"'{paths[0]}' was computed from another case.toml ({format_changes(physics)}"
                f"): restore those values in '{cdir.case_file}', or "
                f"{_REDO[stage].replace('CASE', str(cdir.root))}")

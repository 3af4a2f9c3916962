"""The checks made on a case directory before a stage runs (its layout:
casemodel.layout.CaseDir, docs/outputs.md)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from casemodel.case import Case, CaseError, load_case
from casemodel.layout import CaseDir


def open_case(path: str | Path) -> tuple[CaseDir, Case]:
    """Check that ``path`` is a writable case directory and load its validated case."""
    root = Path(path)
    if not root.exists():
        raise CaseError(f"case directory '{root}' does not exist (create it with a case.toml)")
    if not root.is_dir():
        raise CaseError(f"'{root}' is not a directory: a case is a directory holding case.toml")
    case = load_case(root)
    if not os.access(root, os.W_OK | os.X_OK):
        raise CaseError(f"case directory '{root}' is not writable: results could not be saved")
    return CaseDir(root), case


def ensure_dir(path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CaseError(f"cannot create '{path}': {exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise CaseError(f"'{path}' is not writable")
    return path


def prepare_results(cdir: CaseDir, files: list[str], resume: bool, overwrite: bool) -> bool:
    """Decide what to do with existing results named ``files`` (in results/).

    Returns True when the run continues existing results (resume), False for a fresh
    run. Existing results are never silently replaced: without ``resume`` or
    ``overwrite`` an existing result is an error.
    """
    if resume and overwrite:
        raise CaseError("--resume and --overwrite exclude each other: choose one")
    present = [f for f in files if (cdir.results / f).exists()]
    if resume:
        ensure_dir(cdir.results)
        return bool(present)
    if present and not overwrite:
        raise CaseError(
            f"'{cdir.results}' already holds {', '.join(present)}: "
            "pass --resume to continue that run or --overwrite to replace it"
        )
    if present and overwrite:
        for f in present:
            p = cdir.results / f
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()
    ensure_dir(cdir.results)
    return False

"""Files of a case directory that cannot be read, found before a stage uses them: one
CaseError (exit status 2) naming the file and what to do, never a traceback from deep
inside a reader.

The files are written whole (solver.output), so a damaged one was damaged from outside:
a copy cut short, a disk error, an edit. These checks are cheap (a parse of the small
files, the last bytes of each frame); the stages read the data afterwards.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from casemodel.case import CaseError
from casemodel.layout import CaseDir

__all__ = ["NPZ_ERRORS", "check_frames", "check_pvd", "check_results_readable",
           "check_table", "unreadable"]

#: what reading a damaged npz raises (numpy goes through zipfile, then its own parser)
NPZ_ERRORS = (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile)

# the end of a whole VTU frame (VTK's XML writer)
_VTU_END = b"</VTKFile>"


def unreadable(exc: BaseException) -> str:
    """The reason a file cannot be read, short: 'BadZipFile: File is not a zip file'."""
    text = getattr(exc, "strerror", None) or str(exc) or "unreadable"
    return f"{type(exc).__name__}: {text}".splitlines()[0][:200]


def check_table(path: Path, redo: str) -> None:
    """A CSV table of results/ (history.csv, rod.csv...): UTF-8 text with a header."""
    if not path.exists():
        return
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline()
            fh.read()  # the whole file decodes
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"'{path}' cannot be read ({unreadable(exc)}): restore it, or "
                        f"{redo}") from None
    if "," not in header:
        raise CaseError(f"'{path}' has no header line (damaged): restore it, or {redo}")


def check_pvd(pvd: Path, what_to_do: str) -> list[tuple[float, str]]:
    """The frames solution.pvd lists ([] when it is absent)."""
    import xml.etree.ElementTree as ET

    from solver.output import read_pvd

    if not pvd.exists():
        return []
    try:
        return read_pvd(pvd)
    except (OSError, ET.ParseError, TypeError, ValueError) as exc:
        raise CaseError(f"'{pvd}' cannot be read ({unreadable(exc)}): {what_to_do}") from None


def check_frames(results: Path, frames: list[tuple[float, str]]) -> None:
    """Each listed VTU frame that exists ends as a whole VTU file does."""
    for _, name in frames:
        path = results / name
        if not path.exists():
            continue
        try:
            with open(path, "rb") as fh:
                fh.seek(max(path.stat().st_size - 64, 0))
                whole = _VTU_END in fh.read()
        except OSError as exc:
            raise CaseError(f"'{path}' cannot be read ({unreadable(exc)}): restore it, or "
                            "solve again with --overwrite") from None
        if not whole:
            raise CaseError(f"'{path}' is cut short (no end of the VTU file): restore it, "
                            "or remove it (post then leaves that state out)")


def check_results_readable(cdir: CaseDir) -> None:
    """What the post stage reads: the tables, solution.pvd and the frames it lists."""
    redo = {"history.csv": "solve again with --overwrite",
            "rod.csv": "run `helixfem kirchhoff CASE --overwrite`",
            "biphasic.csv": "run `helixfem kirchhoff CASE --overwrite`"}
    for name, what in redo.items():
        check_table(cdir.results / name, what.replace("CASE", str(cdir.root)))
    pvd = cdir.results / "solution.pvd"
    frames = check_pvd(pvd, "restore it, or remove it (post then draws no frame)")
    check_frames(cdir.results, frames)

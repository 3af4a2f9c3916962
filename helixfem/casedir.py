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


class WriteError(OSError):
    """A case directory could not be written (a full disk, an I/O error): the message
    names the file and what is saved; the files are as they were before that write
    (solver.output), so the stage can be run again (a solve resumed) once it is fixed.
    ``str()`` is the message alone; ``errno`` and ``filename`` are those of the failure."""

    def __str__(self) -> str:
        return str(self.strerror)


def write_error(exc: OSError, what_is_saved: str) -> WriteError:
    """One line from a failed write ``exc`` (its ``filename``): what failed, which file,
    ``what_is_saved`` (and what to do)."""
    where = f": '{exc.filename}'" if exc.filename else ""
    err = WriteError(exc.errno, f"{exc.strerror or exc}{where}; {what_is_saved}")
    err.filename = exc.filename
    return err


def remove_temporary_files(cdir: CaseDir) -> list[Path]:
    """Remove the temporary files of interrupted atomic writes (``.NAME.tmpPID``,
    solver.output; ``.mesh.tmpPID/``, :func:`write_mesh_files`) in the case directory
    and its results/ and mesh/: with the case's lock held, no write of another process
    is under way. Returns what was removed."""
    removed = []
    for folder in (cdir.root, cdir.results, cdir.mesh):
        for p in folder.glob(".*.tmp*") if folder.is_dir() else ():
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def write_mesh_files(rod_mesh, mesh_dir: Path, case: Case) -> None:
    """mesh.io.write_mesh into ``mesh_dir`` through a temporary folder beside it, each
    file then moved in (helix.json, the checksums, last): a write that fails leaves the
    mesh that was there, and no temporary folder. gmsh does not report a full disk (it
    leaves the .msh cut short), so the .msh must end with a section's end."""
    from mesh.io import write_mesh

    tmp = mesh_dir.parent / f".{mesh_dir.name}.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        written = write_mesh(rod_mesh, tmp, case.geometry, case.mesh)
        _check_msh_whole(written["msh"], mesh_dir)
        ensure_dir(mesh_dir)
        for key in ("msh", "vtu", "json"):
            os.replace(written[key], mesh_dir / written[key].name)
    except OSError as exc:
        if exc.filename is None or str(tmp) in str(exc.filename):
            exc.filename = str(mesh_dir)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _check_msh_whole(msh: Path, mesh_dir: Path) -> None:
    import errno

    with open(msh, "rb") as fh:
        fh.seek(max(msh.stat().st_size - 64, 0))
        tail = fh.read().rstrip().rsplit(b"\n", 1)[-1]
    if not tail.startswith(b"$End"):
        full = os.statvfs(msh.parent).f_bavail == 0
        raise OSError(errno.ENOSPC if full else errno.EIO,
                      os.strerror(errno.ENOSPC) if full else "the mesh file was cut short",
                      str(mesh_dir / msh.name))


def mesh_problem(mesh_dir: Path, case: Case) -> str:
    """'' when ``mesh_dir`` holds the mesh of ``case`` unchanged since it was written
    (mesh.io.mesh_matches), else why not: built from other [geometry] or [mesh] keys,
    or damaged (a file that differs from its checksum in helix.json, or a helix.json
    that cannot be read)."""
    import dataclasses
    import json

    from mesh.io import JSON_NAME, mesh_matches

    if mesh_matches(mesh_dir, case.geometry, case.mesh):
        return ""
    try:
        record = json.loads((mesh_dir / JSON_NAME).read_text(encoding="utf-8"))
        built_for = (record["geometry"], record["mesh"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return (f"'{mesh_dir}' is damaged ('{mesh_dir / JSON_NAME}', the record of what it "
                "was built from, cannot be read)")
    if built_for != (dataclasses.asdict(case.geometry), dataclasses.asdict(case.mesh)):
        return f"'{mesh_dir}' was not built from this case.toml ([geometry] or [mesh] differ)"
    changed = [str(mesh_dir / name) for name, digest in dict(record.get("sha256", {})).items()
               if _sha256(mesh_dir / name) != digest]
    return (f"'{', '.join(changed) or mesh_dir}' is damaged (it differs from the checksum "
            f"that '{mesh_dir / JSON_NAME}' recorded when it was written)")


def _sha256(path: Path) -> str:
    import hashlib

    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return ""  # a file that cannot be read differs from any checksum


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

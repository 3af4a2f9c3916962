"""The public Python API: a case loaded, run stage by stage into a case directory, and
its results read back.

    import helixfem

    case = helixfem.load_case("cases/ci")
    result = helixfem.run(case, "out/ci")     # mesh, solve, kirchhoff, post
    result.history["torque"]                  # N·mm, one per stable FE state
    result = helixfem.open_results("out/ci")  # the same, read from the directory

The command line (helixfem.cli) is a thin layer on these functions. Their messages go
to the ``logging`` logger "helixfem" at INFO (the command line prints them); the
progress bar of the solve goes to stderr.

Each function holds the case directory's lock (helixfem.lock) while it writes there: a
second process on the same directory gets a LockError (a CaseError) naming the holder.
A write that fails (a full disk, an I/O error) raises helixfem.casedir.WriteError (an
OSError) naming the file; the files are as they were before it.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from contextlib import contextmanager
from pathlib import Path

from casemodel.case import Case, CaseError, case_hash, load_case
from casemodel.case_toml import case_toml_text
from casemodel.layout import CaseDir
from helixfem import stages as _stages
from helixfem.casedir import WriteError, ensure_dir
from helixfem.lock import LockError, case_lock
from helixfem.results import Result, open_results
from helixfem.sweep_results import SweepResult, open_sweep

__all__ = ["STAGES", "LockError", "SolveError", "WriteError", "kirchhoff", "mesh", "post",
           "run", "run_sweep", "solve"]

#: the stages of a run, in their order
STAGES = ("mesh", "solve", "kirchhoff", "post")

_log = logging.getLogger("helixfem")


class SolveError(RuntimeError):
    """The path follower had to stop before the end of the protocol (a step below
    [protocol] min_step); the converged states are kept in the case directory, and
    :func:`open_results` reads them.

    Attributes
    ----------
    directory : pathlib.Path
        The case directory.
    """

    def __init__(self, message: str, directory: Path):
        super().__init__(message)
        self.directory = directory


def mesh(case: Case | str | Path, directory: str | Path, *, overwrite: bool = False) -> Result:
    """Mesh the case's rod (gmsh): ``directory``/mesh/helix.msh and helix.vtu.

    Parameters
    ----------
    case : Case, str or pathlib.Path
        The case, or a case directory or case.toml to load it from (:func:`load_case`).
    directory : str or pathlib.Path
        The case directory: created when absent, and case.toml written there when it
        has none (an existing case.toml must hold the same case).
    overwrite : bool
        Replace a mesh that differs from the case although results were computed on it.

    Returns
    -------
    Result
        What the directory holds now (:func:`open_results`).

    Raises
    ------
    CaseError
        Bad input: the case, a directory that cannot be written, a case.toml there that
        holds another case, a mesh of another case with results on it; a LockError when
        another process works in the directory.
    WriteError
        A write failed (a full disk, an I/O error).
    """
    with _case_directory(case, directory, overwrite, "mesh") as (cdir, case):
        _stages.mesh_stage(cdir, case, overwrite=overwrite, say=_log.info)
    return open_results(cdir.root)


def solve(case: Case | str | Path, directory: str | Path, *, resume: bool = False,
          overwrite: bool = False, progress: bool = True) -> Result:
    """Follow the case's protocol with the 3D FE rod: ``directory``/results/history.csv
    (one row per stable state), solution.pvd (ParaView), solve.json. The mesh is read
    from ``directory``/mesh, or built there when absent.

    Parameters
    ----------
    case, directory
        The case and its case directory, as for :func:`mesh`.
    resume : bool
        Continue an interrupted solve from its checkpoint: the physics keys of the case
        must be those the run started from (casemodel.case.resume_rows); the run-only
        keys changed since are recorded in solve.json's session.
    overwrite : bool
        Replace existing results (without it, and without ``resume``, existing results
        are a CaseError).
    progress : bool
        Show a progress bar (tqdm) on stderr: the fraction of the path, rate, time
        left, and the state's n, z, M, T.

    Returns
    -------
    Result
        The directory's results, the new history among them.

    Raises
    ------
    CaseError
        Bad input (see :func:`mesh`); ``resume`` and ``overwrite`` together; a resume
        on other physics (the message names each changed key) or from a file of the
        run that cannot be read (the message names it and what to do).
    SolveError
        The follower had to stop; the converged states are kept.
    WriteError
        A write failed (a full disk, an I/O error): the message names the file and the
        last saved step, from which ``resume=True`` continues.
    KeyboardInterrupt
        Interrupted (Ctrl-C, SIGTERM): the converged states are kept and
        ``resume=True`` continues.
    """
    with _case_directory(case, directory, overwrite, "solve") as (cdir, case):
        code = _stages.solve_stage(cdir, case, resume=resume, overwrite=overwrite,
                                   say=_log.info, progress=progress)
    if code != 0:
        solve_info = open_results(cdir.root).solve or {}
        raise SolveError(f"the solve stopped: {solve_info.get('stopped', '')}; the converged "
                         f"states are kept in '{cdir.history}'", cdir.root)
    return open_results(cdir.root)


def kirchhoff(case: Case | str | Path, directory: str | Path, *,
              overwrite: bool = False) -> Result:
    """The Kirchhoff models along the case's protocol: the biphasic (infinite) rod and
    the clamped finite rod, ``directory``/results/biphasic.csv and rod.csv, with their
    plots.

    Parameters
    ----------
    case, directory
        The case and its case directory, as for :func:`mesh`.
    overwrite : bool
        Replace existing rod results (without it they are a CaseError).

    Returns
    -------
    Result
        The directory's results, ``rod`` and ``biphasic`` among them.

    Raises
    ------
    CaseError
        Bad input (see :func:`mesh`); FE results in the directory made from other
        physics (the message names each changed key).
    SolveError
        The Kirchhoff rod's path follower had to stop (its message names the state);
        what it wrote before is kept.
    """
    from solver.path import PathError

    with _case_directory(case, directory, overwrite, "kirchhoff") as (cdir, case):
        try:
            _stages.kirchhoff_stage(cdir, case, overwrite=overwrite, say=_log.info)
        except PathError as exc:
            # the rod's follower had to stop (e.g. a snap it cannot cross): said as the
            # solve says it, one message, not a traceback
            message = f"the Kirchhoff rod stopped: {exc}"
            _log.error(f"kirchhoff: {message}")
            raise SolveError(message, cdir.root) from exc
    return open_results(cdir.root)


def post(directory: str | Path) -> Result:
    """Plots, results/summary.json and report.html from whatever the other stages left
    in the case directory ``directory``.

    Returns
    -------
    Result
        The directory's results, ``summary`` among them.

    Raises
    ------
    CaseError
        Not a case directory; results made from other physics than case.toml's; a
        result file that cannot be read (the message names it and what to do).
    """
    from helixfem.casedir import open_case

    cdir, case = open_case(directory)
    with case_lock(cdir.root, "post"):
        _stages.post_stage(cdir, case, say=_log.info)
    return open_results(cdir.root)


def run(case: Case | str | Path, directory: str | Path, *, stages: Iterable[str] = STAGES,
        resume: bool = False, overwrite: bool = False, progress: bool = True) -> Result:
    """Run the stages of a case in order into a case directory: mesh, solve, kirchhoff,
    post.

    Parameters
    ----------
    case, directory
        The case and its case directory, as for :func:`mesh`: the directory is
        created when absent, and case.toml written there.
    stages : iterable of str
        Which of ``STAGES`` to run; they run in that order whatever the order given.
    resume : bool
        Continue an interrupted solve (the mesh is kept when it matches the case).
    overwrite : bool
        Replace existing results.
    progress : bool
        Show the solve's progress bar on stderr.

    Returns
    -------
    Result
        The directory's results.

    Raises
    ------
    CaseError
        Bad input.
    SolveError
        The follower had to stop: the stages after the solve are not run.
    ValueError
        A stage name not in ``STAGES``.
    """
    wanted = set(stages)
    unknown = wanted - set(STAGES)
    if unknown:
        raise ValueError(f"unknown stage(s) {', '.join(sorted(unknown))}: "
                         f"allowed {', '.join(STAGES)}")
    with _case_directory(case, directory, overwrite, "run") as (cdir, case):
        if resume and "solve" in wanted:
            _check_resume_first(cdir, case)
        if "mesh" in wanted:
            mesh(case, cdir.root, overwrite=overwrite or resume)
        if "solve" in wanted:
            solve(case, cdir.root, resume=resume, overwrite=overwrite, progress=progress)
        if "kirchhoff" in wanted:
            kirchhoff(case, cdir.root, overwrite=True)
        if "post" in wanted:
            post(cdir.root)
    return open_results(cdir.root)


def run_sweep(sweep_file: str | Path, *, workers: int = 2, scheduler: str | None = None,
              progress: bool = True) -> SweepResult:
    """Run a sweep file's variants, each in its own case directory, on a dask cluster
    (``helixfem sweep``): the finished variants are skipped, the interrupted ones resume.

    Parameters
    ----------
    sweep_file : str or pathlib.Path
        The sweep file: a base case, the keys to vary, the stages to run
        (docs/case-file.md).
    workers : int
        Worker processes of the LocalCluster started for the sweep.
    scheduler : str, optional
        The address of a running dask scheduler to use instead (``workers`` is then
        ignored).
    progress : bool
        Show the sweep's progress bar on stderr (the share done, the time left, each
        running variant's place on its path).

    Returns
    -------
    SweepResult
        sweep.csv's table and the variants' results. A variant that failed is a row
        with status 'failed' and its error, not an exception: the others still ran.

    Raises
    ------
    CaseError
        Bad input in the sweep file or ``workers``; its output folder in use by another
        sweep (LockError).
    KeyboardInterrupt
        Interrupted: the variants not finished are 'interrupted' (their solves resume
        when the sweep is run again) or 'not run' in sweep.csv.
    """
    from helixfem.sweep import run_sweep as _run

    _run(sweep_file, scheduler=scheduler, workers=workers, say=_log.info,
         progress=progress)
    return open_sweep(sweep_file)


def _check_resume_first(cdir: CaseDir, case: Case) -> None:
    """Before a resumed run re-meshes: the checks of the solve's resume (the physics
    among them), so that a refused resume leaves the run's mesh as it is."""
    from helixfem.resume import check_resume
    from helixfem.solve_stage import RESULT_FILES

    if any((cdir.results / f).exists() for f in RESULT_FILES):
        check_resume(cdir, case, say=_log.info, dry=True)


# ---------------------------------------------------------------------------- directory


@contextmanager
def _case_directory(case: Case | str | Path, directory: str | Path, replace: bool,
                    stage: str):
    """The case directory ``directory`` made ready for ``case``, with its lock held for
    ``stage`` in the ``with`` block: created when absent, with case.toml written when it
    has none. An existing case.toml stays as it is (its comments with it) when it holds
    the same case; one of another case is an error unless ``replace`` (overwrite), which
    writes the new one. Yields (CaseDir, Case)."""
    if not isinstance(case, Case):
        case = load_case(case)
    cdir = CaseDir(Path(directory))
    if cdir.root.exists() and not cdir.root.is_dir():
        raise CaseError(f"'{cdir.root}' is not a directory: a case is a directory holding "
                        "case.toml")
    ensure_dir(cdir.root)
    with case_lock(cdir.root, stage):
        yield _case_file(cdir, case, replace), case


def _case_file(cdir: CaseDir, case: Case, replace: bool) -> CaseDir:
    """``cdir`` once its case.toml holds ``case`` (see :func:`_case_directory`)."""
    if cdir.case_file.exists():
        try:
            same = case_hash(load_case(cdir.root)) == case_hash(case)
        except CaseError:
            if not replace:
                raise
            same = False
        if same:
            return cdir
        if not replace:
            raise CaseError(f"'{cdir.case_file}' holds another case: pass overwrite=True to "
                            "replace it (and the results computed from it), or choose "
                            "another directory")
    from solver.output import atomic_write_text

    atomic_write_text(cdir.case_file, case_toml_text(
        case, "written by helixfem: every key of the case, defaults included"))
    return cdir

"""``helixfem solve``: the FE rod followed along the case's protocol, written as it goes.

Each converged stable state is, in this order: appended to results/history.csv (fsynced),
written as a VTU frame listed in results/solution.pvd, and saved as the checkpoint
(atomic replace). The checkpoint records how many history rows and frames belong to it,
so a run killed between two of those writes resumes from the checkpoint and first trims
the history and the frame list back to it: the resumed history equals the
uninterrupted one. A snap's energy descent (minutes to an hour on the paper's rod) also
saves its latest iterate, at most once a minute, to results/descent.npz
(helixfem.descent_file.DescentFile), so that a run interrupted during a snap resumes
its descent there instead of from the start; the file is removed once the snap is over.

A resume first reads and checks all of these (helixfem.resume): a file that cannot be
read, or a case.toml whose physics keys differ from the run's, stops it before anything
is written. A write that fails (a full disk, an I/O error) stops the solve with a
helixfem.casedir.WriteError naming the file and the last saved step; the files are
those of that step (solver.output), so a resume continues exactly.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from casemodel.case import Case, CaseError, case_to_dict
from casemodel.layout import CaseDir
from helixfem.casedir import (
    mesh_problem,
    prepare_results,
    remove_temporary_files,
    write_error,
    write_mesh_files,
)
from helixfem.descent_file import DescentFile
from helixfem.progress import ProgressBar, path_fraction
from helixfem.provenance import record_stage
from helixfem.resume import ResumeFrom, check_resume
from helixfem.solve_json import (
    SolveReport,
    close_killed_session,
    solve_sessions,
    write_solve_json,
)
from solver.output import (
    HistoryFile,
    read_history,
    read_pvd,
    truncate_history,
    write_checkpoint,
)
from solver.path import PathError, StepRecord, controls_from_case, follow_path, waypoints_from_case
from solver.profile import Profile

__all__ = ["RESULT_FILES", "load_or_build_mesh", "solve_case"]

RESULT_FILES = ["history.csv", "checkpoint.npz", "checkpoint.previous.npz", "solution.pvd",
                "descent.npz"]

Say = Callable[[str], None]


def solve_case(case: Case, cdir: CaseDir, resume: bool = False, overwrite: bool = False,
               say: Say = print, progress: bool = True, progress_stream=None) -> int:
    """Run the FE path following of ``case`` in the case directory ``cdir``.

    Parameters
    ----------
    case : casemodel.Case
        The case (its [geometry], [material], [mesh], [protocol], [solver], [output]).
    cdir : casemodel.CaseDir
        Where the mesh is read (built when absent) and results/ written.
    resume, overwrite : bool
        Continue the run whose checkpoint is in results/, or replace existing results;
        without either, existing results are a :class:`casemodel.CaseError`.
    say : callable
        Takes each message line (the events, the closing figures).
    progress : bool
        Show the progress bar (helixfem.progress) on ``progress_stream`` (stderr).

    Returns
    -------
    int
        0 when the protocol is completed, 1 when the follower had to stop (the message
        names the state); the converged steps are on disk in both cases.

    Raises
    ------
    casemodel.CaseError
        Bad input, a file of the run that cannot be read, a resume on other physics.
    helixfem.casedir.WriteError
        A write failed (a full disk, an I/O error): the message names the file and the
        last saved step; a resume continues from there.
    """
    from solver.fe_case import fe_rod
    from solver.frames import FrameWriter
    from solver.linear import DirectSolver
    from solver.profile import profile_evaluations

    resuming = prepare_results(cdir, RESULT_FILES, resume, overwrite)
    remove_temporary_files(cdir)  # a killed write's; the caller holds the case's lock
    start = check_resume(cdir, case, say) if resuming else None
    saved = (f"the last saved step is {int(start.ck['step'])} ('{cdir.checkpoint}')"
             if start is not None else "no step was saved")
    try:
        rod_mesh = load_or_build_mesh(case, cdir.mesh, say)
        if start is None:  # the case of the states to come, for a solve killed early
            record_stage(cdir.run_json, case, "solve",
                         {"completed": False, "stopped": "running"}, finished=False)
    except OSError as exc:
        raise write_error(exc, f"{saved}: free space or fix the disk, then run again") \
            from None
    model = fe_rod(case, rod_mesh)
    taken = None
    if start is None and case.protocol.start_from:
        from helixfem.branch import start_from_run

        try:
            taken = start_from_run(cdir, case, model, say)
        except OSError as exc:
            raise write_error(exc, "nothing was solved: free space or fix the disk, then "
                              "run again with --overwrite") from None
        if taken is not None:  # the shared states are in results/ now: continue from them
            resuming = True
            start = check_resume(cdir, case, say)
    profile = Profile()
    profile_evaluations(model, profile)
    frames = FrameWriter(cdir.results, rod_mesh, model)
    try:
        resumed = resume_point(cdir, start, model.n_dofs, frames, say) if start else Resumed()
        session = Session(cdir.results, profile, resumed.earlier,
                          resumed.start.step if resumed.start is not None else None)
        session.report.case_changes = {c.name: [c.old, c.new] for c in resumed.changes}
        if taken is not None:
            session.report.started_from = taken
        writer = StateWriter(case, cdir, model, rod_mesh, frames,
                             HistoryFile(cdir.history, append=resuming), resumed.kept,
                             session, say, resumed.start)
    except OSError as exc:
        raise write_error(exc, f"{saved}: free space or fix the disk, then continue with "
                          f"`helixfem solve {cdir.root} --resume`") from None
    waypoints = waypoints_from_case(case)
    bar = PathProgress(case, waypoints, resumed.start, enabled=progress, stream=progress_stream)
    descent = DescentFile(cdir.results / "descent.npz", on_iterate=bar.snap,
                          on_write=session.running)
    seed = snap_seed(case, rod_mesh, bar)
    try:
        if resumed.start is not None:
            # the checkpoint's own state, before a resumed snap or step spends anything
            writer.check_start(resumed.start)
        result = follow_path(model, waypoints, controls_from_case(case), on_step=writer,
                             start=resumed.start,
                             linear_solver=DirectSolver(case.solver.linear_solver,
                                                        profile=profile),
                             stability=case.solver.stability, progress=bar.step,
                             keep_states=False, descent_store=descent, snap_seed=seed)
    except KeyboardInterrupt:
        bar.close()
        session.write("interrupted")
        raise
    except (PathError, SelfPassage) as exc:
        bar.close()
        session.write(str(exc))
        # every state of the history, a resumed run's earlier ones too
        say(f"solve: stopped: {exc}; {writer.rows} converged states kept in "
            f"{cdir.history}")
        return 1
    except OSError as exc:
        bar.close()
        raise writer.failed(exc) from None
    bar.close()
    session.report.completed = result.completed
    report = session.write("")
    say(f"solve: {report.steps} steps, {report.iterations} Newton iterations, "
        f"{len(report.events)} snaps, {report.wall_time:.1f} s")
    return 0


# ---------------------------------------------------------------------------- the steps


def snap_seed(case: Case, rod_mesh, bar: PathProgress | None = None):
    """The follower's ``snap_seed`` for [solver] snap_seed: 'rod', the case's Kirchhoff
    rod followed along the same protocol as far as a snap asks (kirchhoff.seed; the bar
    shows 'seed: Kirchhoff rod' meanwhile); 'none', None."""
    if case.solver.snap_seed != "rod":
        return None
    from kirchhoff.seed import rod_seeds

    seed, _ = rod_seeds(case, rod_mesh)

    def shown(stage: int, n: float, z: float, perversions: int):
        if bar is not None:
            bar.snap(0, float("nan"), "seed: Kirchhoff rod")
        return seed(stage, n, z, perversions)

    return shown


def load_or_build_mesh(case: Case, mesh_dir: Path, say: Say):
    """The case's mesh from ``mesh_dir`` (a case's mesh/; built and written there when
    absent)."""
    from mesh.helix import build_rod_mesh
    from mesh.io import read_rod_mesh

    if (mesh_dir / "helix.vtu").exists() or (mesh_dir / "helix.msh").exists():
        problem = mesh_problem(mesh_dir, case)
        if problem:
            raise CaseError(f"{problem}: rebuild it with `helixfem mesh "
                            f"{mesh_dir.parent} --overwrite` first")
        return read_rod_mesh(mesh_dir)
    say(f"solve: no mesh in {mesh_dir}, meshing")
    rod_mesh = build_rod_mesh(case.geometry, case.mesh)
    write_mesh_files(rod_mesh, mesh_dir, case)
    return rod_mesh


@dataclass
class Resumed:
    """Where a solve starts: ``start`` (None: the natural state), the history rows kept
    from the earlier sessions, those sessions as solve.json recorded them, and the
    run-only keys changed since (casemodel.case_diff.KeyChange)."""

    start: StepRecord | None = None
    kept: list[dict] = field(default_factory=list)
    earlier: list[dict] = field(default_factory=list)
    changes: list = field(default_factory=list)


def resume_point(cdir: CaseDir, resume_from: ResumeFrom, n_dofs: int, frames,
                 say: Say) -> Resumed:
    """The checkpoint of an interrupted solve, read and checked by
    helixfem.resume.check_resume, with the history and the frame list (``frames``:
    solver.frames.FrameWriter) trimmed back to it."""
    from solver.records import record_from_arrays

    ck, path = resume_from.ck, resume_from.path
    if ck["x"].shape != (n_dofs,):
        raise CaseError(f"'{path}' does not match the mesh ({ck['x'].shape[0]} "
                        f"dofs, mesh has {n_dofs}): run with --overwrite")
    try:
        start = record_from_arrays(ck)
    except (KeyError, TypeError, ValueError) as exc:
        raise CaseError(f"'{path}' cannot be read ({type(exc).__name__}: {exc}): restore it, "
                        "or start again with --overwrite") from None
    truncate_history(cdir.history, int(ck["history_rows"]))
    pvd = cdir.results / "solution.pvd"
    frames.resume(read_pvd(pvd)[: int(ck["frames"])] if pvd.exists() else [])
    kept = read_history(cdir.history)
    earlier = close_killed_session(solve_sessions(cdir.results / "solve.json"), kept)
    say(f"solve: resuming after step {start.step} at n = {start.n:.6g}, z = {start.z:.6g}")
    if resume_from.changes:
        say("solve: run-only keys changed since the run started (recorded in solve.json): "
            + "; ".join(str(c) for c in resume_from.changes))
    return Resumed(start, kept, earlier, resume_from.changes)


class Session:
    """This solve session in results/solve.json (helixfem.solve_json), after the
    ``earlier`` ones; its wall time counts from its creation."""

    def __init__(self, results: Path, profile: Profile, earlier: list[dict],
                 resumed_from: int | None):
        self.results, self.profile, self.earlier = results, profile, earlier
        self.report = SolveReport(resumed_from=resumed_from)
        self.t0 = time.monotonic()

    def write(self, stopped: str) -> SolveReport:
        """solve.json with this session so far; ``stopped``: '' (finished), 'running',
        'interrupted' or why the follower stopped."""
        self.report.wall_time = time.monotonic() - self.t0
        self.report.stopped = stopped
        write_solve_json(self.results, self.report, self.profile, self.earlier)
        return self.report

    def running(self) -> None:
        # so that a killed process (SIGKILL, a lost machine) leaves its figures up to
        # this checkpoint or snap save (solve_json.close_killed_session)
        self.write("running")


class SelfPassage(RuntimeError):
    """The rod passed through itself in a snap (postprocess.passages): the solver has no
    contact, so the path beyond is not the rod's; the run stops there."""


class StateWriter:
    """The follower's ``on_step``: what each converged stable state leaves, in this
    order: its history.csv row (with the handedness, the contact gap and the clamps'
    traction loads), a VTU frame (every [output] vtu_every-th state and every snap), the
    checkpoint (every checkpoint_every-th state and every snap) and the running
    session in solve.json."""

    def __init__(self, case: Case, cdir: CaseDir, model, rod_mesh, frames,
                 history: HistoryFile, kept: list[dict], session: Session, say: Say,
                 start: StepRecord | None = None):
        from mesh.rodgeometry import section_stations

        self.case, self.cdir, self.model, self.rod_mesh = case, cdir, model, rod_mesh
        self.frames, self.history, self.session, self.say = frames, history, session, say
        self.stations = section_stations(rod_mesh)  # once: the contact gap's centerline
        self.rows = len(kept)
        # the perversion count of the last row, for a continuous event at the next one
        self.perversions = _int_or_none(kept[-1].get("perversions")) if kept else None
        # the checkpoint's case: a resume compares case.toml with it (helixfem.resume)
        self.case_record = json.dumps(case_to_dict(case))
        # the last checkpoint: its step and the session's figures then, which a resume
        # after a failed write starts from
        self.saved = (start.step if start is not None else None, 0, 0, 0)
        # the linking number of the natural state (the undeformed mesh, the clamp not
        # turned), which every state of the path keeps unless the rod passed through
        # itself; checked at the first state of each solve, at a resumed solve's start
        # (the checkpoint's state) and at every event (~1 s each on the default mesh)
        from postprocess.passages import Ribbon

        natural = model.positions(np.zeros(model.n_dofs))
        self.ribbon = Ribbon(natural, rod_mesh.arclength)
        self.natural_linking = self.ribbon.linking(natural, 0.0)
        self.checked = False

    def linking(self, x: np.ndarray, n: float) -> int:
        """The linking number of the state x at winding n (postprocess.passages)."""
        return self.ribbon.linking(self.model.positions(x),
                                   float(n) - float(self.case.geometry.coils))

    def __call__(self, record: StepRecord) -> None:
        self.write(record)
        if record.event or not self.checked:
            self.checked = True
            where = (f"in the {record.event} at n = {record.n:.6g}" if record.event
                     else f"before this solve's first state, at n = {record.n:.6g}")
            self._check(record, where, "the states up to this one are kept")

    def check_start(self, start: StepRecord) -> None:
        """The linking check at a resumed solve's start, the checkpoint's state: a run
        resumed past a passage (or inside a snap after one) stops before it spends a
        descent on states that are not the rod's."""
        self.checked = True
        self._check(start, f"before the checkpoint's state, at n = {start.n:.6g}",
                    "the states up to it are kept; nothing was added")

    def _check(self, record: StepRecord, where: str, kept: str) -> None:
        linking = self.linking(record.x, record.n)
        if linking != self.natural_linking:
            raise SelfPassage(
                f"the rod passed through itself {where} (step {record.step}): the "
                f"linking number of its centre line and a surface line is {linking}, "
                f"{self.natural_linking} in the natural state. The solver has no "
                f"contact, so the path beyond is not the rod's; {kept}")

    def write(self, record: StepRecord) -> None:
        from solver.records import record_to_arrays

        chirality = self.model.chirality(record.x)
        row = self.row(record, chirality)
        self.history.append(row)
        self.rows += 1
        report = self.session.report
        report.steps += 1
        report.iterations += record.iterations
        if row["event"]:
            info = {"step": record.step, "event": row["event"], "n": record.n, "z": record.z,
                    "kind": row["event_kind"]}
            info.update(record.event_info or {})
            report.events.append(info)
            self.say(f"solve: {row['event']} at n = {record.n:.4f} (step {record.step})")
        out = self.case.output
        if out.vtu_every and (record.step % out.vtu_every == 0 or record.event):
            self.frames.write(record, chirality)
        if record.step % out.checkpoint_every == 0 or record.event:
            arrays = record_to_arrays(record, self.rows, self.frames.count)
            arrays["case"] = self.case_record
            write_checkpoint(self.cdir.checkpoint, arrays, keep_previous=True)
            self.saved = (record.step, report.steps, report.iterations, len(report.events))
            self.session.running()

    def failed(self, exc: OSError):
        """The error of a write that failed (a full disk, an I/O error): the session is
        recorded as it was at the last checkpoint, which is where a resume continues (if
        solve.json can still be written), and the message names the file and that step."""
        from helixfem.casedir import WriteError

        if isinstance(exc, WriteError):
            return exc
        step, steps, iterations, events = self.saved
        report = self.session.report
        report.steps, report.iterations = steps, iterations
        del report.events[events:]
        try:
            self.session.write(f"write failed: {exc.strerror or exc}")
        except OSError:
            pass  # solve.json keeps its last state: the resume closes that session
        remove_temporary_files(self.cdir)
        saved = "no step was saved" if step is None else \
            f"the last saved step is {step} ('{self.cdir.checkpoint}')"
        return write_error(exc, f"{saved}: free space or fix the disk, then continue with "
                           f"`helixfem solve {self.cdir.root} --resume`")

    def row(self, record: StepRecord, chirality) -> dict:
        """The history.csv row of ``record`` (``chirality``: the model's, of that state)."""
        from solver.records import centerline_gap, history_row
        from solver.tractions import clamp_traction_loads

        g = self.case.geometry
        gap = centerline_gap(self.rod_mesh, self.stations, self.model.positions(record.x),
                             g.thickness)
        row = history_row(record, g.length, chirality, gap, self.perversions)
        self.perversions = row["perversions"]
        row.update(clamp_traction_loads(self.model, record.x))
        return row


def _int_or_none(cell) -> int | None:
    try:
        return int(float(cell))
    except (TypeError, ValueError):
        return None


class PathProgress:
    """The solve's progress bar: the fraction of the protocol's path done, measured in
    the plane (n/|n0|, z/L) of the step sizes, and the state's n, z, M, T; during a
    snap's descent, its iterate. A resumed run's bar starts where it stopped (a snap's
    descent reports before any new step is delivered)."""

    def __init__(self, case: Case, waypoints, start: StepRecord | None,
                 enabled: bool = True, stream=None):
        self.points = np.asarray(waypoints, dtype=float) / [abs(case.geometry.coils),
                                                            case.geometry.length]
        self.last = (0.0, 0) if start is None else (self.fraction(start), start.step)
        self.bar = ProgressBar("solve", stream=stream, initial=self.last[0], enabled=enabled)

    def fraction(self, record: StepRecord) -> float:
        return path_fraction(self.points, record.stage, record.arc)

    def step(self, record: StepRecord) -> None:
        """The follower's ``progress``: a state reached (converged, not yet checked)."""
        self.last = (self.fraction(record), record.step)
        self.bar.update(self.last[0], step=record.step, n=record.n, z=record.z,
                        M=record.loads.torque, T=record.loads.tension)

    def snap(self, k: int, energy: float, label: str = "descent") -> None:
        """The k-th iterate of a snap's descent (or of its softer stage ``label``)."""
        self.bar.update(self.last[0], step=self.last[1], snap=f"{label} iterate {k}",
                        E=energy)

    def close(self) -> None:
        self.bar.close()

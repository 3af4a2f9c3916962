"""``helixfem solve``: the FE rod followed along the case's protocol, written as it goes.

Each converged stable state is, in this order: appended to results/history.csv (fsynced),
written as a VTU frame listed in results/solution.pvd, and saved as the checkpoint
(atomic replace). The checkpoint records how many history rows and frames belong to it,
so a run killed between two of those writes resumes from the checkpoint and first trims
the history and the frame list back to it: the resumed history equals the
uninterrupted one. A snap's energy descent (minutes to an hour on the paper's rod) also
saves its latest iterate, at most once a minute, to results/descent.npz
(:class:`DescentFile`), so that a run interrupted during a snap resumes its descent
there instead of from the start; the file is removed once the snap is over.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from helixfem.case import Case, CaseError
from solver.linear import DirectSolver
from solver.model import Loads
from solver.output import (
    HistoryFile,
    event_cells,
    read_checkpoint,
    read_history,
    read_pvd,
    truncate_history,
    write_checkpoint,
)
from solver.path import (
    DescentStore,
    PathError,
    StepRecord,
    controls_from_case,
    follow_path,
    waypoints_from_case,
)
from solver.profile import Profile, merged, profile_evaluations

RESULT_FILES = ["history.csv", "checkpoint.npz", "solution.pvd", "descent.npz"]
_RECORD_SCALARS = ("step", "stage", "n", "z", "energy", "iterations", "min_eigenvalue",
                   "arc", "step_size", "next_step", "residual", "cuts")


@dataclass
class SolveReport:
    """What a solve did, for run.json and the closing message."""

    steps: int = 0
    iterations: int = 0
    events: list = field(default_factory=list)
    completed: bool = False
    stopped: str = ""  # '', 'interrupted', the PathError; 'running' in solve.json mid-run
    wall_time: float = 0.0
    resumed_from: int | None = None
    time: dict = field(default_factory=dict)  # solver.profile buckets


# ---------------------------------------------------------------------------- rows


def history_row(record: StepRecord, length: float, chirality=None,
                contact_gap: float | None = None,
                perversions_before: int | None = None) -> dict:
    """One history.csv row (columns of conventions.md) from a record; ``length`` = L, mm;
    ``contact_gap`` (mm, mesh.contact) left empty when None; ``perversions_before``: the
    perversion count of the previous row, for a continuous injection or absorption
    (solver.output.event_cells)."""
    loads: Loads = record.loads
    row = {
        "step": record.step,
        "stage": record.stage,
        "n": record.n,
        "z": record.z,
        "z_over_L": record.z / length,
        "torque": loads.torque,
        "tension": loads.tension,
        "torque_bottom": loads.torque_bottom,
        "tension_bottom": loads.tension_bottom,
        "energy": record.energy,
        "iterations": record.iterations,
        "min_eigenvalue": record.min_eigenvalue,
        "contact_gap": contact_gap,
    }
    if chirality is not None:
        row["alpha"] = chirality.alpha
        row["perversions"] = len(chirality.perversions)
        # conventions.md: the position of *the* perversion; with several, the first
        row["perversion"] = chirality.perversions[0] if chirality.perversions else None
        row.update(event_cells(record.event, record.event_info, perversions_before,
                               row["perversions"]))
    else:
        row.update(event_cells(record.event, record.event_info, None, 0))
    return row


def _int_or_none(cell) -> int | None:
    try:
        return int(float(cell))
    except (TypeError, ValueError):
        return None


def centerline_gap(rod_mesh, stations, positions: np.ndarray, thickness: float) -> float:
    """``contact_gap`` of a state (mesh.contact), mm: from the section centroids of the
    current node positions (N, 3) mm, the centerline that the chirality also uses
    (mesh.rodgeometry.section_centerline; ``stations`` computed once per mesh)."""
    from mesh.contact import contact_gap
    from mesh.rodgeometry import section_centerline

    s, line = section_centerline(rod_mesh, positions, stations)
    return contact_gap(line, s, thickness)


def record_to_arrays(record: StepRecord, history_rows: int, frames: int) -> dict:
    """A record as plain arrays for the checkpoint (no pickle)."""
    out = {k: getattr(record, k) for k in _RECORD_SCALARS}
    out["x"] = record.x
    # the quadratic predictor's data: without them the resumed steps would differ
    out["x_previous"] = record.x_previous if record.x_previous is not None else np.zeros(0)
    out["arc_previous"] = record.arc_previous
    out["event"] = record.event
    out["event_info"] = json.dumps(record.event_info or {}, default=float)
    for k in ("torque", "tension", "torque_bottom", "tension_bottom"):
        out["loads_" + k] = getattr(record.loads, k)
    out["history_rows"] = history_rows
    out["frames"] = frames
    return out


def record_from_arrays(ck: dict) -> StepRecord:
    loads = Loads(*(float(ck["loads_" + k]) for k in
                    ("torque", "tension", "torque_bottom", "tension_bottom")))
    info = json.loads(ck["event_info"]) or None
    kwargs = {k: ck[k] for k in _RECORD_SCALARS}
    x_prev = np.asarray(ck["x_previous"], dtype=float)
    return StepRecord(x=np.asarray(ck["x"], dtype=float), loads=loads, event=str(ck["event"]),
                      event_info=info, x_previous=x_prev if x_prev.size else None,
                      arc_previous=float(ck["arc_previous"]), **kwargs)


# ---------------------------------------------------------------------------- solve


def load_or_build_mesh(case: Case, mesh_dir: Path, say: Callable[[str], None]):
    """The case's mesh from ``mesh_dir`` (a case's mesh/; built and written there when
    absent)."""
    from mesh.helix import build_rod_mesh
    from mesh.io import mesh_matches, read_rod_mesh, write_mesh

    if (mesh_dir / "helix.vtu").exists() or (mesh_dir / "helix.msh").exists():
        if not mesh_matches(mesh_dir, case.geometry, case.mesh):
            raise CaseError(
                f"'{mesh_dir}' was not built from this case.toml ([geometry] or [mesh] "
                "differ): run `helixfem mesh CASE --overwrite` first"
            )
        return read_rod_mesh(mesh_dir)
    say(f"solve: no mesh in {mesh_dir}, meshing")
    rod_mesh = build_rod_mesh(case.geometry, case.mesh)
    mesh_dir.mkdir(parents=True, exist_ok=True)
    write_mesh(rod_mesh, mesh_dir, case.geometry, case.mesh)
    return rod_mesh


class DescentFile(DescentStore):
    """The descent store of a solve: results/descent.npz (x, the stable state's step, n,
    z; for a softer stage's iterate also y, first and stage), replaced atomically at
    most every ``interval`` seconds (a save costs one npz
    write of the dof vector; the descent's iterations take 0.3–8 s each).
    ``on_iterate(k, energy, label)``, if given, hears of every accepted iterate or
    relaxation minimum (the k-th of this snap, label "descent") and of every noted one
    (a softer stage's: the k-th of that stage, its label): the progress bar shows it,
    since a snap can run for many minutes. ``on_write()``, if given, is called after
    each write of the file (solve_case records its session in solve.json there, so that
    a process killed in a snap leaves its time: one snap of fig2-z088 ran ~2 h)."""

    def __init__(self, path: str | Path, interval: float = 60.0,
                 on_iterate: Callable[[int, float, str], None] | None = None,
                 on_write: Callable[[], None] | None = None):
        super().__init__()
        self.path, self.interval = Path(path), float(interval)
        self.on_iterate, self.on_write = on_iterate, on_write
        self.iterates = 0
        self._noted = ("", 0)
        self._last = time.monotonic()

    def save(self, step, n, z, x, energy=float("nan")):
        self.iterates += 1
        if self.on_iterate is not None:
            self.on_iterate(self.iterates, float(energy), "descent")
        self._write({"x": x, "step": int(step), "n": float(n), "z": float(z)})

    def save_stage(self, step, n, z, it):
        # a softer stage's iterate, with its chain's start: two dof vectors
        self._write({"x": it.x, "y": it.y, "first": int(it.first), "stage": int(it.stage),
                     "labels": np.array(it.labels, dtype=str),
                     "step": int(step), "n": float(n), "z": float(z)})

    def _write(self, arrays):
        now = time.monotonic()
        if now - self._last < self.interval:
            return
        self._last = now
        write_checkpoint(self.path, arrays)
        if self.on_write is not None:
            self.on_write()

    def _read(self):
        self._last = time.monotonic()  # the interval counts from the descent's start
        if not self.path.exists():
            return None
        return read_checkpoint(self.path)

    def load(self, step, n, z, n_dofs):
        d = self._read()
        if d is None or "stage" in d:
            return None
        self._saved = (int(d["step"]), float(d["n"]), float(d["z"]),
                       np.asarray(d["x"], dtype=float))
        return super().load(step, n, z, n_dofs)

    def load_stage(self, step, n, z, n_dofs):
        from solver.stability import StageIterate

        d = self._read()
        if d is None or "stage" not in d:
            return None
        # files written before 2026-12-14 have no labels: their chain is taken as it is
        labels = tuple(str(v) for v in d["labels"]) if "labels" in d else ()
        it = StageIterate(int(d["first"]), int(d["stage"]), np.asarray(d["x"], dtype=float),
                          np.asarray(d["y"], dtype=float), labels)
        super().save_stage(int(d["step"]), float(d["n"]), float(d["z"]), it)
        return super().load_stage(step, n, z, n_dofs)

    def note(self, label, energy=float("nan")):
        label = label or "descent"
        k = self._noted[1] + 1 if self._noted[0] == label else 1
        self._noted = (label, k)
        if self.on_iterate is not None:
            self.on_iterate(k, float(energy), label)

    def clear(self):
        super().clear()
        self.iterates = 0
        self._noted = ("", 0)
        self.path.unlink(missing_ok=True)


def kernel_threads(threads: int) -> int:
    """[solver] threads, with 0 meaning the cores this process may run on."""
    if threads > 0:
        return threads
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def solve_case(case: Case, cdir, resume: bool = False, overwrite: bool = False,
               say: Callable[[str], None] = print, progress_stream=None) -> int:
    """Run the FE path following of ``case`` in the case directory ``cdir``.

    Returns 0 when the protocol is completed, 1 when the follower had to stop (the
    message names the state); the converged steps are on disk in both cases.
    """
    from helixfem.casedir import prepare_results
    from helixfem.progress import ProgressBar
    from mesh.rodgeometry import section_stations
    from solver.frames import FrameWriter
    from solver.hyperelastic import FERod
    from solver.tractions import clamp_traction_loads

    resuming = prepare_results(cdir, RESULT_FILES, resume, overwrite)
    rod_mesh = load_or_build_mesh(case, cdir.mesh, say)
    model = FERod(rod_mesh, case.geometry, case.material, case.solver.quadrature_order,
                  threads=kernel_threads(case.solver.threads),
                  softest_bulk_ratio=case.solver.snap_softest_bulk_ratio)
    profile = Profile()
    profile_evaluations(model, profile)
    linear_solver = DirectSolver(case.solver.linear_solver, profile=profile)
    stations = section_stations(rod_mesh)  # once: the contact gap's centerline stations
    waypoints = waypoints_from_case(case)
    controls = controls_from_case(case)
    report = SolveReport()
    earlier: list[dict] = []  # the sessions of this run before a resume

    start = None
    frames = FrameWriter(cdir.results, rod_mesh, model)
    if resuming:
        if not cdir.checkpoint.exists():
            raise CaseError(f"'{cdir.results}' has no checkpoint.npz to resume from: "
                            "run with --overwrite to start again")
        ck = read_checkpoint(cdir.checkpoint)
        if ck["x"].shape != (model.n_dofs,):
            raise CaseError(f"'{cdir.checkpoint}' does not match the mesh ({ck['x'].shape[0]} "
                            f"dofs, mesh has {model.n_dofs}): run with --overwrite")
        start = record_from_arrays(ck)
        truncate_history(cdir.history, int(ck["history_rows"]))
        frames.resume(read_pvd(cdir.results / "solution.pvd")[: int(ck["frames"])]
                      if (cdir.results / "solution.pvd").exists() else [])
        report.resumed_from = start.step
        earlier = _solve_sessions(cdir.results / "solve.json")
        say(f"solve: resuming after step {start.step} at n = {start.n:.6g}, z = {start.z:.6g}")
    history = HistoryFile(cdir.history, append=resuming)
    kept = read_history(cdir.history) if resuming else []
    earlier = _close_killed_session(earlier, kept)
    rows = len(kept)
    # the perversion count of the last row, for a continuous event at the next one
    last_count = {"perversions": _int_or_none(kept[-1].get("perversions")) if kept else None}

    # path length in the normalised plane (n/|n0|, z/L), per segment, for the progress bar
    pts = np.asarray(waypoints, dtype=float) / [abs(case.geometry.coils), case.geometry.length]
    seg_len = np.hypot(*np.diff(pts, axis=0).T)
    done_before = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    total = float(seg_len.sum())
    bar = ProgressBar("solve", stream=progress_stream)

    def on_step(record: StepRecord) -> None:
        nonlocal rows
        chir = model.chirality(record.x)
        gap = centerline_gap(rod_mesh, stations, model.positions(record.x),
                             case.geometry.thickness)
        row = history_row(record, case.geometry.length, chir, gap,
                          last_count["perversions"])
        last_count["perversions"] = row["perversions"]
        row.update(clamp_traction_loads(model, record.x))
        history.append(row)
        rows += 1
        report.steps += 1
        report.iterations += record.iterations
        if row["event"]:
            info = {"step": record.step, "event": row["event"], "n": record.n, "z": record.z,
                    "kind": row["event_kind"]}
            info.update(record.event_info or {})
            report.events.append(info)
            say(f"\nsolve: {row['event']} at n = {record.n:.4f} (step {record.step})")
        every = case.output.vtu_every
        if every and (record.step % every == 0 or record.event):
            frames.write(record, chir)
        if record.step % case.output.checkpoint_every == 0 or record.event:
            write_checkpoint(cdir.checkpoint, record_to_arrays(record, rows, frames.count))
            running()

    def running() -> None:
        # this session so far, so that a killed process (SIGKILL, a lost machine)
        # leaves its figures up to this checkpoint or snap progress (_close_killed_session)
        report.wall_time = time.monotonic() - t0
        report.stopped = "running"
        _write_solve_json(cdir, report, profile, earlier)

    def fraction(record: StepRecord) -> float:
        stage = min(record.stage, len(seg_len) - 1)
        return (done_before[stage] + record.arc) / total if total > 0 else 1.0

    # a resumed run's bar starts where it stopped (a snap's descent reports before any
    # new step is delivered)
    last = {"fraction": 0.0, "step": 0} if start is None else {
        "fraction": fraction(start), "step": start.step}

    def progress(record: StepRecord) -> None:
        frac = fraction(record)
        last.update(fraction=frac, step=record.step)
        bar.update(frac, step=record.step, n=record.n, z=record.z,
                   M=record.loads.torque, T=record.loads.tension)

    def snapping(k: int, energy: float, label: str = "descent") -> None:
        bar.update(last["fraction"], step=last["step"], snap=f"{label} iterate {k}",
                   E=energy)

    t0 = time.monotonic()
    try:
        result = follow_path(model, waypoints, controls, on_step=on_step, start=start,
                             linear_solver=linear_solver,
                             stability=case.solver.stability, progress=progress,
                             keep_states=False,
                             descent_store=DescentFile(cdir.results / "descent.npz",
                                                       on_iterate=snapping,
                                                       on_write=running))
        report.completed = result.completed
    except KeyboardInterrupt:
        bar.close()
        report.stopped = "interrupted"
        report.wall_time = time.monotonic() - t0
        _write_solve_json(cdir, report, profile, earlier)
        raise
    except PathError as exc:
        bar.close()
        report.stopped = str(exc)
        report.wall_time = time.monotonic() - t0
        _write_solve_json(cdir, report, profile, earlier)
        say(f"solve: stopped: {exc}; {report.steps} converged steps kept in {cdir.history}")
        return 1
    report.wall_time = time.monotonic() - t0
    report.stopped = ""
    bar.close()
    _write_solve_json(cdir, report, profile, earlier)
    say(f"solve: {report.steps} steps, {report.iterations} Newton iterations, "
        f"{len(report.events)} snaps, {report.wall_time:.1f} s")
    return 0


def _solve_sessions(path: Path) -> list[dict]:
    """The solve sessions recorded in an earlier solve.json (one written before sessions
    were kept is one session); none when there is no readable file."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    return list(data["sessions"]) if "sessions" in data else [data]


def _close_killed_session(sessions: list[dict], kept: list[dict]) -> list[dict]:
    """The earlier sessions with a killed one closed: a session still 'running' in
    solve.json ended without a word (SIGKILL, a lost machine). It is labelled 'killed';
    its steps and iterations are recounted from the history rows the resume keeps (those
    after the step it started from, up to the checkpoint), so that the run's totals
    count every kept state once. Its wall time and profile are those of its last
    checkpoint."""
    if not sessions or sessions[-1].get("stopped") != "running":
        return sessions
    last = dict(sessions[-1])
    after = last.get("resumed_from")
    after = -1 if after is None else int(after)
    mine = [r for r in kept if int(r["step"]) > after]
    last_step = int(mine[-1]["step"]) if mine else after
    last.update(stopped="killed", steps=len(mine),
                iterations=sum(int(r["iterations"] or 0) for r in mine),
                events=[e for e in last.get("events", []) if int(e["step"]) <= last_step])
    return [*sessions[:-1], last]


def _write_solve_json(cdir, report: SolveReport, profile: Profile,
                      earlier: list[dict]) -> Path:
    """results/solve.json: the whole run's statistics and events — the sums over its
    solve sessions (a resumed run adds one; none is overwritten) — and each session's
    own under "sessions", with its profile (solver.profile). run.json gathers them.
    ``steps`` counts each converged state once while checkpoint_every = 1 (a resume
    restarts after the last checkpoint)."""
    from solver.output import atomic_write_text

    report.time = profile.as_dict()
    sessions = [*earlier, dict(report.__dict__)]
    total = dict(report.__dict__)
    total.update(
        steps=sum(int(s.get("steps", 0)) for s in sessions),
        iterations=sum(int(s.get("iterations", 0)) for s in sessions),
        events=[e for s in sessions for e in s.get("events", [])],
        wall_time=sum(float(s.get("wall_time", 0.0)) for s in sessions),
        resumed_from=sessions[0].get("resumed_from"),
        time=merged(s.get("time") for s in sessions),
        sessions=sessions,
    )
    path = cdir.results / "solve.json"
    atomic_write_text(path, json.dumps(total, indent=1, default=float) + "\n")
    return path

"""A solve that starts on another run's path (``[protocol] start_from``).

A vertical trajectory of the phase diagram (stretch at n0 to z, unwind to n, raise z)
follows a horizontal one (stretch to z, unwind to −n0) up to n: the same protocol legs,
the same physics, so the same equilibria, which a run of the horizontal one has already
solved. Given that run's case directory, the solve takes its states up to the last one
with a VTU frame on the shared path — the history rows, the frames, and the state's
displacement from its frame (float64, the solver's own state) — writes them into this
case's results as a checkpoint, and continues from there as a resume does.

What "shared" means: the two protocols' waypoints agree leg by leg (to 1e-9 in the
plane (n/|n0|, z/L) of the step sizes) up to a leg that both start and run along in the
same direction; the shared path ends where the shorter of those two legs ends. The
source must have the physics of this case (every physics key but the protocol's and
the Kirchhoff rod's, which the FE states do not depend on).

The start state has no state before it, so the first step uses the linear predictor,
with the source's last step as its length.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from collections.abc import Callable

import numpy as np

from casemodel.case import Case, CaseError, case_to_dict, load_case, physics_hash
from casemodel.layout import CaseDir

__all__ = ["shared_path", "start_from_run"]

Say = Callable[[str], None]

#: waypoints closer than this in the normalised plane are the same point
SAME = 1e-9


def shared_path(points, source_points) -> tuple[int, float]:
    """(k, length): legs 0 … k−1 of the two polylines (normalised (n, z) waypoints,
    natural state first) are the same, and of leg k the first ``length`` (normalised)
    is shared — 0 when leg k leaves in another direction or one of them has no leg k."""
    a = np.asarray(points, dtype=float)
    b = np.asarray(source_points, dtype=float)
    if np.linalg.norm(a[0] - b[0]) > SAME:
        return 0, 0.0
    k = 0
    while k + 1 < len(a) and k + 1 < len(b):
        da, db = a[k + 1] - a[k], b[k + 1] - b[k]
        if np.linalg.norm(a[k + 1] - b[k + 1]) <= SAME:
            k += 1
            continue
        la, lb = float(np.linalg.norm(da)), float(np.linalg.norm(db))
        ua, ub = da / la, db / lb
        if abs(ua[0] * ub[1] - ua[1] * ub[0]) <= SAME and float(ua @ ub) > 0:
            return k, min(la, lb)
        return k, 0.0
    return k, 0.0


def _same_physics(case: Case, source: Case) -> bool:
    like = dataclasses.replace(source, protocol=case.protocol, rod=case.rod)
    return physics_hash(like) == physics_hash(case)


def start_from_run(cdir: CaseDir, case: Case, model, say: Say) -> dict | None:
    """Write into ``cdir``'s (empty) results the states that ``case.protocol.start_from``
    shares with this case's path, as a checkpoint a resume continues from. Returns what
    was taken ({"case", "step", "rows", "frames"}), or None when the source has no
    state past the natural one on the shared path (the solve then starts afresh).

    Raises CaseError when the source cannot be used: not a case directory with an FE
    run, other physics, unreadable files. ``model``: this case's FE rod (for the start
    state's energy and loads)."""
    from postprocess.tables import read_table
    from solver.output import (
        read_pvd,
        read_vtu_point_arrays,
        write_checkpoint,
        write_pvd,
    )
    from solver.path import StepRecord
    from solver.path_controls import controls_from_case, waypoints_from_case
    from solver.records import record_to_arrays

    key = "[protocol] start_from"
    source_dir = (cdir.root / case.protocol.start_from).resolve()
    try:
        source = load_case(source_dir)
    except CaseError as exc:
        raise CaseError(f"{key} = '{case.protocol.start_from}': {exc}",
                        "protocol.start_from") from None
    if not _same_physics(case, source):
        raise CaseError(f"{key}: '{source_dir}' is a case of other physics (a key besides "
                        "the protocol's and the rod's differs): its states are not this "
                        "case's", "protocol.start_from")
    src = CaseDir(source_dir)
    history_path = src.results / "history.csv"
    pvd = src.results / "solution.pvd"
    if not history_path.exists() or not pvd.exists():
        raise CaseError(f"{key}: '{src.results}' has no history.csv and solution.pvd of an "
                        "FE run: solve that case first", "protocol.start_from")
    controls = controls_from_case(case)
    scale = np.array([controls.n_scale, controls.z_scale])
    points = np.asarray(waypoints_from_case(case)) / scale
    leg, length = shared_path(points, np.asarray(waypoints_from_case(source)) / scale)
    history = read_table(history_path)
    steps = np.asarray(history["step"], dtype=int)
    stage = np.asarray(history["stage"], dtype=int)
    nz = np.stack([np.asarray(history["n"], float), np.asarray(history["z"], float)],
                  axis=1) / scale
    arc = np.linalg.norm(nz - points[np.minimum(stage, len(points) - 1)], axis=1)
    on_path = (stage < leg) | ((stage == leg) & (arc <= length + SAME))
    # the rows from the start on the shared path, in order (a path is never revisited)
    first_off = int(np.argmin(on_path)) if not on_path.all() else len(on_path)
    listed = read_pvd(pvd)
    framed = {int(round(t)): name for t, name in listed}
    rows = [i for i in range(first_off) if int(steps[i]) in framed and steps[i] > 0]
    if not rows:
        return None
    last = rows[-1]
    k = int(steps[last])
    x = np.asarray(read_vtu_point_arrays(src.results / framed[k], ("displacement",))
                   ["displacement"], dtype=float).ravel()
    if x.shape != (model.n_dofs,):
        raise CaseError(f"{key}: '{src.results / framed[k]}' does not match this case's mesh "
                        f"({x.size} dofs, the mesh has {model.n_dofs})",
                        "protocol.start_from")
    g = np.asarray(model.gradient(x), dtype=float)
    energy, loads = float(model.energy(x)), model.loads(x, g)
    # the state on this case's mesh is the source's own only if the two meshes number
    # their nodes alike: its energy and torque say so (to round-off when they do)
    recorded = float(history["energy"][last]), float(history["torque"][last])
    if not (math.isclose(energy, recorded[0], rel_tol=1e-8)
            and math.isclose(loads.torque, recorded[1], rel_tol=1e-6, abs_tol=1e-12)):
        raise CaseError(f"{key}: state {k} of '{source_dir}' read on this case's mesh has "
                        f"the energy {energy:.10g} N·mm and the torque {loads.torque:.10g} "
                        f"N·mm, where that run recorded {recorded[0]:.10g} and "
                        f"{recorded[1]:.10g}: the two meshes differ (copy that run's mesh/ "
                        "folder into this case, or solve from the start)",
                        "protocol.start_from")
    step_size = float(np.linalg.norm(nz[last] - nz[last - 1])) if last > 0 else math.nan
    start = StepRecord(
        step=k, stage=int(stage[last]), n=float(history["n"][last]),
        z=float(history["z"][last]), x=x, energy=energy,
        loads=loads, iterations=int(history["iterations"][last]),
        min_eigenvalue=float(history["min_eigenvalue"][last]), arc=float(arc[last]),
        step_size=step_size,
        next_step=step_size if math.isfinite(step_size) and step_size > 0
        else controls.initial_step)
    # the rows up to the start, as the source wrote them; its frames up to it
    lines = history_path.read_text(encoding="utf-8").split("\n")
    cdir.results.mkdir(parents=True, exist_ok=True)
    (cdir.results / "history.csv").write_text("\n".join(lines[: last + 2]) + "\n",
                                              encoding="utf-8")
    frames = [(t, name) for t, name in listed if t <= k]
    for _, name in frames:
        shutil.copyfile(src.results / name, cdir.results / name)
    write_pvd(cdir.results / "solution.pvd", frames)
    arrays = record_to_arrays(start, last + 1, len(frames))
    arrays["case"] = json.dumps(case_to_dict(case))
    write_checkpoint(cdir.checkpoint, arrays)
    taken = {"case": str(source_dir), "step": k, "rows": last + 1, "frames": len(frames)}
    say(f"solve: starting from state {k} of '{source_dir}' (n = {start.n:.6g}, z = "
        f"{start.z:.6g}): its {last + 1} states on this case's path are taken, not solved "
        "again")
    return taken

"""A converged state of the path follower (solver.path.StepRecord) as what a run keeps
of it: a history.csv row (docs/outputs.md) and the plain arrays of a checkpoint."""

from __future__ import annotations

import json

import numpy as np

from solver.model import Loads
from solver.output import event_cells
from solver.path import StepRecord

__all__ = ["centerline_gap", "history_row", "record_from_arrays", "record_to_arrays"]

_RECORD_SCALARS = ("step", "stage", "n", "z", "energy", "iterations", "min_eigenvalue",
                   "arc", "step_size", "next_step", "residual", "cuts")


def history_row(record: StepRecord, length: float, chirality=None,
                contact_gap: float | None = None,
                perversions_before: int | None = None) -> dict:
    """One history.csv row (columns of docs/outputs.md) from a record; ``length`` = L, mm;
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
        # docs/outputs.md: the position of *the* perversion; with several, the first
        row["perversion"] = chirality.perversions[0] if chirality.perversions else None
        row.update(event_cells(record.event, record.event_info, perversions_before,
                               row["perversions"]))
    else:
        row.update(event_cells(record.event, record.event_info, None, 0))
    return row


def centerline_gap(rod_mesh, stations, positions: np.ndarray, thickness: float) -> float:
    """``contact_gap`` of a state (mesh.contact), mm: from the section centroids of the
    current node positions (N, 3) mm, the centerline that the chirality also uses
    (mesh.rodgeometry.section_centerline; ``stations`` computed once per mesh)."""
    from mesh.contact import contact_gap
    from mesh.rodgeometry import section_centerline

    s, line = section_centerline(rod_mesh, positions, stations)
    return contact_gap(line, s, thickness)


def record_to_arrays(record: StepRecord, history_rows: int, frames: int) -> dict:
    """A record as plain arrays for the checkpoint (no pickle), with the number of
    history rows and VTU frames that belong to it."""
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
    """The record that :func:`record_to_arrays` wrote (a checkpoint read back)."""
    loads = Loads(*(float(ck["loads_" + k]) for k in
                    ("torque", "tension", "torque_bottom", "tension_bottom")))
    info = json.loads(ck["event_info"]) or None
    kwargs = {k: ck[k] for k in _RECORD_SCALARS}
    x_prev = np.asarray(ck["x_previous"], dtype=float)
    return StepRecord(x=np.asarray(ck["x"], dtype=float), loads=loads, event=str(ck["event"]),
                      event_info=info, x_previous=x_prev if x_prev.size else None,
                      arc_previous=float(ck["arc_previous"]), **kwargs)

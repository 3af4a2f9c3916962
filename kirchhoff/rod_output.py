"""The Kirchhoff clamped rod along a case's protocol: results/rod.csv and the rod's shapes.

:func:`write_rod_results` runs the case's protocol on :class:`kirchhoff.rod.KirchhoffRod`
with the project's one stability-aware path follower (solver.path.follow_path) and writes,
as each stable state is found (so an interrupted run keeps what it computed):

- ``rod.csv``: one row per converged stable state, columns ``ROD_COLUMNS`` (those of
  docs/outputs.md for rod.csv, plus the bottom loads, the eigenvalue, the event cells of
  history.csv (solver.output.EVENT_COLUMNS: the kind, the state just before a snap and
  the energy it released), and ``contact_gap`` of mesh.contact as in history.csv: the
  closest approach of two non-neighbouring stretches of the centerline minus d, mm,
  negative where the rod, which has no contact either, would pass through itself).
  ``event`` is the follower's (a snap: ``event_kind`` fold or
  bifurcation) or, when the number of perversions goes 0 ↔ 1 between two stable states
  without a snap, 'injection'/'absorption' with ``event_kind`` 'continuous'
  (solver.output.event_cells);
- ``rod.pvd`` + ``rod_NNNNN.vtp``: the centerline as a ParaView polyline per state
  (every ``[output] vtu_every``-th state, and every event), with point data ``radius``
  (d/2, mm, for a Tube filter), ``handedness`` (+1 natural, −1 inverted, 0 undecided) and
  ``arclength`` (s, mm). The pvd's time is the step number.
"""

from __future__ import annotations

import base64
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from kirchhoff.rod import KirchhoffRod
from mesh.contact import contact_gap
from solver.newton import NewtonControls
from solver.output import (
    EVENT_COLUMNS,
    HistoryFile,
    event_cells,
    write_pvd,
)
from solver.path import controls_from_case, follow_path, waypoints_from_case
from solver.path_controls import PathControls

__all__ = ["ROD_COLUMNS", "rod_state_label", "write_rod_results", "polyline_vtp"]

ROD_COLUMNS = (
    "step", "stage", "n", "z", "z_over_L", "torque", "tension", "torque_bottom",
    "tension_bottom", "energy", "alpha", "state", "perversion", "perversions",
    "contact_gap", "iterations", "min_eigenvalue", "event", *EVENT_COLUMNS,
)  # fmt: skip


def rod_state_label(chirality) -> str:
    """'mixed' with a perversion, else '+' or '−' by the majority handedness ('+', '-')."""
    if chirality.perversions:
        return "mixed"
    return "+" if chirality.alpha >= 0.5 else "-"


def polyline_vtp(points: np.ndarray, point_data: dict[str, np.ndarray],
                 field_data: dict[str, float] | None = None) -> str:
    """A VTK PolyData XML file with one polyline through ``points`` (m, 3), and
    ``field_data`` (one value each: the state's n, z, loads…, as in the FE frames).

    The arrays are inline binary (base64 of a UInt32 byte count and the little-endian
    values, VTK's uncompressed layout): exact doubles, and 0.2 ms a frame of the paper's
    rod where formatting them as ASCII took 2.6 ms (1.5 s of a protocol's 570 frames);
    the field data stay ASCII, readable in the file."""
    m = points.shape[0]

    def array(name, values):
        values = np.asarray(values)
        kind = "Int32" if np.issubdtype(values.dtype, np.integer) else "Float64"
        return (f'        <DataArray type="{kind}" Name="{name}" format="binary">'
                f"{_binary(values, kind)}</DataArray>\n")

    coords = _binary(points, "Float64")
    data = "".join(array(k, v) for k, v in point_data.items())
    fields = "".join(
        f'      <DataArray type="Float64" Name="{k}" NumberOfTuples="1" format="ascii">'
        f"{float(v)!r}</DataArray>\n" for k, v in (field_data or {}).items())
    field_block = f"    <FieldData>\n{fields}    </FieldData>\n" if fields else ""
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian" '
        'header_type="UInt32">\n'
        "  <PolyData>\n"
        f"{field_block}"
        f'    <Piece NumberOfPoints="{m}" NumberOfVerts="0" NumberOfLines="1" '
        'NumberOfStrips="0" NumberOfPolys="0">\n'
        '      <Points>\n'
        f'        <DataArray type="Float64" NumberOfComponents="3" format="binary">{coords}'
        "</DataArray>\n"
        "      </Points>\n"
        '      <PointData Scalars="handedness">\n'
        f"{data}"
        "      </PointData>\n"
        "      <Lines>\n"
        '        <DataArray type="Int32" Name="connectivity" format="binary">'
        f"{_binary(np.arange(m), 'Int32')}</DataArray>\n"
        f'        <DataArray type="Int32" Name="offsets" format="ascii">{m}</DataArray>\n'
        "      </Lines>\n"
        "    </Piece>\n"
        "  </PolyData>\n"
        "</VTKFile>\n"
    )


_VTK_TYPES = {"Float64": "<f8", "Int32": "<i4"}


def _binary(values: np.ndarray, kind: str) -> str:
    """One inline binary DataArray's text: base64 of the byte count (UInt32) followed
    by the values (``kind`` 'Float64' or 'Int32', little-endian)."""
    raw = np.ascontiguousarray(values, dtype=_VTK_TYPES[kind]).tobytes()
    return base64.b64encode(np.uint32(len(raw)).tobytes() + raw).decode("ascii")


def _handedness_at(rod: KirchhoffRod, chirality) -> np.ndarray:
    """Handedness at the rod's centerline stations (nearest station of the chirality)."""
    s = rod.s / rod.length
    stations = np.asarray(chirality.s_over_L, dtype=float)
    values = np.asarray(chirality.handedness, dtype=int)
    if stations.shape == s.shape and np.allclose(stations, s):
        return values
    return values[np.clip(np.searchsorted(stations, s), 0, len(values) - 1)]


#: the rod's largest step where n changes, turns: the once-per-turn oscillation of M
#: sampled at 20 states a turn, as the FE rod's steps (0.03–0.05 turn, held by Newton's
#: reach) sample it. The rod's Newton reaches further: with the branch check's work
#: in (n, z) (solver.step_control._clamp_work) its steps grew to the case's max_step,
#: 0.12 turn on the ci rod, and its mean plateau over ~10 mixed states moved by 7 %.
ROD_STEP_TURNS = 0.05

#: the rod's frame list (rod.pvd) is rewritten every this many frames, and at the end
PVD_EVERY = 50


def resolved_steps(controls: PathControls, waypoints) -> PathControls:
    """``controls`` with every segment along which n changes capped at ROD_STEP_TURNS
    (normalised by n_scale); the stretches at constant n keep their caps."""
    cap = ROD_STEP_TURNS / controls.n_scale
    caps = [controls.max_step_on(k) for k in range(len(waypoints) - 1)]
    caps = tuple(min(c, cap) if abs(b[0] - a[0]) > 1e-12 else c
                 for c, a, b in zip(caps, waypoints[:-1], waypoints[1:], strict=True))
    return replace(controls, segment_max_steps=caps)


def write_rod_results(case, results_dir, on_progress: Callable | None = None,
                      *, linear_solver: str | None = None) -> list[Path]:
    """Run the case's protocol on the Kirchhoff rod; write rod.csv and the shapes.

    on_progress(record) is called after each state is written (solver.path.StepRecord).
    linear_solver: default [solver] linear_solver ('auto': LAPACK's banded LU on the
    rod's tangents, whose half-bandwidth is 10 — 2.4 ms against 10 ms for SuperLU per
    factorisation of the 9.5-coil rod at 72 elements per coil, solver/linear.py).
    Returns [rod.csv, rod.pvd]. A PathError of the follower is re-raised after the
    states reached so far are written.
    """
    results = Path(results_dir)
    results.mkdir(parents=True, exist_ok=True)
    rod = KirchhoffRod.from_case(case)
    if linear_solver is None:
        linear_solver = case.solver.linear_solver
    # the continuous absorption located as a snap is (solver.path.PathControls.
    # locate_phase_changes): the rod's steps are 0.03–0.1 turn there
    controls = resolved_steps(controls_from_case(
        case, predictor=getattr(case.solver, "predictor", "quadratic"),
        locate_phase_changes=True,
        newton=NewtonControls(tolerance=case.solver.tolerance,
                              max_iterations=case.solver.max_iterations,
                              descent_iterations=case.solver.snap_iterations)),
        case.protocol.waypoints(case.geometry))
    csv_path, pvd_path = results / "rod.csv", results / "rod.pvd"
    # not fsynced (solver.output.atomic_write_bytes): a kill leaves whole files all the
    # same, and the rod is rerun in seconds after a crash of the machine; the fsyncs,
    # five a state, took 18 s of the fig3 protocol's 379 s under cProfile (loaded)
    history = HistoryFile(csv_path, ROD_COLUMNS, durable=False)
    frames: list[tuple[float, str]] = []
    every = case.output.vtu_every
    radius = 0.5 * case.geometry.thickness

    previous = {"perversions": None}

    def on_step(rec):
        chi = rod.chirality(rec.x)
        count = len(chi.perversions)
        cells = event_cells(rec.event, rec.event_info, previous["perversions"], count)
        previous["perversions"] = count
        points = rod.centerline(rec.x)
        history.append(dict(
            step=rec.step, stage=rec.stage, n=rec.n, z=rec.z, z_over_L=rec.z / rod.length,
            torque=rec.loads.torque, tension=rec.loads.tension,
            torque_bottom=rec.loads.torque_bottom, tension_bottom=rec.loads.tension_bottom,
            energy=rec.energy, alpha=chi.alpha, state=rod_state_label(chi),
            perversion=chi.perversions[0] if chi.perversions else None,
            perversions=len(chi.perversions),
            contact_gap=contact_gap(points, rod.s, case.geometry.thickness),
            iterations=rec.iterations,
            min_eigenvalue=rec.min_eigenvalue, **cells,
        ))
        if every and (rec.step % every == 0 or rec.event):
            name = f"rod_{rec.step:05d}.vtp"
            text = polyline_vtp(points, {
                "radius": np.full(points.shape[0], radius),
                "handedness": _handedness_at(rod, chi),
                "arclength": rod.s,
            }, {"n": rec.n, "z": rec.z, "torque": rec.loads.torque,
                "tension": rec.loads.tension, "energy": rec.energy, "alpha": chi.alpha,
                "step": rec.step})
            # a new file, named in the pvd only once written: no atomic replace needed
            # (the rename took 4 ms a frame on the loaded machine)
            (results / name).write_text(text, encoding="utf-8")
            frames.append((float(rec.step), name))
            # the list every PVD_EVERY frames and at the end (finally, below), not at
            # each frame: rewriting the whole list each time is quadratic (0.32 s of the
            # fig3 protocol's 425 frames, against 1.5 ms once)
            if len(frames) % PVD_EVERY == 0:
                write_pvd(pvd_path, frames, durable=False)
        if on_progress is not None:
            on_progress(rec)

    try:
        follow_path(rod, waypoints_from_case(case), controls, on_step=on_step,
                    linear_solver=linear_solver, stability=case.solver.stability,
                    keep_states=False)
    finally:  # stopped, interrupted or done: the pvd lists every frame written
        write_pvd(pvd_path, frames, durable=False)
    return [csv_path, pvd_path]

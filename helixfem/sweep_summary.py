"""Summary quantities of one finished case: the numbers that become a row of sweep.csv.

Pure functions on the tables of postprocess.tables (dicts of columns). One model's table
(biphasic.csv, rod.csv or the FE history.csv) gives, with the model's prefix:

    rows               converged states in the table
    n_end, z_end       last state reached (turns, mm), state_end ('+', '-' or 'mixed')
    torque_end, tension_end, energy_end     loads and energy there (N·mm, N, N·mm)
    n_injection        n (turns) of the first mixed state after a (+) state
    n_absorption       n (turns) of the first (−) state after a mixed state
    torque_plateau     median torque over the mixed states at fixed z (N·mm)
    z_vanish_over_L    on a vertical trajectory: z/L where the perversion disappears
    z_vanish_bracket   z/L width of the bracket [last mixed, first pure] around it
    vanish_to          the state left behind, '+' or '-'

and the biphasic boundary crossed by a vertical trajectory, read off phase_diagram.csv:
    boundary_z_over_L  z/L where the mixed state ends at the trajectory's n/n0;

and for a horizontal trajectory (the paper's protocol, ending with an unwinding at fixed
z) the points of postprocess.phase_points: per model the injection and absorption (n,
n/n0, kind, jump of M, energy released, whether that state is in self-contact), the mean
plateau torque beside the biphasic model's at the same n, the states in self-contact, and
unwind_z_over_L and eq6_plateau_torque.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = [
    "boundary_crossing",
    "row_segments",
    "row_states",
    "summarise_case",
    "summarise_table",
    "vanish_height",
]

MODEL_FILES = {"biphasic": "biphasic.csv", "rod": "rod.csv", "fe": "history.csv"}
# α thresholds used only for tables without a 'state' or 'perversions' column: a state is
# pure when less than 1 % of the arclength has the other hand (boundary layers at the
# clamps of a solid rod are a fraction of a coil, well under 1 % of a 9.5-coil rod).
ALPHA_PURE = 0.01
# Two path points (n/|n0|, z/L) closer than this are the same point: the protocol's
# coordinates are written with 17 digits, so this is round-off with a wide margin.
PATH_TOL = 1e-7


def row_states(table: dict) -> np.ndarray:
    """State of each row, '+', '-' or 'mixed' (object array): the table's ``state`` column,
    else from ``perversions`` (count) and ``alpha``, else from ``alpha`` alone."""
    if "state" in table:
        return np.array([str(s) for s in table["state"]], dtype=object)
    alpha = np.asarray(table.get("alpha", np.full(len(table["n"]), np.nan)), dtype=float)
    if "perversions" in table and np.issubdtype(np.asarray(table["perversions"]).dtype,
                                                np.floating):
        count = np.nan_to_num(np.asarray(table["perversions"], dtype=float))
        mixed = count > 0
    else:
        mixed = (alpha > ALPHA_PURE) & (alpha < 1 - ALPHA_PURE)
    pure = np.where(alpha >= 0.5, "+", "-")
    return np.where(mixed, "mixed", pure).astype(object)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances of the points ``p`` (k, 2) to the segment [a, b]."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def row_segments(n: np.ndarray, z_over_L: np.ndarray, waypoints, coils: float) -> np.ndarray:
    """Index of the protocol segment (0 = from the natural state to waypoint 1) of each row,
    found geometrically in the (n/|n0|, z/L) plane so that it does not depend on how a model
    numbers its stages. Rows advance along the path: a row on a vertex stays in the
    earlier segment; −1 for a row off the path."""
    pts = np.column_stack([np.asarray(n, float) / abs(coils), np.asarray(z_over_L, float)])
    w = np.array([(p[0] / abs(coils), p[1]) for p in waypoints], dtype=float)
    nseg = len(w) - 1
    d = np.stack([_point_segment_distance(pts, w[k], w[k + 1]) for k in range(nseg)], axis=1)
    on = d <= PATH_TOL * max(1.0, float(np.abs(w).max()))
    seg = np.full(len(pts), -1, dtype=int)
    current = 0
    for i in range(len(pts)):  # a walk along the rows: each row is on the current segment
        cand = np.flatnonzero(on[i, current:]) + current  # or a later one
        if cand.size:
            current = int(cand[0])
            seg[i] = current
    return seg


def boundary_crossing(z_over_L: np.ndarray, branch: np.ndarray, x: float,
                      z_from: float = -math.inf) -> float:
    """Lowest z/L ≥ ``z_from`` where the boundary curve ``branch(z)`` (n/n0) crosses ``x``,
    linear between the tabulated points; NaN when it does not cross there."""
    z = np.asarray(z_over_L, float)
    b = np.asarray(branch, float)
    keep = np.isfinite(z) & np.isfinite(b)
    z, b = z[keep], b[keep]
    order = np.argsort(z)
    z, f = z[order], b[order] - x
    for i in range(len(z) - 1):
        if z[i + 1] < z_from:
            continue
        if f[i] == 0:
            return float(z[i])
        if f[i] * f[i + 1] < 0:
            zc = z[i] + (z[i + 1] - z[i]) * f[i] / (f[i] - f[i + 1])
            if zc >= z_from:
                return float(zc)
    if len(z) and f[-1] == 0 and z[-1] >= z_from:
        return float(z[-1])
    return math.nan


def vanish_height(z_over_L: np.ndarray, alpha: np.ndarray, states: np.ndarray,
                  events=None):
    """Where the perversion disappears along rows of rising z (a vertical trajectory).

    Returns (z/L, bracket width, state left) or (NaN, NaN, '') when no mixed row is followed
    by a pure one. z* lies in the bracket [last mixed row, first pure row]:
    - when the first pure row carries an event (a model that inserts the exact boundary
      state, as the biphasic model does, or marks the first state after a snap), its z;
    - otherwise where the line through the last two mixed (z, α) reaches α = 1 (to '+') or
      0 (to '−'), clipped to the bracket: exact for an α that goes linearly to its limit."""
    z = np.asarray(z_over_L, float)
    a = np.asarray(alpha, float)
    st = np.asarray(states, dtype=object)
    for i in range(1, len(z)):
        if st[i - 1] == "mixed" and st[i] in ("+", "-"):
            z1, z2 = z[i - 1], z[i]
            target = 1.0 if st[i] == "+" else 0.0
            zc = z2
            marked = events is not None and isinstance(events[i], str) and bool(events[i])
            if not marked and i >= 2 and st[i - 2] == "mixed" and np.isfinite(a[i - 2:i]).all():
                da = a[i - 1] - a[i - 2]
                if da != 0:
                    zc = z1 + (target - a[i - 1]) * (z1 - z[i - 2]) / da
            return float(min(max(zc, z1), z2)), float(z2 - z1), str(st[i])
    return math.nan, math.nan, ""


def _transition(states, before: str, after: str) -> int | None:
    for i in range(1, len(states)):
        if states[i - 1] == before and states[i] == after:
            return i
    return None


def summarise_table(table: dict, case, trajectory: dict | None = None) -> dict:
    """Summary quantities (see module doc) of one model's table along ``case``'s protocol."""
    if not table or "n" not in table or len(table["n"]) == 0:
        return {"rows": 0}
    g = case.geometry
    L = g.length
    n = np.asarray(table["n"], float)
    z = np.asarray(table["z"], float)
    zl = z / L
    states = row_states(table)
    alpha = np.asarray(table.get("alpha", np.full(len(n), np.nan)), float)
    out: dict = {"rows": int(len(n)), "n_end": float(n[-1]), "z_end": float(z[-1]),
                 "state_end": str(states[-1])}
    for col in ("torque", "tension", "energy"):
        if col in table:
            out[f"{col}_end"] = float(table[col][-1])
    events = table.get("event")
    # Injection: the first mixed row after a (+) one, or the (+) row before it when that
    # row is marked 'injection' (the biphasic model's exact boundary state, α = 1).
    i = _transition(states, "+", "mixed")
    if i is not None and events is not None and events[i - 1] == "injection":
        i -= 1
    out["n_injection"] = float(n[i]) if i is not None else math.nan
    # Absorption: the first (−) row after a mixed one (the biphasic boundary row is (−)).
    j = _transition(states, "mixed", "-")
    out["n_absorption"] = float(n[j]) if j is not None else math.nan

    waypoints = case.protocol.waypoints(g)
    seg = row_segments(n, zl, waypoints, g.coils)
    unwinding = [k for k in range(len(waypoints) - 1)
                 if abs(waypoints[k][1] - waypoints[k + 1][1]) < PATH_TOL]
    on_plateau = np.isin(seg, unwinding) & (states == "mixed")
    out["torque_plateau"] = (float(np.median(table["torque"][on_plateau]))
                             if on_plateau.any() and "torque" in table else math.nan)
    if trajectory is not None:
        last = len(waypoints) - 2
        rows = np.flatnonzero(seg == last)
        if rows.size:
            rows = np.concatenate([[rows[0] - 1], rows]) if rows[0] > 0 else rows
        ev = None if events is None else np.asarray(events, dtype=object)[rows]
        zv, width, to = vanish_height(zl[rows], alpha[rows], states[rows], ev)
        out.update(z_vanish_over_L=zv, z_vanish_bracket=width, vanish_to=to,
                   mixed_at_start=bool(rows.size and states[rows[0]] == "mixed"))
    return out


def summarise_case(case, results_dir: str | Path, trajectory: dict | None = None) -> dict:
    """One flat dict of the summaries of every model table in ``results_dir``, keys
    prefixed by the model (biphasic_, rod_, fe_), plus the biphasic boundary crossed by a
    vertical ``trajectory`` when phase_diagram.csv is there."""
    from postprocess.phase_points import horizontal_points
    from postprocess.tables import read_optional

    results_dir = Path(results_dir)
    out: dict = {}
    tables = {m: read_optional(results_dir / f) for m, f in MODEL_FILES.items()}
    for model, table in tables.items():
        if table is None:
            continue
        for key, value in summarise_table(table, case, trajectory).items():
            out[f"{model}_{key}"] = value
    # a horizontal trajectory (the paper's protocol): its points of the phase diagram
    out.update(horizontal_points(case, {m: t for m, t in tables.items()
                                        if t is not None and len(t.get("n", []))}))
    pd = read_optional(results_dir / "phase_diagram.csv")
    if trajectory is not None and pd is not None and "z_over_L" in pd:
        x = trajectory["n_over_n0"]
        branch = pd["n_over_n0_upper"] if x >= 0 else pd["n_over_n0_lower"]
        out["boundary_z_over_L"] = boundary_crossing(pd["z_over_L"], branch, x,
                                                     trajectory["z_start"])
    return out

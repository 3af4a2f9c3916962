"""Comparison quantities of a case: FE, Kirchhoff rod, biphasic model and eq. (6).

From the tables a run left (history.csv, rod.csv, biphasic.csv as dicts of columns,
postprocess.tables) along the unwinding at the final height z of the protocol:

- plateau torque: the mean of M over the mixed-state rows (N·mm), and M at n = 0
  (linear interpolation in n);
- injection and absorption: the winding n (turns) of each snap and the jump of M across
  it, M(after) − M(before) (N·mm; for the biphasic model M is continuous at its phase
  boundaries, so its jump is 0 by construction and is reported as such);
- tension at n = 0 (N);
- the once-per-turn oscillation of M(n) on the plateau: period (turns) and amplitude
  (N·mm) of the best-fitting sinusoid over the mixed rows, after a linear trend;
- the perversion's travel: its position s/L at the first and last mixed rows, and how
  far it ever moved against its net direction (0 for a monotonic travel);
- the number of events of each kind along the unwinding, and for each snap its kind and
  the energy it released (N·mm, the solver's: E before + mandrel work − E after);
- the energy balance between the snaps, over the whole path (stretch and unwinding):
  ΔE against the mandrels' work ∫ 2πM dn + T dz (trapezoidal) over each stretch of
  consecutive states without a snap; the largest accumulated difference (N·mm) and the
  same relative to that stretch's Σ|work| (the trapezoidal rule's O(Δn²) error: a check
  that the reported M and T are the derivatives of the reported E);
- eq. (6): M_plateau ≈ −B Γ z z0 sqrt(1 − (z0/L)²) / (R0 L²), signed by the chirality.

The mixed state is, per model: ``state == 'mixed'`` (biphasic and rod tables), or for
the FE history a row with one perversion or more (``perversions`` ≥ 1, else
0 < α < 1). Functions are pure: tables in, plain dicts out (JSON-ready).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = [
    "energy_balance",
    "settled_events",
    "eq6_plateau_torque",
    "torque_oscillation",
    "perversion_travel",
    "model_summary",
    "case_summary",
    "traction_check",
    "unwinding_rows",
    "write_summary",
]


def unwinding_rows(table: dict, z_final: float, rtol: float = 1e-6) -> np.ndarray:
    """Indices of the rows at the final height z_final (mm), in file order."""
    z = np.asarray(table["z"], dtype=float)
    return np.flatnonzero(np.abs(z - z_final) <= rtol * max(abs(z_final), 1.0))


def eq6_plateau_torque(geometry, material, z: float) -> float:
    """The paper's eq. (6), N·mm: −χ B Γ z z0 sqrt(1 − (z0/L)²) / (R0 L²), with
    B = E π d⁴/64 and Γ = 1/(1 + ν). Undefined (NaN) for the straight rod."""
    if geometry.straight:
        return math.nan
    bending = material.youngs_modulus * geometry.second_moment
    gamma = 1.0 / (1.0 + material.poisson_ratio)
    u0 = geometry.z0 / geometry.length
    return (-geometry.chirality * bending * gamma * z * geometry.z0 * math.sqrt(1 - u0 * u0)
            / (geometry.radius * geometry.length**2))


def mixed_mask(table: dict, rows: np.ndarray) -> np.ndarray:
    if "state" in table:
        return np.array([str(s) == "mixed" for s in table["state"][rows]], dtype=bool)
    if "perversions" in table:
        p = np.asarray(table["perversions"], dtype=float)[rows]
        return np.nan_to_num(p) >= 1
    a = np.asarray(table.get("alpha", np.full(len(table["z"]), np.nan)), dtype=float)[rows]
    return (a > 0) & (a < 1)


def _at_n(table: dict, rows: np.ndarray, column: str, n_target: float) -> float:
    """Column value at n = n_target by linear interpolation along the unwinding rows;
    NaN when n_target is outside the rows' range. Rows are in path order (n falling)."""
    if column not in table or rows.size == 0:
        return math.nan
    n = np.asarray(table["n"], dtype=float)[rows]
    y = np.asarray(table[column], dtype=float)[rows]
    ok = np.isfinite(n) & np.isfinite(y)
    n, y = n[ok], y[ok]
    if n.size == 0 or not (n.min() <= n_target <= n.max()):
        return math.nan
    order = np.argsort(n, kind="stable")
    return float(np.interp(n_target, n[order], y[order]))


#: turns of the clamp within which a continuous injection and absorption that undo each
#: other are one perversion crossing the count's threshold back and forth (settled_events)
FLICKER_WINDOW = 0.05

_OPPOSITE = {"injection": "absorption", "absorption": "injection"}


def settled_events(table: dict, rows: np.ndarray,
                   window: float = FLICKER_WINDOW) -> tuple[np.ndarray, int]:
    """The ``event`` labels of ``rows`` with flickers removed, and how many pairs were.

    A flicker: a 'continuous' injection or absorption followed, as the next event and
    within ``window`` turns, by the opposite continuous one. The perversion count ignores
    a run of one handedness shorter than one coil at a clamp (the clamps' boundary
    layers, mesh.rodgeometry.clamped_rod_chirality), so a perversion one coil from a
    clamp is counted or not by how its position falls on that threshold: fig2-z093 on the
    default mesh read absorption, injection, absorption at n = −2.962, −2.972, −2.978
    (its perversion at s/L 0.1053, —, 0.1066, —; one coil is 0.105 L). Both of a pair
    are dropped (pairs taken left to right), so the event that stands is where the count
    settles. Why 0.05 turn: the perversion travels about one coil per turn (fig3's
    period 1.005 turns), so 0.05 turn is 5 % of a coil, ~4× that back-step of 0.0014 L
    (1.3 % of a coil). The history itself keeps every row's count and event."""
    ev = table.get("event")
    labels = np.array(["" if ev is None else (str(ev[i]) if isinstance(ev[i], str) else "")
                       for i in rows], dtype=object)
    kind = _text(table, "event_kind")[rows] if rows.size else np.array([], dtype=object)
    n = np.asarray(table["n"], dtype=float)[rows]
    hits = [k for k in range(labels.size) if labels[k]]
    pairs = 0
    j = 0
    while j + 1 < len(hits):
        a, b = hits[j], hits[j + 1]
        if (kind[a] == "continuous" and kind[b] == "continuous"
                and _OPPOSITE.get(labels[a]) == labels[b] and abs(n[b] - n[a]) <= window):
            labels[a] = labels[b] = ""
            pairs += 1
            j += 2
        else:
            j += 1
    return labels, pairs


def _snap(table: dict, rows: np.ndarray, labels: np.ndarray, kind: str,
          continuous: bool) -> dict:
    """n of the first ``kind`` event along the unwinding (``labels``: the rows' settled
    events), and the jump of M across it."""
    hits = [int(i) for i, e in zip(rows, labels, strict=True) if e == kind]
    if not hits:
        return {"n": None, "n_over_n0": None, "torque_jump": None, "torque_before": None,
                "torque_after": None}
    i = hits[0]
    n = float(table["n"][i])
    m_after = float(table["torque"][i])
    if continuous:
        m_before, jump = m_after, 0.0
    else:
        # the event row is the state after the snap; the row before it is the last stable
        # state of the lost branch, one located step (≤ locate_tolerance) earlier
        prev = rows[rows < i]
        m_before = float(table["torque"][prev[-1]]) if prev.size else math.nan
        jump = m_after - m_before
    out = {"n": n, "torque_jump": _none_if_nan(jump), "torque_before": _none_if_nan(m_before),
           "torque_after": m_after}
    if not continuous:
        out["kind"] = _text(table, "event_kind")[i] or None
        out["energy_released"] = _none_if_nan(_cell(table, "energy_released", i))
    return out


def _text(table: dict, column: str) -> np.ndarray:
    """A text column as strings, '' where empty (a column with no text at all reads as
    NaN numbers, postprocess.tables) or missing."""
    v = table.get(column)
    if v is None:
        return np.full(len(table["n"]), "", dtype=object)
    return np.array(["" if c is None or (isinstance(c, float) and math.isnan(c)) else str(c)
                     for c in v], dtype=object)


def _cell(table: dict, column: str, i: int) -> float:
    try:
        return float(table[column][i])
    except (KeyError, TypeError, ValueError):
        return math.nan


def energy_balance(table: dict) -> dict | None:
    """ΔE against the mandrels' work between snaps, over all rows in path order.

    Per step i → i+1 (the state i+1 reached without a snap: no follower event on it;
    a 'continuous' injection or absorption is no snap), W = π(M_i + M_i+1)(n_i+1 − n_i)
    + ½(T_i + T_i+1)(z_i+1 − z_i), N·mm. A snap ends a stretch. Returns the number of
    stretches, the largest |Σ(ΔE − W)| over a stretch (``max_error``, N·mm), that
    divided by the stretch's Σ|W| (``relative``), and the total |W| (N·mm); None with
    fewer than two rows."""
    if table is None or not {"n", "z", "torque", "tension", "energy"} <= set(table):
        return None
    n, z, m, t, e = (np.asarray(table[c], dtype=float)
                     for c in ("n", "z", "torque", "tension", "energy"))
    if n.size < 2:
        return None
    snap = (_text(table, "event") != "") & (_text(table, "event_kind") != "continuous")
    work = np.pi * (m[:-1] + m[1:]) * np.diff(n) + 0.5 * (t[:-1] + t[1:]) * np.diff(z)
    diff = np.diff(e) - work
    ok = ~snap[1:] & np.isfinite(diff)
    worst, worst_rel, stretches, total = 0.0, 0.0, 0, float(np.sum(np.abs(work[ok])))
    start = 0
    for stop in [*np.flatnonzero(~ok), ok.size]:
        seg = slice(start, stop)
        if stop > start:
            stretches += 1
            acc = np.abs(np.cumsum(diff[seg]))
            scale = float(np.sum(np.abs(work[seg])))
            worst = max(worst, float(acc.max()))
            if scale > 0:
                worst_rel = max(worst_rel, float(acc.max()) / scale)
        start = stop + 1
    return {"stretches": stretches, "max_error": worst, "relative": worst_rel,
            "total_work": total}


def _none_if_nan(v):
    if v is None:
        return None
    v = float(v)
    return None if not math.isfinite(v) else v


def torque_oscillation(n: np.ndarray, torque: np.ndarray,
                       periods: tuple[float, float] = (0.25, 4.0)) -> dict | None:
    """Period (turns) and amplitude (N·mm) of the oscillation of M(n) on a plateau.

    M is fitted by least squares with c0 + c1 n + a cos(2πn/P) + b sin(2πn/P) for each P
    on a grid in ``periods`` (refined around the best); the period is the P of the
    smallest residual and the amplitude sqrt(a² + b²). A fit, not an FFT, because the
    path follower's steps in n are unequal. None when the rows span less than two of
    the longest periods tried that fit in them, or fewer than 8 rows."""
    n = np.asarray(n, dtype=float)
    m = np.asarray(torque, dtype=float)
    ok = np.isfinite(n) & np.isfinite(m)
    n, m = n[ok], m[ok]
    span = float(n.max() - n.min()) if n.size else 0.0
    hi = min(periods[1], span / 2.0)
    if n.size < 8 or hi <= periods[0]:
        return None

    def fit(period: float):
        w = 2.0 * np.pi / period
        a = np.column_stack([np.ones_like(n), n, np.cos(w * n), np.sin(w * n)])
        c, *_ = np.linalg.lstsq(a, m, rcond=None)
        return float(np.sum((a @ c - m) ** 2)), c

    grid = np.geomspace(periods[0], hi, 400)
    res = np.array([fit(p)[0] for p in grid])
    k = int(np.argmin(res))
    fine = np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)], 201)
    period = float(fine[int(np.argmin([fit(p)[0] for p in fine]))])
    rss, c = fit(period)
    trend = np.column_stack([np.ones_like(n), n])
    rss_trend = float(np.sum((trend @ np.linalg.lstsq(trend, m, rcond=None)[0] - m) ** 2))
    return {"period": period, "amplitude": float(np.hypot(c[2], c[3])),
            "explained": 1.0 - rss / rss_trend if rss_trend > 0 else 0.0, "rows": int(n.size)}


def perversion_travel(positions: np.ndarray) -> dict | None:
    """The perversion's travel over the mixed rows, positions s/L in path order (NaN
    where there was none). backtrack: the largest distance (s/L) it ever moved back
    against its net direction from the furthest point reached (0: monotonic)."""
    p = np.asarray(positions, dtype=float)
    p = p[np.isfinite(p)]
    if p.size < 2:
        return None
    sign = 1.0 if p[-1] >= p[0] else -1.0
    ahead = np.maximum.accumulate(sign * p)
    return {"start": float(p[0]), "end": float(p[-1]),
            "backtrack": float(np.max(ahead - sign * p)), "rows": int(p.size)}


def _event_counts(table: dict, labels: np.ndarray) -> dict:
    if table.get("event") is None:
        return {}
    kinds = [str(e) for e in labels if e]
    return {k: kinds.count(k) for k in sorted(set(kinds))}


def model_summary(table: dict | None, z_final: float, n0: float,
                  continuous: bool = False) -> dict | None:
    """The comparison quantities of one model's table along the unwinding at z_final.

    continuous: the model's loads are continuous at its events (the biphasic model), so
    the jumps are 0 by construction. Returns None when the table is missing or has no
    rows at z_final.
    """
    if table is None or "n" not in table:
        return None
    rows = unwinding_rows(table, z_final)
    if rows.size == 0:
        return None
    mixed = mixed_mask(table, rows)
    torque = np.asarray(table["torque"], dtype=float)[rows]
    labels, flickers = settled_events(table, rows)
    plateau = float(np.nanmean(torque[mixed])) if mixed.any() else math.nan
    out = {
        "rows": int(rows.size),
        "n_range": [float(np.nanmin(table["n"][rows])), float(np.nanmax(table["n"][rows]))],
        "mixed_rows": int(mixed.sum()),
        "plateau_torque_mean": _none_if_nan(plateau),
        "plateau_torque_spread": _none_if_nan(float(np.nanstd(torque[mixed]))
                                              if mixed.any() else math.nan),
        "torque_at_n0": _none_if_nan(_at_n(table, rows, "torque", 0.0)),
        "tension_at_n0": _none_if_nan(_at_n(table, rows, "tension", 0.0)),
        "injection": _snap(table, rows, labels, "injection", continuous),
        "absorption": _snap(table, rows, labels, "absorption", continuous),
        "events": _event_counts(table, labels),
        "flickers": flickers,
        "energy_balance": None if continuous else energy_balance(table),
        # the same over the unwinding alone: the stretch's large steps in z dominate the
        # whole path's figure (fig3c: 2.2e-3 of its work against 2.6e-5 in the unwinding)
        "energy_balance_unwinding": None if continuous else energy_balance(
            {k: v[rows] for k, v in table.items() if hasattr(v, "__len__")
             and len(v) == len(table["n"])}),
        # the biphasic model is an infinite rod: its plateau has no once-per-turn term
        "oscillation": (torque_oscillation(np.asarray(table["n"], dtype=float)[rows][mixed],
                                           torque[mixed])
                        if mixed.any() and not continuous else None),
        "perversion_travel": (perversion_travel(
            np.asarray(table["perversion"], dtype=float)[rows][mixed])
            if "perversion" in table and mixed.any() else None),
    }
    for key in ("injection", "absorption"):
        n = out[key]["n"]
        out[key]["n_over_n0"] = None if n is None else n / n0
    return out


def traction_check(history: dict | None, z_final: float | None = None) -> dict | None:
    """The mesh-quality indicator: relative difference between the clamp loads from the
    stress (``*_traction``, solver.tractions) and from the residual reactions, over the
    history rows (or only the unwinding rows when z_final is given). Relative to
    max(|reaction|) over the rows, so that states where a load crosses zero (M does,
    early in the stretch at n0) do not blow the ratio up; the first, tiny loads of a
    run are in the linear regime, where the difference is proportional to the load, so
    that scale neither hides nor inflates it."""
    if history is None or "torque_traction" not in history:
        return None
    rows = (np.arange(len(history["n"])) if z_final is None
            else unwinding_rows(history, z_final))
    out = {}
    for load in ("torque", "tension"):
        r = np.asarray(history[load], dtype=float)[rows]
        t = np.asarray(history[load + "_traction"], dtype=float)[rows]
        ok = np.isfinite(r) & np.isfinite(t)
        if not ok.any():
            return None
        scale = float(np.max(np.abs(r[ok])))
        d = np.abs(t[ok] - r[ok]) / scale if scale > 0 else np.zeros(ok.sum())
        out[load] = {"max_relative_difference": float(d.max()),
                     "median_relative_difference": float(np.median(d)),
                     "scale": scale, "rows": int(ok.sum())}
    return out


def case_summary(case, tables: dict) -> dict:
    """All comparison quantities of a case. ``tables``: {'fe': history, 'rod': rod table,
    'biphasic': biphasic table} (any may be None)."""
    g = case.geometry
    z_final = case.protocol.waypoints(g)[-1][1] * g.length
    out = {
        "z": z_final,
        "z_over_L": z_final / g.length,
        "n0": g.coils,
        "models": {
            "fe": model_summary(tables.get("fe"), z_final, g.coils),
            "rod": model_summary(tables.get("rod"), z_final, g.coils),
            "biphasic": model_summary(tables.get("biphasic"), z_final, g.coils,
                                      continuous=True),
            "eq6": {"plateau_torque_mean": _none_if_nan(
                eq6_plateau_torque(g, case.material, z_final))},
        },
        "traction_check": traction_check(tables.get("fe")),
    }
    return out


def write_summary(summary: dict, path: str | Path) -> Path:
    """results/summary.json (atomic replace)."""
    from solver.output import atomic_write_text

    path = Path(path)
    atomic_write_text(path, json.dumps(summary, indent=1, allow_nan=False) + "\n")
    return path

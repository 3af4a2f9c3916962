"""The points of the phase diagram (Fig. 1(b)) that one horizontal trajectory gives.

A horizontal trajectory is the paper's protocol: stretch at n0 to z, then unwind at that
fixed z (to −n0). Along it each model (the FE history, the Kirchhoff rod, the biphasic
model) injects the perversion at one n and absorbs it at another. :func:`horizontal_points`
gathers, per model, as flat keys (n in turns, M in N·mm, energies in N·mm):

    injection_n, injection_n_over_n0, injection_kind, injection_torque_jump,
    injection_energy_released, injection_contact           (and the same for absorption)
    events                     the events at that z and their counts, e.g.
                               "absorption=1 injection=1 snap=1"
    n_end_over_n0              n/n0 of the last state (where a run that stopped stopped)
    plateau_torque_mean        M averaged over the mixed states at that z
    plateau_biphasic_same_n    the biphasic model's M averaged at the same n's
    contact_states             states of the whole run in self-contact
    contact_n_over_n0_min, contact_n_over_n0_max
                               the n/n0 range of those at the unwinding height (NaN: none)
    contact_gap_min            the smallest contact_gap of the run (mm; FE and rod only)

and, once per run, ``unwind_z_over_L`` and ``eq6_plateau_torque`` (the paper's eq. (6)).

Self-contact: the FE history and rod.csv carry ``contact_gap`` (mesh.contact: closest
approach of two non-neighbouring stretches of the centerline minus d, negative where the
rod, which has no contact, passes through itself); the biphasic model has no centerline,
its (−) phase is in contact where τ− < 0 in a mixed state (below the paper's blue line).
The events and their kinds are those of postprocess.summary.model_summary (flickers of the
perversion count removed). Pure functions: tables in, plain dicts out.
"""

from __future__ import annotations

import math

import numpy as np

from .compare import plateau_at_same_n
from .summary import (
    eq6_plateau_torque,
    mixed_mask,
    model_summary,
    settled_events,
    unwinding_rows,
)

__all__ = ["contact_mask", "horizontal_height", "horizontal_points", "model_points"]

#: two waypoints' z/L closer than this are one height (the protocol's values are written
#: with 17 digits; this is round-off with a wide margin)
SAME_HEIGHT = 1e-9

POINT_KEYS = ("n", "n_over_n0", "kind", "torque_jump", "energy_released")


def horizontal_height(case) -> float | None:
    """z/L of the last protocol segment when it is an unwinding (or winding) at constant z:
    the horizontal trajectory of the paper's protocol; None for any other last segment
    (a vertical trajectory, a stretch alone)."""
    wp = case.protocol.waypoints(case.geometry)
    if len(wp) < 2:
        return None
    (n1, z1), (n2, z2) = wp[-2], wp[-1]
    if abs(z2 - z1) <= SAME_HEIGHT and n1 != n2:
        return float(z2)
    return None


def contact_mask(table: dict) -> np.ndarray:
    """Rows in self-contact: ``contact_gap`` < 0 (FE, rod), or for a table without it
    (the biphasic model) a mixed state with τ− < 0."""
    size = len(table["n"])
    if "contact_gap" in table:
        gap = np.asarray(table["contact_gap"], dtype=float)
        return np.nan_to_num(gap, nan=0.0) < 0
    if "tau_minus" in table:
        tau = np.asarray(table["tau_minus"], dtype=float)
        return mixed_mask(table, np.arange(size)) & (np.nan_to_num(tau, nan=0.0) < 0)
    return np.zeros(size, dtype=bool)


def _event_row(table: dict, rows: np.ndarray, kind: str) -> int | None:
    labels, _ = settled_events(table, rows)
    hits = [int(i) for i, e in zip(rows, labels, strict=True) if e == kind]
    return hits[0] if hits else None


#: the state change that is an injection or an absorption when no row is labelled so
CHANGE = {"injection": ("+", "mixed"), "absorption": ("mixed", "-")}


def _state_change(table: dict, rows: np.ndarray, key: str, n0: float, out: dict):
    """The row of the first (+) → mixed (injection) or mixed → (−) (absorption) change of
    state along ``rows`` when no row carries that event: a perversion count that goes
    from 2 (a perversion and a clamp layer counted as one more) straight to 0 is no
    0 ↔ 1 change, so solver.output.event_cells labels none. Fills ``out``'s keys of that
    event (kind 'state change', or the follower's kind when the row has a snap) and
    returns the row, or None when there is no such change."""
    before, after = CHANGE[key]
    states = np.array([str(v) for v in table["state"]], dtype=object)[rows] \
        if "state" in table else None
    if states is None:
        return None
    hits = [k for k in range(1, rows.size) if states[k - 1] == before and states[k] == after]
    if not hits:
        return None
    k = hits[0]
    i, prev = int(rows[k]), int(rows[k - 1])
    n = float(table["n"][i])
    kind = table.get("event_kind")
    kind = str(kind[i]) if kind is not None and isinstance(kind[i], str) and kind[i] else ""
    released = table.get("energy_released")
    out.update({f"{key}_n": n, f"{key}_n_over_n0": n / n0,
                f"{key}_kind": kind or "state change",
                f"{key}_torque_jump": float(table["torque"][i] - table["torque"][prev]),
                f"{key}_energy_released": (float(released[i]) if released is not None
                                           else math.nan)})
    return i


def model_points(table: dict | None, biphasic: dict | None, z: float, n0: float,
                 continuous: bool = False) -> dict:
    """The keys of the module doc for one model's table unwound at height ``z`` (mm);
    {} when the table is missing or has no row at that height."""
    summary = model_summary(table, z, n0, continuous)
    if summary is None:
        return {}
    rows = unwinding_rows(table, z)
    contact = contact_mask(table)
    out: dict = {}
    for key in ("injection", "absorption"):
        snap = summary[key]
        for k in POINT_KEYS:
            v = snap.get(k)
            if k == "kind":  # the biphasic model's events are its phase boundaries
                v = v or ("boundary" if continuous and snap.get("n") is not None else "")
            out[f"{key}_{k}"] = math.nan if v is None else v
        if continuous:
            out[f"{key}_torque_jump"] = 0.0 if snap.get("n") is not None else math.nan
        i = _event_row(table, rows, key)
        if i is None and not continuous:
            i = _state_change(table, rows, key, n0, out)
        out[f"{key}_contact"] = bool(contact[i]) if i is not None else False
    out["events"] = " ".join(f"{k}={v}" for k, v in summary["events"].items())
    out["plateau_torque_mean"] = _nan(summary["plateau_torque_mean"])
    out["plateau_biphasic_same_n"] = (plateau_at_same_n(table, biphasic, z)
                                      if biphasic is not None else math.nan)
    x = np.asarray(table["n"], dtype=float)[rows] / n0
    out["n_end_over_n0"] = float(table["n"][-1]) / n0
    at_z = contact[rows]
    out["contact_states"] = int(contact.sum())
    out["contact_n_over_n0_min"] = float(x[at_z].min()) if at_z.any() else math.nan
    out["contact_n_over_n0_max"] = float(x[at_z].max()) if at_z.any() else math.nan
    if "contact_gap" in table:
        gap = np.asarray(table["contact_gap"], dtype=float)
        out["contact_gap_min"] = float(np.nanmin(gap)) if np.isfinite(gap).any() else math.nan
    return out


def _nan(v) -> float:
    return math.nan if v is None else float(v)


def horizontal_points(case, tables: dict) -> dict:
    """Flat keys ``{model}_{key}`` (model fe, rod, biphasic) of :func:`model_points` for
    the case's horizontal trajectory, plus ``unwind_z_over_L`` and ``eq6_plateau_torque``;
    {} when the case's protocol does not end with one (see :func:`horizontal_height`).
    ``tables``: {'fe', 'rod', 'biphasic'}, any None."""
    zl = horizontal_height(case)
    if zl is None:
        return {}
    g = case.geometry
    z = zl * g.length
    out: dict = {"unwind_z_over_L": zl,
                 "eq6_plateau_torque": eq6_plateau_torque(g, case.material, z)}
    biphasic = tables.get("biphasic")
    for model in ("biphasic", "rod", "fe"):
        table = tables.get(model)
        if table is None:
            continue
        pts = model_points(table, None if model == "biphasic" else biphasic, z, g.coils,
                           continuous=model == "biphasic")
        out.update({f"{model}_{k}": v for k, v in pts.items()})
    return out

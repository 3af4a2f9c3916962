"""Self-contact check: where the rod's surface would pass through itself.

The solver has no contact. Two cross-sections of a rod of circular section of diameter d
whose centres are closer than d overlap (for sections roughly parallel, the surfaces
interpenetrate), unless they are neighbours along the rod. So a state is flagged where
two centerline points with |s_i − s_j| > ``exclude`` are less than d apart. The
exclusion of neighbours: two points of the same smooth rod at arclength distance Δs are
at least 2 ρ sin(Δs / 2ρ) apart for a bending radius ρ, which exceeds d for Δs ≥ 2d as
long as ρ > 0.52 d: any bending radius the elastic rod can take without its surface
folding. The default exclusion is therefore 2d.

Vectorised with a k-d tree on the centerline (scipy.spatial.cKDTree.query_pairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ContactPair", "contact_warnings", "format_contact", "self_contact"]


@dataclass(frozen=True)
class ContactPair:
    """The closest non-neighbouring pair of centerline points of one region in contact.

    s_over_L      (s_i/L, s_j/L), s_i < s_j.
    distance      distance between the two centres, mm (< d: overlap).
    penetration   d − distance, mm.
    """

    s_over_L: tuple[float, float]
    distance: float
    penetration: float


def self_contact(centerline: np.ndarray, s: np.ndarray, thickness: float,
                 exclude: float | None = None) -> list[ContactPair]:
    """Regions where non-neighbouring centerline points are closer than ``thickness``.

    centerline (m, 3) mm at arclengths s (m,) mm (ascending); exclude: smallest |Δs|
    (mm) of a pair that counts, 2·thickness by default (module docstring). Pairs are
    grouped into regions (pairs whose s_i and s_j both lie within ``exclude`` of each
    other's belong to one contact), and the closest pair of each region is returned,
    sorted by s_i.
    """
    c = np.asarray(centerline, dtype=float)
    s = np.asarray(s, dtype=float)
    if exclude is None:
        exclude = 2.0 * thickness
    pairs = cKDTree(c).query_pairs(r=thickness, output_type="ndarray")
    if pairs.size == 0:
        return []
    i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    keep = np.abs(s[j] - s[i]) > exclude
    i, j = i[keep], j[keep]
    if i.size == 0:
        return []
    dist = np.linalg.norm(c[i] - c[j], axis=1)
    order = np.lexsort((s[j], s[i]))
    i, j, dist = i[order], j[order], dist[order]
    # a new region starts where the pair moves by more than `exclude` from the previous
    jump = np.ones(i.size, dtype=bool)
    jump[1:] = (np.abs(np.diff(s[i])) > exclude) | (np.abs(np.diff(s[j])) > exclude)
    region = np.cumsum(jump) - 1
    out = []
    length = float(s.max()) if s.size else 1.0
    for r in range(region[-1] + 1):
        k = np.flatnonzero(region == r)
        best = k[np.argmin(dist[k])]
        out.append(ContactPair((float(s[i[best]] / length), float(s[j[best]] / length)),
                               float(dist[best]), float(thickness - dist[best])))
    return out


def contact_warnings(states, thickness: float, exclude: float | None = None) -> list[dict]:
    """Self-contact of each state in ``states``: an iterable of dicts with keys ``step``,
    ``n``, ``z``, ``s`` (m,) mm and ``centerline`` (m, 3) mm. Returns one dict per contact
    region found: step, n, z, s_over_L_a, s_over_L_b, distance, penetration (mm)."""
    out = []
    for st in states:
        for p in self_contact(st["centerline"], st["s"], thickness, exclude):
            out.append({"step": int(st["step"]), "n": float(st["n"]), "z": float(st["z"]),
                        "s_over_L_a": p.s_over_L[0], "s_over_L_b": p.s_over_L[1],
                        "distance": p.distance, "penetration": p.penetration})
    return out


def format_contact(warnings: list[dict], thickness: float) -> list[str]:
    """Sentences for the report: the states in contact, grouped into runs of steps."""
    if not warnings:
        return []
    steps = sorted({w["step"] for w in warnings})
    worst = max(warnings, key=lambda w: w["penetration"])
    runs, start, prev = [], steps[0], steps[0]
    for s in steps[1:]:
        if s != prev + 1:
            runs.append((start, prev))
            start = s
        prev = s
    runs.append((start, prev))
    text = ", ".join(f"{a}" if a == b else f"{a}–{b}" for a, b in runs)
    return [
        f"Self-contact (the solver has no contact): non-neighbouring centerline points closer "
        f"than d = {thickness:g} mm in {len(steps)} state{'s' if len(steps) > 1 else ''} "
        f"(step{'s' if len(steps) > 1 else ''} {text}). Deepest overlap "
        f"{worst['penetration']:.3g} mm at step {worst['step']} (n = {worst['n']:.4g}), "
        f"between s/L = {worst['s_over_L_a']:.3f} and {worst['s_over_L_b']:.3f}: "
        "those states are not physical."
    ]

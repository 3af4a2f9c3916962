"""Self-contact geometry of a rod's centerline: where the rod would pass through itself.

Pure functions of a centerline (arclength stations s and points), so that the solver can
record the gap in history.csv at every step and the post-processing can locate the
contact regions of the VTU frames with the same test. Neither model has contact: these
functions only say where a state is not physical.

Two cross-sections of a rod of circular section of diameter d whose centres are closer
than d overlap (for sections roughly parallel, the surfaces interpenetrate), unless they
are neighbours along the rod. So a state is in contact where two centerline points with
|s_i − s_j| > ``exclude`` are less than d apart. The exclusion of neighbours: two points
of the same smooth rod at arclength distance Δs are at least 2 ρ sin(Δs / 2ρ) apart for
a bending radius ρ, which exceeds d for Δs ≥ 2d as long as ρ > 0.52 d: any bending radius
the elastic rod can take without its surface folding. The default exclusion is 2d.

The gap (:func:`contact_gap`) is the distance of closest approach between two
non-neighbouring stretches of the rod minus d, mm: negative exactly when
:func:`self_contact` finds a region (then it is minus the deepest overlap). Where there
is no contact it is taken over the pairs whose distance is a local minimum along the rod
(the closest approach of one stretch to another), not over every pair beyond the
exclusion: the smallest distance of *all* such pairs is the chord at Δs = 2d of the same
coil (≈ 2d on any smooth rod, 3.3 mm on the paper's helix), a property of the exclusion,
not of the coils' spacing. On the paper's natural helix the gap is then the clearance
between adjacent coils, 4.62 − 1.7 = 2.92 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ContactPair", "contact_gap", "default_exclusion", "self_contact"]

# rows of the distance matrix per block in contact_gap: bounds memory to ~8 MB per block
# for a 2000-point centerline
_ROWS = 512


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


def default_exclusion(thickness: float) -> float:
    """Smallest arclength separation (mm) of two points that may be in contact: 2d."""
    return 2.0 * float(thickness)


def self_contact(centerline: np.ndarray, s: np.ndarray, thickness: float,
                 exclude: float | None = None) -> list[ContactPair]:
    """Regions where non-neighbouring centerline points are closer than ``thickness``.

    centerline (m, 3) mm at arclengths s (m,) mm (ascending); exclude: smallest |Δs|
    (mm) of a pair that counts, 2·thickness by default (module docstring). Pairs are
    grouped into regions (pairs whose s_i and s_j both lie within ``exclude`` of each
    other's belong to one contact), and the closest pair of each region is returned,
    sorted by s_i. Vectorised with a k-d tree (scipy.spatial.cKDTree.query_pairs).
    """
    c = np.asarray(centerline, dtype=float)
    s = np.asarray(s, dtype=float)
    if exclude is None:
        exclude = default_exclusion(thickness)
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
    for r in range(region[-1] + 1):  # one iteration per contact region, not per point
        k = np.flatnonzero(region == r)
        best = k[np.argmin(dist[k])]
        out.append(ContactPair((float(s[i[best]] / length), float(s[j[best]] / length)),
                               float(dist[best]), float(thickness - dist[best])))
    return out


def contact_gap(centerline: np.ndarray, s: np.ndarray, thickness: float,
                exclude: float | None = None) -> float:
    """Closest approach of two non-neighbouring stretches of the centerline minus d, mm.

    centerline (m, 3) mm at arclengths s (m,) mm (ascending); thickness d, mm; exclude
    as in :func:`self_contact`. Negative: the rod interpenetrates itself, by −gap at the
    deepest (the same pairs as :func:`self_contact`). Otherwise the smallest distance
    over the pairs |s_i − s_j| > exclude whose distance is a local minimum in j along the
    rod (module docstring), minus d. NaN when there is no such pair (a straight or
    nearly straight rod: no two stretches approach each other).

    Cost: the m × m squared distances, in blocks of rows (m = 685 on the Kirchhoff rod at
    72 elements per coil: 14–16 ms against 79 ms as norms of the differences, best of
    20, measured side by side at load 3).
    """
    c = np.asarray(centerline, dtype=float)
    s = np.asarray(s, dtype=float)
    if exclude is None:
        exclude = default_exclusion(thickness)
    m = c.shape[0]
    # squared distances from |a|² + |b|² − 2a·b (one matmul per block, see Cost), about
    # the centroid, so that the cancellation error stays ~1e-16·(rod size)², far below
    # any gap of interest
    c = c - c.mean(axis=0) if m else c
    sq = np.einsum("ij,ij->i", c, c)
    closest_any, closest_local = math.inf, math.inf
    for start in range(0, m, _ROWS):
        rows = slice(start, min(start + _ROWS, m))
        d = np.maximum(sq[rows, None] + sq[None, :] - 2.0 * (c[rows] @ c.T), 0.0)  # (r, m)
        far = np.abs(s[rows, None] - s[None, :]) > exclude
        if far.any():
            closest_any = min(closest_any, float(d[far].min()))
        # a local minimum in j; beyond the ends counts as infinitely far, so a stretch
        # whose closest point to row i is an end of the rod still has its minimum
        pad = np.pad(d, ((0, 0), (1, 1)), constant_values=np.inf)
        local = (d <= pad[:, :-2]) & (d <= pad[:, 2:]) & far
        if local.any():
            closest_local = min(closest_local, float(d[local].min()))
    closest_any, closest_local = math.sqrt(closest_any), math.sqrt(closest_local)
    closest = closest_any if closest_any < thickness else closest_local
    return closest - float(thickness) if math.isfinite(closest) else math.nan

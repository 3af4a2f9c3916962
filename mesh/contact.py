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
from numba import njit
from scipy.spatial import cKDTree

__all__ = ["ContactPair", "contact_gap", "default_exclusion", "self_contact"]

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

    Cost: the m × m squared distances, row by row in compiled code (:func:`_closest`):
    1.2 ms for m = 686 (the Kirchhoff rod at 72 elements per coil, which records the gap
    at each of its ~570 states) against 11–45 ms for numpy's blocks of rows (best of
    30, side by side, loaded machine).
    """
    c = np.ascontiguousarray(centerline, dtype=float)
    s = np.ascontiguousarray(s, dtype=float)
    if exclude is None:
        exclude = default_exclusion(thickness)
    closest_any, closest_local = _closest(c, s, float(exclude))
    closest_any, closest_local = math.sqrt(closest_any), math.sqrt(closest_local)
    closest = closest_any if closest_any < thickness else closest_local
    return closest - float(thickness) if math.isfinite(closest) else math.nan


@njit(cache=True, nogil=True)
def _closest(c, s, exclude):
    """(smallest squared distance over the pairs |s_i − s_j| > exclude, smallest over
    those that are also a local minimum in j), mm²; inf where there is none. Beyond the
    ends counts as infinitely far, so a stretch whose closest point to i is an end of
    the rod still has its minimum."""
    m = c.shape[0]
    closest_any, closest_local = np.inf, np.inf
    row = np.empty(m)
    for i in range(m):
        for j in range(m):
            dx, dy, dz = c[i, 0] - c[j, 0], c[i, 1] - c[j, 1], c[i, 2] - c[j, 2]
            row[j] = dx * dx + dy * dy + dz * dz
        for j in range(m):
            if abs(s[i] - s[j]) > exclude:
                d = row[j]
                closest_any = min(closest_any, d)
                if (d < closest_local and (j == 0 or d <= row[j - 1])
                        and (j == m - 1 or d <= row[j + 1])):
                    closest_local = d
    return closest_any, closest_local

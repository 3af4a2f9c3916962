"""The O-grid of the circular cross-section: its vertices, charts and exact chart maps.

The section (radius ρ = d/2) is split into five blocks: a square core [−a, a]² with
a = core_fraction·ρ, and four ring blocks between a side of the square and a quarter of
the circle. Ring block q (q = 0..3) is the one crossed by the ray at angle q·π/2; it is
described in its own frame rotated by −q·π/2, where it lies between the square side
x' = a and the arc |ϕ'| ≤ π/4.

Each block is a chart with logical coordinates in which its elements are axis-aligned
boxes:
- core (chart 0): (ξ, η) ∈ [−1, 1]², point (a ξ, a η): straight lines, uniform spacing;
- ring q (chart 1 + q): (ξ, t) ∈ [−1, 1] × [0, 1], ξ along the square side, t radial.
  Its map interpolates in polar coordinates between the side point P(ξ) = (a, a ξ) and
  the arc point ρ(cos πξ/4, sin πξ/4): radius (1 − t)|P| + t ρ, angle
  (1 − t) atan ξ + t πξ/4. So t = 1 is exactly the circle, t = 0 exactly the core side,
  and the nodes between are "mid-way in polar coordinates".
Points on the interfaces (core sides, radial lines between ring blocks) belong to
several charts; the chart maps agree there, so an element mapped through any chart it
belongs to puts shared nodes at the same place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

N_CHARTS = 5  # core + 4 ring blocks


@dataclass(frozen=True)
class SectionGrid:
    """The vertices of the O-grid section.

    gmsh_uv   (n, 2) mm: where gmsh's transfinite meshing puts them (straight-line
              interpolation in the ring), used only to recognise gmsh's nodes.
    member    (n,) int bit mask: bit c set when the vertex belongs to chart c.
    chart_xy  (n, N_CHARTS, 2): the vertex's logical coordinates in each chart it
              belongs to (NaN elsewhere).
    spacing   smallest distance between two vertices, mm.
    """

    radius: float
    half_width: float
    gmsh_uv: np.ndarray
    member: np.ndarray
    chart_xy: np.ndarray
    spacing: float


def _rot(q: int | np.ndarray, x: np.ndarray, y: np.ndarray):
    """Rotate (x, y) by +q·π/2."""
    ang = np.asarray(q) * (np.pi / 2)
    c, s = np.cos(ang), np.sin(ang)
    return c * x - s * y, s * x + c * y


def section_grid(radius: float, core_fraction: float, core_divisions: int,
                 ring_divisions: int) -> SectionGrid:
    """All vertices of the O-grid with m = core_divisions, k = ring_divisions."""
    m, k = core_divisions, ring_divisions
    a = core_fraction * radius
    n_core = (m + 1) ** 2
    n_ring = 4 * m * k
    n = n_core + n_ring
    uv = np.zeros((n, 2))
    member = np.zeros(n, dtype=np.int64)
    chart = np.full((n, N_CHARTS, 2), np.nan)

    # core vertices (i, j): logical (ξ, η) on a uniform grid
    lin = np.linspace(-1.0, 1.0, m + 1)
    xi, eta = np.meshgrid(lin, lin, indexing="ij")
    xi, eta = xi.ravel(), eta.ravel()
    uv[:n_core] = np.stack([a * xi, a * eta], axis=1)
    member[:n_core] = 1
    chart[:n_core, 0] = np.stack([xi, eta], axis=1)
    # core vertices on side q also belong to ring chart q with t = 0
    for q in range(4):
        xr, yr = _rot(-q, xi, eta)  # in ring q's frame the side is x' = 1 (in units of a)
        on = np.isclose(xr, 1.0)
        idx = np.flatnonzero(on)
        member[idx] |= 1 << (1 + q)
        chart[idx, 1 + q] = np.stack([yr[on], np.zeros(on.sum())], axis=1)

    # ring vertices (q, i, r), i = 0..m-1 along the side, r = 1..k radially
    qq, ii, rr = np.meshgrid(np.arange(4), np.arange(m), np.arange(1, k + 1), indexing="ij")
    qq, ii, rr = qq.ravel(), ii.ravel(), rr.ravel()
    rxi = -1.0 + 2.0 * ii / m
    t = rr / k
    side = np.stack([np.full_like(rxi, a), a * rxi], axis=1)
    arc = radius * np.stack([np.cos(np.pi / 4 * rxi), np.sin(np.pi / 4 * rxi)], axis=1)
    lin_pt = (1 - t)[:, None] * side + t[:, None] * arc
    gx, gy = _rot(qq, lin_pt[:, 0], lin_pt[:, 1])
    ring = slice(n_core, n)
    uv[ring] = np.stack([gx, gy], axis=1)
    member[ring] = 1 << (1 + qq)
    chart[np.arange(n_core, n), 1 + qq] = np.stack([rxi, t], axis=1)
    # i = 0 lies on the radial line shared with ring q-1, where its ξ is +1
    first = np.flatnonzero(ii == 0) + n_core
    qprev = (qq[ii == 0] - 1) % 4
    member[first] |= 1 << (1 + qprev)
    chart[first, 1 + qprev] = np.stack([np.ones(first.size), t[ii == 0]], axis=1)

    nearest, _ = cKDTree(uv).query(uv, k=2)
    return SectionGrid(radius, a, uv, member, chart, float(nearest[:, 1].min()))


def chart_map(chart: np.ndarray, x: np.ndarray, y: np.ndarray, radius: float,
              half_width: float):
    """Section coordinates (u, v) in mm of logical points (x, y) of the given charts."""
    chart = np.asarray(chart)
    u = half_width * np.asarray(x, dtype=float)
    v = half_width * np.asarray(y, dtype=float)
    ring = chart > 0
    if np.any(ring):
        xi, t, q = np.asarray(x)[ring], np.asarray(y)[ring], chart[ring] - 1
        r_in = half_width * np.sqrt(1 + xi * xi)
        rad = (1 - t) * r_in + t * radius
        ang = (1 - t) * np.arctan(xi) + t * (np.pi / 4) * xi
        # at t = 1, rad is exactly the radius: the boundary nodes are on the circle
        u[ring], v[ring] = _rot(q, rad * np.cos(ang), rad * np.sin(ang))
    return u, v


def max_core_fraction() -> float:
    """The core block's corners (radius a√2) must stay well inside the circle."""
    return 0.9 / math.sqrt(2)

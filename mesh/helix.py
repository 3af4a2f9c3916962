"""The structured hexahedral mesh of the helical (or straight) solid rod.

gmsh builds the topology: the O-grid section (mesh/section.py) is meshed transfinite
with quadrangles in the normal plane of the helix at θ = 0 and swept along the helix by
screw motion (``geo.twist``, which is exact for a helix: the Frenet frame turns with the
screw), one extrusion per coil chained from the previous top surface (one extrusion of
all the coils spends > 20 s in surface meshing, docs/design-notes.md). The straight rod is a
translation sweep, one extrusion per pitch length.

gmsh's node positions are then only used to recognise each vertex: its station θ_k
along the helix and its vertex of the section grid. Every node, the vertices and the
high-order nodes alike, is placed on the exact tube map X(θ, u, v) (mesh/tube.py) with
(u, v) from the exact chart maps of the section (mesh/section.py): gmsh's own
``setOrder(2)`` on the swept mesh misplaced nodes (1.9 % volume short, inverted
quadrature points, docs/design-notes.md). The local node order is scikit-fem's, built here from
the logical coordinates of each element and the reference coordinates of
``ElementHex1``/``ElementHex2`` (no conversion through meshio, docs/design-notes.md), oriented so
that the Jacobian of scikit-fem's reference map is positive.
"""

from __future__ import annotations

import math

import gmsh
import numpy as np
import skfem
from scipy.spatial import cKDTree

from casemodel.case import CaseError, Geometry, MeshSpec

from .gmsh_session import gmsh_model
from .rodmesh import RodMesh
from .section import N_CHARTS, SectionGrid, chart_map, max_core_fraction, section_grid
from .tube import arclength_of, frame, invert_parameter, parameter_max, tube_map

__all__ = ["build_rod_mesh", "to_skfem", "stations", "check_buildable", "MIN_ELEMENTS_PER_COIL"]

MIN_ELEMENTS_PER_COIL = 3
"""Fewest layers per coil of a helix: with 2 (half a coil per element) the hex8 mesh has
inverted Gauss points (measured min scaled Jacobian −0.001 on the paper's rod); with 3
all Jacobians are positive for both orders (0.57 hex8, 0.84 hex27)."""


def check_buildable(geometry: Geometry, spec: MeshSpec) -> None:
    """Raise CaseError when the tube map or the O-grid cannot give a valid mesh."""
    if not geometry.straight and geometry.thickness >= 2 * geometry.radius:
        raise CaseError(
            f"[geometry] thickness = {geometry.thickness} must be below 2·radius = "
            f"{2 * geometry.radius}: the tube would cross the helix axis"
        )
    if not geometry.straight and spec.elements_per_coil < MIN_ELEMENTS_PER_COIL:
        raise CaseError(
            f"[mesh] elements_per_coil = {spec.elements_per_coil} is too few for a helix: "
            f"allowed >= {MIN_ELEMENTS_PER_COIL} (with 2 per coil the 8-node elements invert)"
        )
    if spec.core_fraction > max_core_fraction():
        raise CaseError(
            f"[mesh] core_fraction = {spec.core_fraction} puts the corners of the core block "
            f"at {spec.core_fraction * math.sqrt(2):.3g} of the section radius: allowed "
            f"<= {max_core_fraction():.4g} (corners inside 0.9 of the radius)"
        )


def _pieces(geometry: Geometry, spec: MeshSpec) -> list[tuple[float, int]]:
    """(turns, layers) of each extrusion: whole coils, then the fractional rest."""
    turns = abs(geometry.coils)
    full = int(math.floor(turns + 1e-12))
    pieces = [(1.0, spec.elements_per_coil)] * full
    rest = turns - full
    if rest > 1e-9:
        pieces.append((rest, max(1, round(spec.elements_per_coil * rest))))
    return pieces


def stations(geometry: Geometry, spec: MeshSpec) -> np.ndarray:
    """Parameter θ (rad; s in mm when straight) of the element layer interfaces, ascending."""
    per_turn = parameter_max(geometry) / abs(geometry.coils)
    out = [np.zeros(1)]
    start = 0.0
    for turns, layers in _pieces(geometry, spec):
        out.append(start + per_turn * turns * np.arange(1, layers + 1) / layers)
        start += per_turn * turns
    th = np.concatenate(out)
    th[-1] = parameter_max(geometry)  # the top face at exactly θ_max
    return th


def _gmsh_hex8(geometry: Geometry, spec: MeshSpec, grid: SectionGrid):
    """Vertex coordinates (n, 3) and hexahedra (E, 8) of gmsh's swept mesh."""
    _, _, n0, b0 = frame(np.zeros(1), geometry)
    r0 = frame(np.zeros(1), geometry)[0][0]
    n0, b0 = n0[0], b0[0]
    a, rho = grid.half_width, grid.radius
    m, k = spec.core_divisions, spec.ring_divisions
    with gmsh_model("rodmesh"):
        geo = gmsh.model.geo

        def point(u, v):
            x = r0 + u * n0 + v * b0
            return geo.addPoint(float(x[0]), float(x[1]), float(x[2]))

        centre = point(0.0, 0.0)
        corners = [(1, -1), (1, 1), (-1, 1), (-1, -1)]  # the square's corners at −45° + q·90°
        sq = [point(a * sx, a * sy) for sx, sy in corners]
        ci = [point(rho * math.cos(math.pi / 4 * (2 * q - 1)),
                    rho * math.sin(math.pi / 4 * (2 * q - 1))) for q in range(4)]
        sides = [geo.addLine(sq[q], sq[(q + 1) % 4]) for q in range(4)]
        radial = [geo.addLine(sq[q], ci[q]) for q in range(4)]
        arcs = [geo.addCircleArc(ci[q], centre, ci[(q + 1) % 4]) for q in range(4)]
        surfaces = [geo.addPlaneSurface([geo.addCurveLoop(sides)])]
        for q in range(4):
            loop = geo.addCurveLoop([sides[q], radial[(q + 1) % 4], -arcs[q], -radial[q]])
            surfaces.append(geo.addPlaneSurface([loop]))
        for curve in sides + arcs:
            geo.mesh.setTransfiniteCurve(curve, m + 1)
        for curve in radial:
            geo.mesh.setTransfiniteCurve(curve, k + 1)
        for s in surfaces:
            geo.mesh.setTransfiniteSurface(s)
            geo.mesh.setRecombine(2, s)

        current = [(2, s) for s in surfaces]
        for turns, layers in _pieces(geometry, spec):
            rise = geometry.pitch * turns
            if geometry.straight:
                out = geo.extrude(current, 0, 0, rise, numElements=[layers], recombine=True)
            else:
                angle = geometry.chirality * 2 * math.pi * turns
                out = geo.twist(current, 0, 0, 0, 0, 0, rise, 0, 0, 1, angle,
                                numElements=[layers], recombine=True)
            # per extruded surface: its top copy, then the volume, then the lateral surfaces
            current = [out[i] for i in range(len(out) - 1)
                       if out[i][0] == 2 and out[i + 1][0] == 3]
        geo.synchronize()
        gmsh.model.mesh.generate(3)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        _, hex_nodes = gmsh.model.mesh.getElementsByType(5)
    coords = coords.reshape(-1, 3)
    hex_nodes = hex_nodes.reshape(-1, 8)
    used, inverse = np.unique(hex_nodes, return_inverse=True)
    position = np.empty(int(tags.max()) + 1, dtype=np.int64)
    position[tags] = np.arange(tags.size)
    return coords[position[used]], inverse.reshape(-1, 8)


def _recognise(points: np.ndarray, geometry: Geometry, theta_st: np.ndarray,
               grid: SectionGrid):
    """Station index and section-grid vertex of each gmsh vertex (verified)."""
    th = invert_parameter(points, geometry)
    k = np.clip(np.searchsorted(theta_st, th), 1, theta_st.size - 1)
    k = np.where(np.abs(th - theta_st[k - 1]) < np.abs(th - theta_st[k]), k - 1, k)
    r, t, n, b = frame(theta_st[k], geometry)
    rel = points - r
    uv = np.stack([np.einsum("ij,ij->i", rel, n), np.einsum("ij,ij->i", rel, b)], axis=1)
    off_plane = np.abs(np.einsum("ij,ij->i", rel, t))
    dist, sec = cKDTree(grid.gmsh_uv).query(uv)
    # gmsh computes vertex positions in floating point from the screw motion: 1e-6 of the
    # section's spacing is far above rounding and far below the distance between vertices
    tol = 1e-6 * grid.spacing + 1e-9 * geometry.length
    bad = (off_plane > tol) | (dist > 0.25 * grid.spacing)
    if np.any(bad):
        raise RuntimeError(
            f"mesher: {bad.sum()} gmsh vertices are not at a station of the helix / a vertex "
            f"of the section grid (max off-plane {off_plane.max():.3g} mm, max in-plane "
            f"{dist.max():.3g} mm): gmsh's sweep is not what this module expects"
        )
    return k, sec


def _lowest_bit(mask: np.ndarray) -> np.ndarray:
    low = mask & -mask
    out = np.full(mask.shape, -1, dtype=np.int64)
    for c in range(N_CHARTS):
        out[low == (1 << c)] = c
    return out


def _offset_code(offsets: np.ndarray) -> np.ndarray:
    """(…, 3) array of 0/1 (or 0/½/1 doubled) reference offsets → one integer code."""
    o = np.rint(offsets * 2).astype(np.int64)  # 0, 1, 2
    return o[..., 0] * 9 + o[..., 1] * 3 + o[..., 2]


_CUBE = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float)


def build_rod_mesh(geometry: Geometry, spec: MeshSpec) -> RodMesh:
    """The hexahedral mesh of the natural rod (see the module docstring).

    Order 1: 8-node hexahedra; order 2: 27-node. Cells are in scikit-fem's local order
    with positive Jacobian; nodes are numbered as scikit-fem's MeshHex/MeshHex2 number
    them, so ``to_skfem(mesh).doflocs.T`` equals ``mesh.points``.
    """
    check_buildable(geometry, spec)
    grid = section_grid(geometry.thickness / 2, spec.core_fraction, spec.core_divisions,
                        spec.ring_divisions)
    theta_st = stations(geometry, spec)
    gmsh_points, hex8 = _gmsh_hex8(geometry, spec, grid)
    k_node, sec_node = _recognise(gmsh_points, geometry, theta_st, grid)

    # the chart of each element: the lowest chart that all its vertices belong to
    mask = np.bitwise_and.reduce(grid.member[sec_node[hex8]], axis=1)
    chart = _lowest_bit(mask)
    if np.any(chart < 0):
        raise RuntimeError("mesher: an element of gmsh's mesh spans no single section chart")
    logical = np.concatenate([
        grid.chart_xy[sec_node[hex8], chart[:, None]],  # (E, 8, 2)
        k_node[hex8][..., None].astype(float),
    ], axis=2)
    lo, hi = logical.min(axis=1), logical.max(axis=1)
    offsets = (logical - lo[:, None]) / (hi - lo)[:, None]

    # exact vertex positions, each through a chart it belongs to
    v_chart = _lowest_bit(grid.member[sec_node])
    vx = grid.chart_xy[sec_node, v_chart]
    vu, vv = chart_map(v_chart, vx[:, 0], vx[:, 1], grid.radius, grid.half_width)
    vtheta = theta_st[k_node]
    vpoints = tube_map(vtheta, vu, vv, geometry)

    # orientation: mirror the first logical axis where it would make the map left-handed
    code = _offset_code(offsets)
    if np.any(np.sort(code, axis=1) != _offset_code(_CUBE)[None, :]):
        raise RuntimeError("mesher: a gmsh hexahedron is not a logical box of its chart")
    slot = np.empty((hex8.shape[0], 27), dtype=np.int64)
    np.put_along_axis(slot, code, np.arange(8)[None, :].repeat(hex8.shape[0], 0), axis=1)
    corner = {c: hex8[np.arange(hex8.shape[0]), slot[:, _offset_code(np.array(c, float))]]
              for c in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]}
    e = [vpoints[corner[c]] - vpoints[corner[(0, 0, 0)]] for c in [(1, 0, 0), (0, 1, 0), (0, 0, 1)]]
    flip = np.einsum("ij,ij->i", np.cross(e[0], e[1]), e[2]) < 0

    ref1 = skfem.ElementHex1.doflocs  # (8, 3) reference coordinates of the local nodes
    ref1_e = np.where(flip[:, None, None], np.array([1, 0, 0]) + ref1 * [-1, 1, 1], ref1)
    cells8 = np.take_along_axis(hex8, np.take_along_axis(slot, _offset_code(ref1_e), 1), 1)

    base = skfem.MeshHex(np.ascontiguousarray(vpoints.T), np.ascontiguousarray(cells8.T))
    if spec.order == 1:
        points, cells = vpoints, cells8
        node_theta = vtheta
        lat = (v_chart > 0) & (vx[:, 1] == 1.0)
        node_k = k_node.astype(float)
    else:
        fine = skfem.MeshHex2.from_mesh(base)
        cells = skfem.Dofs(fine, skfem.ElementHex2()).element_dofs.T  # (E, 27)
        ref2 = skfem.ElementHex2.doflocs
        ref2_e = np.where(flip[:, None, None], np.array([1, 0, 0]) + ref2 * [-1, 1, 1], ref2)
        # (E, 27, 3) logical coordinates; the element's own bounds exactly at 0 and 1, so
        # that t = 1 (the circle) and the end stations are hit without rounding
        loc = np.where(ref2_e == 0, lo[:, None], np.where(
            ref2_e == 1, hi[:, None], 0.5 * (lo + hi)[:, None]))
        k0 = np.minimum(np.floor(loc[..., 2]).astype(np.int64), theta_st.size - 2)
        th = theta_st[k0] + (loc[..., 2] - k0) * (theta_st[k0 + 1] - theta_st[k0])
        ch = np.broadcast_to(chart[:, None], k0.shape)
        u, v = chart_map(ch.ravel(), loc[..., 0].ravel(), loc[..., 1].ravel(),
                         grid.radius, grid.half_width)
        x = tube_map(th.ravel(), u, v, geometry)
        n_nodes = fine.doflocs.shape[1]
        flat = cells.ravel()
        points = np.empty((n_nodes, 3))
        points[flat] = x
        # shared nodes are computed once per element through possibly different charts
        mismatch = np.abs(points[flat] - x).max()
        if mismatch > 1e-9 * (geometry.length + geometry.thickness):
            raise RuntimeError(f"mesher: shared nodes disagree by {mismatch:.3g} mm")
        node_theta = np.empty(n_nodes)
        node_theta[flat] = th.ravel()
        node_k = np.empty(n_nodes)
        node_k[flat] = loc[..., 2].ravel()
        lat = np.zeros(n_nodes, dtype=bool)
        lat[flat[(ch.ravel() > 0) & (loc[..., 1].ravel() == 1.0)]] = True
        uv = np.empty((n_nodes, 2))
        uv[flat] = np.stack([u, v], axis=1)
        vu, vv = uv[:, 0], uv[:, 1]

    s = arclength_of(node_theta, geometry)
    s[node_k == theta_st.size - 1] = geometry.length
    groups = {
        "bottom": np.flatnonzero(node_k == 0),
        "top": np.flatnonzero(node_k == theta_st.size - 1),
        "lateral": np.flatnonzero(lat),
        "volume": np.arange(points.shape[0]),
    }
    return RodMesh(points=points, cells=np.ascontiguousarray(cells, dtype=np.int64),
                   order=spec.order, arclength=s,
                   section=np.stack([vu, vv], axis=1), groups=groups)


def to_skfem(rod_mesh: RodMesh):
    """The scikit-fem mesh of a RodMesh: MeshHex (order 1) or MeshHex2 (order 2), with the
    RodMesh's exact node positions and numbering."""
    p = np.ascontiguousarray(rod_mesh.points.T, dtype=float)
    t = np.ascontiguousarray(rod_mesh.cells.T)
    if rod_mesh.order == 1:
        return skfem.MeshHex(p, t)
    return skfem.MeshHex2(p, t)

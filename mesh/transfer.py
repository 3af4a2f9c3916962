"""Carry a nodal field from one mesh of a rod to another mesh of the same rod.

Both meshes are parametrised by the rod's own coordinates (s, u, v) of ``RodMesh``
(arclength of the node's section, and its position in the section), a straight
cylinder of length L and radius d/2 whatever the helix. A field is interpolated
piecewise linearly over a Delaunay triangulation of the source nodes in those
coordinates, so it does not see the helix's coils: two points close in space but on
neighbouring coils are far apart in (s, u, v).

Used to start Newton on a finer mesh from a converged coarser state (mesh-convergence
studies), where a good initial guess is worth many load steps.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay


def rod_coordinates(rod_mesh, axial_scale: float) -> np.ndarray:
    """(N, 3) coordinates (s / axial_scale, u, v) of the nodes, mm (s compressed so the
    Delaunay tetrahedra are not needles along the rod)."""
    s = np.asarray(rod_mesh.arclength, dtype=float) / axial_scale
    return np.column_stack([s, np.asarray(rod_mesh.section, dtype=float)])


def _section_polygon_shrink(rod_mesh) -> float:
    """cos(π/m) for the m nodes on the rim of a section: a rim point of any mesh moved
    radially by this factor lies inside the polygon of the source's rim nodes."""
    uv = np.asarray(rod_mesh.section, dtype=float)
    r = np.hypot(uv[:, 0], uv[:, 1])
    rim = r > (1.0 - 1e-9) * r.max()
    s = np.asarray(rod_mesh.arclength)
    per_section = np.bincount(np.unique(s[rim], return_inverse=True)[1]).max()
    return float(np.cos(np.pi / per_section))


def _interpolate_chunk(source_xyz, field, points, shrink):
    """Linear interpolation of ``field`` at ``points`` over the Delaunay tetrahedra of
    ``source_xyz`` (rod coordinates), with the rim fallback of transfer_nodal_field."""
    tri = Delaunay(source_xyz)
    simplex = tri.find_simplex(points)
    outside = simplex < 0
    if outside.any():
        moved = points[outside].copy()
        moved[:, 1:] *= shrink * (1.0 - 1e-9)
        moved[:, 0] = np.clip(moved[:, 0], tri.min_bound[0], tri.max_bound[0])
        simplex[outside] = tri.find_simplex(moved)
    if (simplex < 0).any():
        raise ValueError(f"{int((simplex < 0).sum())} target nodes lie outside the source rod")
    transform = tri.transform[simplex]  # (M, 4, 3): inverse affine map and offset
    b = np.einsum("mij,mj->mi", transform[:, :3, :], points - transform[:, 3, :])
    weights = np.column_stack([b, 1.0 - b.sum(axis=1)])  # (M, 4), may be < 0 outside
    return np.einsum("mv,mvk->mk", weights, field[tri.simplices[simplex]])


def transfer_nodal_field(source_mesh, field: np.ndarray, target_mesh,
                         sections_per_chunk: int = 16) -> np.ndarray:
    """``field`` (N_source, k) at the source nodes, interpolated at the target nodes:
    (N_target, k). Exact for fields linear in (s, u, v).

    Target nodes outside the source's triangulation (rim nodes between two source rim
    nodes, where the polygon cuts the circle) take the linear extension of the
    tetrahedron found for the point moved radially inwards, so linear fields stay exact.
    The rod is cut into chunks of ``sections_per_chunk`` source sections, each
    triangulated alone: point location walks through the tetrahedra, and along a whole
    rod the walks are long (66 k nodes in one piece: 15 s; in chunks: < 1 s).
    """
    field = np.asarray(field, dtype=float)
    if field.shape[0] != source_mesh.n_nodes:
        raise ValueError(f"field has {field.shape[0]} rows, the source mesh has "
                         f"{source_mesh.n_nodes} nodes")
    s_source = np.asarray(source_mesh.arclength, dtype=float)
    s_nodes = np.unique(s_source)
    ds = float(np.median(np.diff(s_nodes))) if s_nodes.size > 1 else 1.0
    uv = np.asarray(source_mesh.section, dtype=float)
    radius = float(np.hypot(uv[:, 0], uv[:, 1]).max())
    per_section = np.count_nonzero(s_source == s_nodes[0])
    du = np.sqrt(np.pi * radius**2 / max(per_section, 1))  # node spacing in a section
    scale = ds / du if du > 0 and ds > 0 else 1.0
    source_xyz = rod_coordinates(source_mesh, scale)
    points = rod_coordinates(target_mesh, scale)
    s_target = np.asarray(target_mesh.arclength, dtype=float)
    shrink = _section_polygon_shrink(source_mesh)
    out = np.empty((points.shape[0],) + field.shape[1:])
    cuts = s_nodes[::sections_per_chunk]
    edges = np.append(cuts, np.inf)
    edges[0] = -np.inf
    for k in range(cuts.size):  # a loop over a few dozen chunks, not over elements
        query = (s_target >= edges[k]) & (s_target < edges[k + 1])
        if not query.any():
            continue
        lo = s_nodes[max(k * sections_per_chunk - 1, 0)]
        hi = s_nodes[min((k + 1) * sections_per_chunk + 1, s_nodes.size - 1)]
        keep = (s_source >= lo) & (s_source <= hi)
        out[query] = _interpolate_chunk(source_xyz[keep], field[keep], points[query], shrink)
    return out

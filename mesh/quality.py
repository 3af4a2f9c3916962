"""Mesh quality and volume, vectorised over elements and points of the reference cube.

The Jacobian J = ∂X/∂ξ of each element is that of scikit-fem's isoparametric reference
map (ElementHex1/ElementHex2 shape functions on [0, 1]³), evaluated at once for all
elements at a set of reference points. The scaled Jacobian is det J / (|J₁| |J₂| |J₃|)
with J_i the columns: 1 for a cube, ≤ 0 for an inverted point.
"""

from __future__ import annotations

import numpy as np
import skfem
from skfem.mapping import MappingIsoparametric
from skfem.quadrature import get_quadrature
from skfem.refdom import RefHex

from casemodel.case import Geometry

from .helix import to_skfem
from .rodmesh import RodMesh

__all__ = ["element_jacobians", "gauss_points", "mesh_summary"]


def _element(order: int):
    return skfem.ElementHex2() if order == 2 else skfem.ElementHex1()


def gauss_points(points_per_direction: int):
    """Tensor Gauss–Legendre rule on [0, 1]³: points (3, q) and weights (q,)."""
    return get_quadrature(RefHex, 2 * points_per_direction - 1)


def element_jacobians(rod_mesh: RodMesh, reference_points: np.ndarray):
    """det J and the scaled Jacobian, each (E, q), at reference points (3, q) of every
    element (det J in mm³ per unit reference volume)."""
    mapping = MappingIsoparametric(to_skfem(rod_mesh), _element(rod_mesh.order))
    df = mapping.DF(reference_points)  # (3, 3, E, q): df[i, j] = ∂X_i/∂ξ_j
    det = mapping.detDF(reference_points, J=df)
    col_norms = np.sqrt(np.einsum("ijeq,ijeq->jeq", df, df))
    return det, det / np.prod(col_norms, axis=0)


def mesh_summary(rod_mesh: RodMesh, geometry: Geometry, points_per_direction: int = 0) -> dict:
    """Counts, volume and Jacobian quality of a rod mesh.

    Jacobians are checked at the Gauss points of the rule the FE solver integrates with
    (3 per direction for 27-node, 2 for 8-node elements, unless points_per_direction is
    given) and, separately, at the element's own nodes (corners, mid-edges, face and body
    centres), where inverted high-order nodes show first. The volume is the Gauss sum of
    det J; the exact volume of the tube is π d²/4 · L (Pappus: the Frenet tube's volume
    element 1 − κ0 u integrates to the area because ∫u dA = 0).
    """
    ppd = points_per_direction or (3 if rod_mesh.order == 2 else 2)
    xq, wq = gauss_points(ppd)
    det_q, scaled_q = element_jacobians(rod_mesh, xq)
    nodes_ref = np.ascontiguousarray(_element(rod_mesh.order).doflocs.T)
    det_n, scaled_n = element_jacobians(rod_mesh, nodes_ref)
    volume = float(np.sum(det_q * wq))
    exact = geometry.area * geometry.length
    return {
        "order": rod_mesh.order,
        "nodes": rod_mesh.n_nodes,
        "elements": rod_mesh.n_elements,
        "dofs": 3 * rod_mesh.n_nodes,
        "gauss_points_per_direction": ppd,
        "volume": volume,
        "exact_volume": exact,
        "volume_relative_error": volume / exact - 1.0,
        "min_det_jacobian_gauss": float(det_q.min()),
        "min_scaled_jacobian_gauss": float(scaled_q.min()),
        "min_scaled_jacobian_nodes": float(scaled_n.min()),
        "min_jacobian_sign": int(min(np.sign(det_q).min(), np.sign(det_n).min())),
    }

"""The solid rod's mesh as plain arrays: what every later stage reads."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RodMesh:
    """A hexahedral mesh of the solid rod in its natural (reference) configuration.

    points     (N, 3) float, mm: reference coordinates X of the nodes.
    cells      (E, 8) or (E, 27) int: node indices per element, in scikit-fem's
               ElementHex1 / ElementHex2 local order (so ``skfem.MeshHex(points.T,
               cells.T)`` / ``MeshHex2`` map with positive Jacobians).
    order      1 or 2.
    arclength  (N,) float, mm: arclength s of the node's section, 0 at the bottom
               face, L at the top face.
    section    (N, 2) float, mm: the node's coordinates (u, v) in its cross-section,
               along the principal normal N(s) and the binormal B(s) of the natural
               helix (for the straight cylinder: along x and y).
    groups     node-index arrays: 'bottom' (s = 0), 'top' (s = L), 'lateral'
               (|(u, v)| = d/2), and 'volume' (all nodes).

    Meshes from ``mesh.helix.build_rod_mesh`` number their nodes as scikit-fem numbers
    the dofs of the same mesh (vertices first), so ``mesh.helix.to_skfem(m).doflocs.T``
    equals ``points`` and ``Dofs(...).element_dofs.T`` equals ``cells``.
    """

    points: np.ndarray
    cells: np.ndarray
    order: int
    arclength: np.ndarray
    section: np.ndarray
    groups: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return self.points.shape[0]

    @property
    def n_elements(self) -> int:
        return self.cells.shape[0]

"""Clamp loads from the pointwise first Piola–Kirchhoff traction on a face (diagnostic).

The mandrel bonded to a clamp face exerts on the rod the traction t = P·N per unit
reference area (N the outward unit normal of the reference face, P the first
Piola–Kirchhoff stress of the condensed mixed energy, including the element pressure
p_h). Integrated over the reference face,

    T_face = ∫ (P·N)_z dA,      M_face = ∫ (x × P·N)_z dA     (x = X + u, current),

are the axial force (N) and the moment about the helix axis (N·mm) of docs/outputs.md.
On a clamp face this converges slowly: the stress is singular along the edge where the
bonded face meets the free lateral surface, and P·N is evaluated on that edge (measured
on helices: 4–260 % from the reactions at usable meshes, see solver/tractions.py, which
writes a measure that converges). Kept as a diagnostic and for interior sections.

Face quadrature: the element's own shape functions (scikit-fem's reference element) at
a tensor Gauss–Legendre rule on each reference face, vectorised over all the faces of a
clamp. The deformation gradient uses the element's 3D gradient at the face points, and
p_h = q(ξ)ᵀ p_e with the element's condensed pressure coefficients p_e = K M_e⁻¹ g_e
(solver.material), evaluated from the volume quadrature as the energy does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver import assembly as asm
from solver import material as mat

__all__ = ["ClampFaces", "clamp_faces", "element_pressure_coefficients", "face_loads",
           "section_faces"]

# Gauss points per direction on a face: 4 integrates degree 7 exactly, above the degree
# of P·N·dA on an undistorted hex27 face (stress of degree ~2 times an area of degree 2
# plus the lever arm); the traction is not polynomial on a curved, deformed face, and 4
# vs 6 points changed the loads of the test meshes by < 1e-6 relative.
FACE_POINTS = 4


@dataclass(frozen=True)
class ClampFaces:
    """The element faces of one clamp and the reference data to integrate on them.

    elements   (F,) element index of each face.
    phi        (F, Qf, A) shape functions at the face quadrature points.
    grad       (F, Qf, A, 3) their reference gradients dN/dX, 1/mm.
    area       (F, Qf, 3) outward reference area vectors N dA (weights included), mm².
    modes      (F, Qf, P) element pressure modes at the face points.
    """

    elements: np.ndarray
    phi: np.ndarray
    grad: np.ndarray
    area: np.ndarray
    modes: np.ndarray

    @property
    def reference_area(self) -> float:
        """Reference area of the clamp face, mm² (π d²/4 up to the mesh's error)."""
        return float(np.linalg.norm(self.area, axis=-1).sum())


def _element(order: int):
    import skfem

    return {1: skfem.ElementHex1, 2: skfem.ElementHex2}[order]()


def _face_rule(axis: int, value: float, npts: int):
    """Parent points (3, Qf) on the face ξ_axis = value of [0, 1]³, and weights (Qf,)."""
    g, w = np.polynomial.legendre.leggauss(npts)
    g, w = (g + 1) / 2, w / 2
    b, c = (axis + 1) % 3, (axis + 2) % 3
    pts = np.empty((3, npts * npts))
    pts[axis] = value
    pts[b] = np.repeat(g, npts)
    pts[c] = np.tile(g, npts)
    return pts, np.repeat(w, npts) * np.tile(w, npts)


def clamp_faces(rod_mesh, group: str, npts: int = FACE_POINTS) -> ClampFaces:
    """The faces of ``rod_mesh``'s elements whose nodes all lie in the node group
    ``group`` ('bottom' or 'top'), with their quadrature data (built once per mesh)."""
    in_group = np.zeros(rod_mesh.n_nodes, dtype=bool)
    in_group[np.asarray(rod_mesh.groups[group])] = True
    return _faces_on(rod_mesh, in_group, np.ones(rod_mesh.n_elements, dtype=bool), npts,
                     f"the node group '{group}'")


def section_faces(rod_mesh, s: float, npts: int = FACE_POINTS) -> ClampFaces:
    """The faces of the cross-section at the element interface nearest arclength s (mm),
    taken on the elements below it, so that the outward normal points to increasing s:
    ∫ P·N dA over them is the load that the part of the rod above the section exerts on
    the part below, which at equilibrium equals the top mandrel's load (the lateral
    surface is traction-free). A check of the clamp loads away from the clamps."""
    arc = np.asarray(rod_mesh.arclength, dtype=float)
    cells = np.asarray(rod_mesh.cells, dtype=np.int64)
    lo, hi = arc[cells].min(axis=1), arc[cells].max(axis=1)
    interfaces = np.unique(hi)
    station = interfaces[np.argmin(np.abs(interfaces - s))]
    tol = 1e-9 * max(float(arc.max()), 1.0)
    on = np.abs(arc - station) <= tol
    below = np.abs(hi - station) <= tol
    below &= lo < station - tol
    return _faces_on(rod_mesh, on, below, npts, f"the section s = {station:.6g} mm")


def _faces_on(rod_mesh, node_mask, element_mask, npts: int, what: str) -> ClampFaces:
    """Faces of the elements in element_mask whose nodes all satisfy node_mask."""
    element = _element(rod_mesh.order)
    ref = element.doflocs  # (A, 3) reference coordinates of the local nodes, in [0, 1]³
    points = np.asarray(rod_mesh.points, dtype=float)
    cells = np.asarray(rod_mesh.cells, dtype=np.int64)
    in_group = node_mask
    parts = []
    for axis in range(3):
        for value in (0.0, 1.0):
            local = np.flatnonzero(ref[:, axis] == value)
            elems = np.flatnonzero(in_group[cells[:, local]].all(axis=1) & element_mask)
            if elems.size == 0:
                continue
            X, w = _face_rule(axis, value, npts)
            na = ref.shape[0]
            phi = np.stack([element.lbasis(X, a)[0] for a in range(na)], axis=-1)  # (Qf, A)
            dphi = np.stack([element.lbasis(X, a)[1] for a in range(na)], axis=-1)  # (3,Qf,A)
            Xe = points[cells[elems]]  # (F, A, 3)
            jac = np.einsum("faI,jqa->fqIj", Xe, dphi)  # dX_I/dξ_j, (F, Qf, 3, 3)
            det = np.linalg.det(jac)
            jinv = np.linalg.inv(jac)
            grad = np.einsum("jqa,fqjI->fqaI", dphi, jinv)  # dN_a/dX_I
            b, c = (axis + 1) % 3, (axis + 2) % 3
            # cof(dX/dξ)·e_axis = ∂X/∂ξ_b × ∂X/∂ξ_c points to increasing ξ_axis when the
            # map is right-handed; sign(det) corrects left-handed maps, the face value the
            # direction (ξ_axis = 0 faces point to decreasing ξ_axis).
            normal = np.cross(jac[..., :, b], jac[..., :, c])
            normal *= (np.sign(det) * (1.0 if value == 1.0 else -1.0))[..., None]
            parts.append((elems, np.broadcast_to(phi, (elems.size,) + phi.shape), grad,
                          normal * w[None, :, None],
                          mat.pressure_modes(X, rod_mesh.order)))
    if not parts:
        raise ValueError(f"no element face lies in {what}")
    nqs = {p[1].shape[1] for p in parts}
    assert len(nqs) == 1  # one rule for every face
    return ClampFaces(
        elements=np.concatenate([p[0] for p in parts]),
        phi=np.concatenate([p[1] for p in parts]),
        grad=np.concatenate([p[2] for p in parts]),
        area=np.concatenate([p[3] for p in parts]),
        modes=np.concatenate([np.broadcast_to(p[4], (p[0].size,) + p[4].shape)
                              for p in parts]),
    )


def element_pressure_coefficients(fe_model, x: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """p_e = K M_e⁻¹ ∫ q (J − 1) dV for the given elements, (F, P) MPa (solver.material)."""
    a = fe_model.assembly
    ue = a.gather(np.asarray(x, dtype=float))[elements]
    H = asm.deformation_gradient(a.grad[elements], ue)
    jm1 = mat.det_minus_one(H)
    g = np.einsum("qp,eq->ep", fe_model.modes, jm1 * a.dV[elements])
    return fe_model.law.bulk_modulus * np.einsum("epr,er->ep", fe_model.mass_inv[elements], g)


def face_loads(fe_model, faces: ClampFaces, x: np.ndarray) -> tuple[float, float]:
    """(M, T): moment about the z axis (N·mm) and axial force (N) of the traction P·N that
    the clamp exerts on the rod over ``faces``, at the dof vector x (mm)."""
    x = np.asarray(x, dtype=float)
    cells = fe_model.assembly.cells[faces.elements]  # (F, A)
    ue = x.reshape(-1, 3)[cells]  # (F, A, 3)
    H = np.einsum("fai,fqaJ->fqiJ", ue, faces.grad)
    F = H + np.eye(3)
    J = 1.0 + mat.det_minus_one(H)
    Finv = asm.inverse_3x3(F, J)
    pe = element_pressure_coefficients(fe_model, x, faces.elements)
    ph = np.einsum("fqp,fp->fq", faces.modes, pe)  # condensed pressure at the face points
    P = mat.isochoric_stress(F, J, Finv, fe_model.law.shear_modulus)
    P = P + (ph * J)[..., None, None] * np.swapaxes(Finv, -1, -2)
    t = np.einsum("fqiJ,fqJ->fqi", P, faces.area)  # traction × dA, N
    pos = fe_model.reference[cells] + ue  # current node positions
    xq = np.einsum("fqa,fai->fqi", faces.phi, pos)  # current face points, mm
    torque = float(np.sum(xq[..., 0] * t[..., 1] - xq[..., 1] * t[..., 0]))
    return torque, float(t[..., 2].sum())

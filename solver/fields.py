"""Post-processed fields of the FE rod for VTU output: J, pressure, von Mises stress.

Per cell: the reference-volume average over the element's quadrature points of
  J          det F (1 for an isochoric state; the mixed formulation lets it deviate by
             about p/K, e.g. 5e-4 at p = μ with K = 2000 μ),
  pressure   −tr σ / 3, MPa (positive in compression), with σ = P Fᵀ / J the Cauchy
             stress of the condensed mixed energy (so it includes the element pressure
             p_h, not K(J − 1) at the point),
  von_mises  sqrt(3/2 s:s), s = σ − tr σ/3 I, MPa.
Per node: the same three averaged over the cells that share the node, weighted by cell
volume (a smooth field for plotting, not a superconvergent recovery), and the nodal
displacement u, mm. Plain numpy arrays keyed by name; the writer decides the format.
The cell fields come from the compiled ``solver.stress_kernel`` for a model with the
'numba' kernel (0.13 s → ~0.01 s a frame on the default mesh), else from numpy.
"""

from __future__ import annotations

import numpy as np

from solver import assembly as asm
from solver import material as mat

__all__ = ["element_fields", "stress_measures"]


def stress_measures(F: np.ndarray, J: np.ndarray, ph: np.ndarray, mu: float):
    """Cauchy pressure −tr σ/3 and von Mises stress, MPa, at deformation gradients F
    (..., 3, 3) with J = det F and condensed pressure p_h (...,)."""
    Finv = asm.inverse_3x3(F, J)
    P = mat.isochoric_stress(F, J, Finv, mu) + (ph * J)[..., None, None] * np.swapaxes(Finv,
                                                                                       -1, -2)
    sigma = np.einsum("...iJ,...kJ->...ik", P, F) / J[..., None, None]
    mean = np.einsum("...ii->...", sigma) / 3.0
    dev = sigma - mean[..., None, None] * np.eye(3)
    von_mises = np.sqrt(1.5 * np.einsum("...ij,...ij->...", dev, dev))
    return -mean, von_mises


def element_fields(rod, x: np.ndarray) -> dict:
    """{'point': {...}, 'cell': {...}} fields of ``solver.hyperelastic.FERod`` at dofs x."""
    a = rod.assembly
    if getattr(rod, "kernel", "numpy") == "numba":
        from solver.stress_kernel import cell_fields

        cell = cell_fields(rod, x)
    else:
        cell = _cell_fields_numpy(rod, x)
    vol = a.dV.sum(axis=1)
    cells = a.cells
    weight = np.bincount(cells.ravel(), weights=np.repeat(vol, cells.shape[1]),
                         minlength=a.n_nodes)
    point = {"displacement": np.asarray(x).reshape(-1, 3).copy()}
    for name, values in cell.items():
        w = np.repeat(values * vol, cells.shape[1])
        point[name] = np.bincount(cells.ravel(), weights=w, minlength=a.n_nodes) / weight
    return {"point": point, "cell": cell}


def _cell_fields_numpy(rod, x: np.ndarray) -> dict:
    """The cell fields in numpy, in chunks of elements (the reference of
    solver.stress_kernel.cell_fields)."""
    a = rod.assembly
    ue = a.gather(x)
    cell = {k: np.empty(a.n_elements) for k in ("J", "pressure", "von_mises")}
    for sl in a.chunks():
        grad, dV = a.grad[sl], a.dV[sl]
        H = asm.deformation_gradient(grad, ue[sl])
        jm1 = mat.det_minus_one(H)
        J = 1.0 + jm1
        g = np.einsum("qp,eq->ep", rod.modes, jm1 * dV)
        ph = rod.law.bulk_modulus * (np.einsum("epr,er->ep", rod.mass_inv[sl], g) @ rod.modes.T)
        with np.errstate(invalid="ignore", divide="ignore"):
            p, vm = stress_measures(H + np.eye(3), J, ph, rod.law.shear_modulus)
        vol = dV.sum(axis=1)
        cell["J"][sl] = (J * dV).sum(axis=1) / vol
        cell["pressure"][sl] = (p * dV).sum(axis=1) / vol
        cell["von_mises"][sl] = (vm * dV).sum(axis=1) / vol
    return cell

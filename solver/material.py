"""Neo-Hookean elastomer, total Lagrangian, with a locking-free volumetric part.

The stored energy of the discretised rod (one formulation for every Poisson ratio ν)::

    Π(u) = Σ_e [ ∫_e W_iso(F) dV  +  (K/2) ∫_e (Π_h(J − 1))² dV ]

    W_iso(F) = μ/2 (J^{-2/3} I1 − 3),   I1 = F:F,   J = det F,   F = I + Grad u,

with μ = E / (2(1 + ν)) and K = E / (3(1 − 2ν)) (K = bulk_ratio·μ for ν = 0.5; see
``casemodel.case.Material``). Π_h is the L2 projection, element by element and in the
reference configuration, onto a discontinuous pressure space: P1 per element for
27-node hexahedra (the 4 modes 1, ξ, η, ζ of the parent coordinates) and P0 for 8-node
hexahedra. This is the perturbed-Lagrangian mixed (u, p) element with the pressure
condensed element by element: with the element pressure modes q(ξ) (P of them),

    M_e = ∫_e q qᵀ dV,   g_e = ∫_e q (J − 1) dV,   ∫_e (Π_h(J − 1))² dV = g_eᵀ M_e⁻¹ g_e,

and the condensed pressure is p_h = qᵀ p_e with p_e = K M_e⁻¹ g_e (MPa, positive in
tension: the Cauchy mean stress is p_h plus the isochoric part's, which is traceless).
Π is a true potential energy, so its gradient (nodal internal forces, N) and Hessian
(tangent stiffness, N/mm) below are exact:

    δΠ  = Σ_e ∫_e (P_iso + p_h J F⁻ᵀ) : Grad δu dV
    δ²Π = Σ_e ∫_e Grad δu : (A_iso + p_h ∂²J/∂F²) : Grad Δu dV + K b_eᵀ M_e⁻¹ b_e

with b_e = ∫_e q J F⁻ᵀ : Grad(·) dV (a rank-P element term). The projection relaxes the
incompressibility constraint from one per quadrature point (27 per hex27: locking) to
P per element, which is the inf-sup-stable Q2/P1 pair as K/μ → ∞.

This module holds the pointwise kinematics and constitutive functions (on arrays of
deformation gradients of shape (..., 3, 3)) and the element pressure-space algebra.
Fourth-order tangents are indexed [i, J, k, L] = ∂P_iJ / ∂F_kL. Units: MPa for stresses
and moduli, MPa·mm³ = N·mm for energies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "NeoHookean",
    "det_minus_one",
    "isochoric_energy",
    "isochoric_stress",
    "isochoric_tangent",
    "jacobian_hessian",
    "pressure_modes",
]


@dataclass(frozen=True)
class NeoHookean:
    """Material constants of the condensed mixed neo-Hookean energy, MPa.

    shear_modulus μ multiplies the isochoric part, bulk_modulus K the projected
    volumetric penalty. Build it from the case with :meth:`from_material`.
    """

    shear_modulus: float
    bulk_modulus: float

    @classmethod
    def from_material(cls, material) -> NeoHookean:
        """From a ``casemodel.case.Material`` (E, ν, bulk_ratio)."""
        return cls(float(material.shear_modulus), float(material.bulk_modulus))


def det_minus_one(H: np.ndarray) -> np.ndarray:
    """det(I + H) − 1 for displacement gradients H (..., 3, 3), without cancellation.

    Expanding det(I + H) = 1 + tr H + ½[(tr H)² − tr(H²)] + det H avoids forming
    det F ≈ 1 and subtracting 1, so J − 1 (which K ≈ 10⁴ MPa turns into the pressure)
    keeps its relative accuracy at small strains. Measured effect on Newton's residual
    floor (benchmarks/newton.py floor, 3-coil rod, K = 5000 μ, 1/64 turn): none, both
    this and det(F) − 1 reach ~1e-12 N; it matters only for strains below ~1e-8.
    """
    tr = np.einsum("...ii->...", H)
    tr_h2 = np.einsum("...ij,...ji->...", H, H)
    return tr + 0.5 * (tr * tr - tr_h2) + np.linalg.det(H)


def isochoric_energy(F: np.ndarray, J: np.ndarray, mu: float) -> np.ndarray:
    """W_iso = μ/2 (J^{-2/3} I1 − 3), MPa, at each deformation gradient (..., 3, 3)."""
    i1 = np.einsum("...ij,...ij->...", F, F)
    return 0.5 * mu * (J ** (-2.0 / 3.0) * i1 - 3.0)


def isochoric_stress(F: np.ndarray, J: np.ndarray, Finv: np.ndarray, mu: float) -> np.ndarray:
    """First Piola–Kirchhoff stress of W_iso, P = μ J^{-2/3} (F − I1/3 F⁻ᵀ), MPa."""
    i1 = np.einsum("...ij,...ij->...", F, F)
    a = mu * J ** (-2.0 / 3.0)
    FinvT = np.swapaxes(Finv, -1, -2)
    return a[..., None, None] * (F - (i1 / 3.0)[..., None, None] * FinvT)


def isochoric_tangent(F: np.ndarray, J: np.ndarray, Finv: np.ndarray, mu: float) -> np.ndarray:
    """∂P_iJ/∂F_kL of W_iso, shape (..., 3, 3, 3, 3), MPa.

    μ J^{-2/3} [δ_ik δ_JL − 2/3 (F_iJ F⁻ᵀ_kL + F⁻ᵀ_iJ F_kL) + 2/9 I1 F⁻ᵀ_iJ F⁻ᵀ_kL
    + I1/3 F⁻¹_Jk F⁻¹_Li].
    """
    i1 = np.einsum("...ij,...ij->...", F, F)
    a = (mu * J ** (-2.0 / 3.0))[..., None, None, None, None]
    c = i1[..., None, None, None, None]
    FinvT = np.swapaxes(Finv, -1, -2)
    eye = np.eye(3)
    out = np.einsum("ik,JL->iJkL", eye, eye) + np.zeros_like(c)
    out = out - (2.0 / 3.0) * (
        np.einsum("...iJ,...kL->...iJkL", F, FinvT) + np.einsum("...iJ,...kL->...iJkL", FinvT, F)
    )
    out += (2.0 / 9.0) * c * np.einsum("...iJ,...kL->...iJkL", FinvT, FinvT)
    out += (c / 3.0) * np.einsum("...Jk,...Li->...iJkL", Finv, Finv)
    return a * out


def jacobian_hessian(J: np.ndarray, Finv: np.ndarray) -> np.ndarray:
    """∂²J/∂F_iJ∂F_kL = J (F⁻ᵀ_iJ F⁻ᵀ_kL − F⁻¹_Jk F⁻¹_Li), shape (..., 3, 3, 3, 3)."""
    FinvT = np.swapaxes(Finv, -1, -2)
    out = np.einsum("...iJ,...kL->...iJkL", FinvT, FinvT) - np.einsum(
        "...Jk,...Li->...iJkL", Finv, Finv
    )
    return J[..., None, None, None, None] * out


def pressure_modes(parent_points: np.ndarray, order: int) -> np.ndarray:
    """Element pressure modes at parent points, shape (Q, P).

    parent_points (3, Q) in scikit-fem's reference hexahedron [0, 1]³. order 2 (hex27):
    P1 modes 1, ξ, η, ζ with ξ = 2X − 1 centred, so the mass matrix is well conditioned;
    order 1 (hex8): the single P0 mode 1.
    """
    q = np.ones((parent_points.shape[1], 1))
    if order == 2:
        q = np.hstack([q, (2.0 * parent_points - 1.0).T])
    elif order != 1:
        raise ValueError(f"element order {order}: allowed 1 or 2")
    return q

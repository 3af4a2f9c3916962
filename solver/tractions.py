"""Clamp loads from the first Piola–Kirchhoff stress: the traction on the cross-sections
near each clamp, averaged with a smooth weight (an equivalent-domain integral).

Why not the traction on the clamp face itself. ∫ P·N dA over the bonded face
(solver.face_traction) evaluates the stress on the edge where that face meets the free
lateral surface, where the elastic stress is singular; it converges slowly (measured at
(n0, 0.82 L): 26 % off the reactions in T and 260 % in M on the ci mesh, tens of % on
the paper's mesh). Equilibrium gives the same axial force and moment on every
cross-section (the lateral surface is traction-free), so the loads are read instead from
the sections of a band next to the clamp, weighted by w′(s):

    T_w = ∫_V (P ∇w)·e_z dV,      M_w = ∫_V (x × P ∇w)·e_z dV,

with w(s) = 1 on the clamp face, 0 beyond the band, x = X + u (current). These are the
virtual works of P on the test fields w e_z and w e_z × x, i.e. the weak form's
"reaction" for those fields: with w ≡ 1 on the clamp and by the divergence theorem they
are exactly the clamp's force and moment for any equilibrated stress (for the moment
the part w P : (e_z× F) vanishes pointwise because P Fᵀ is symmetric). On the discrete
solution the difference from the nodal reactions is

    T_w − T_reaction = ∫ P_h : ∇((w − I_h w) e_z) dV       (free residual = 0),

the residual of the discrete equilibrium tested with the part of w outside the element
space: it is a stress-based measure that converges like the energy (the product of
the stress error and the interpolation error of w), not a copy of the reactions. A w
inside the element space would give the reactions to round-off: the "reaction of the
first element layer" (w = the shape functions of the face nodes) *is* the consistent
nodal reaction, so it cannot be used as an independent check. For the moment the test
field w e_z × x is a product of two element fields, so M_w also carries the moment
imbalance of the discrete stress, O(h²) times the bending stresses (measured: the
larger of the two differences on helices).

The weight. w = f(t), t = (s − (L − ℓ))/ℓ on the top band (t = (ℓ − s)/ℓ at the bottom),
f(t) = t³(10 − 15t + 6t²) (quintic smoothstep) on 27-node elements: w is C² and w′
vanishes to second order at both ends of the band, so the singular edge at the clamp
and the start of the band carry little weight; f′ is a polynomial of degree 4 in the
element's axial coordinate, which the element's own Gauss rule (degree 5) integrates
exactly on straight elements (the homogeneous-deformation test is exact to round-off).
On 8-node elements (Gauss degree 3) the cubic smoothstep 3t² − 2t³ keeps that
exactness (w C¹). ℓ = L/2: the two
bands do not overlap, and the interpolation error of w shrinks with ℓ (measured on the
ci rod: ℓ = one coil 2e-4 in T, L/2 8e-5; the moment's part hardly depends on ℓ).
s is interpolated from the nodal arclength by the shape functions (linear in the axial
parent coordinate of each element).

Cost: P at every volume quadrature point (both bands cover the rod) once per state: with
the compiled kernel (``solver.stress_kernel``, a model with kernel 'numba') ~0.01 s on
the default mesh, with numpy (in chunks of elements) 0.23 s. The face data and band
weights are built once per mesh and cached on the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver import assembly as asm
from solver import material as mat
from solver.face_traction import (
    ClampFaces,
    clamp_faces,
    element_pressure_coefficients,
    face_loads,
    section_faces,
)

__all__ = ["BAND_FRACTION", "ClampBand", "ClampFaces", "band_loads", "clamp_band",
           "clamp_faces", "clamp_traction_loads", "face_loads", "quadrature_stress",
           "section_faces"]

BAND_FRACTION = 0.5
"""Band length ℓ over the rod length L (module docstring)."""


@dataclass(frozen=True)
class ClampBand:
    """The elements of one clamp's band and its weight gradient at their quadrature points.

    elements   (B,) element indices (those where w′ ≠ 0 somewhere).
    phi        (Q, A) shape functions at the quadrature points (for x at those points).
    dw         (B, Q, 3) ∇w times the quadrature weight and Jacobian (∇w dV), mm².
    length     band length ℓ, mm.
    """

    elements: np.ndarray
    phi: np.ndarray
    dw: np.ndarray
    length: float


def _smoothstep_slope(t: np.ndarray, order: int) -> np.ndarray:
    """f′(t) on [0, 1], 0 outside: the quintic smoothstep t³(10 − 15t + 6t²) for
    27-node elements, the cubic 3t² − 2t³ for 8-node ones (f′ of degree 2: their
    2-point Gauss rule, exact to degree 3, must integrate f′ times a linear x)."""
    tc = np.clip(t, 0.0, 1.0)
    if order == 1:
        return 6.0 * tc * (1.0 - tc)
    return 30.0 * tc**2 * (1.0 - tc) ** 2


def _shape_values(order: int, parent: np.ndarray) -> np.ndarray:
    """(Q, A) shape functions of the element of ``order`` at parent points (3, Q)."""
    import skfem

    element = {1: skfem.ElementHex1, 2: skfem.ElementHex2}[order]()
    return np.stack([element.lbasis(parent, a)[0] for a in range(element.doflocs.shape[0])],
                    axis=-1)


def clamp_band(fe_model, end: str, fraction: float = BAND_FRACTION) -> ClampBand:
    """The band of ``fe_model``'s rod next to the clamp ``end`` ('top' or 'bottom'),
    ℓ = fraction·L long, with w = 1 on that clamp face (module docstring)."""
    if end not in ("top", "bottom"):
        raise ValueError(f"clamp '{end}': allowed 'top', 'bottom'")
    a = fe_model.assembly
    s = np.asarray(fe_model.rod_mesh.arclength, dtype=float)
    length = float(s.max())
    ell = fraction * length
    t_nodes = (s - (length - ell)) / ell if end == "top" else (ell - s) / ell
    t_cell = t_nodes[a.cells]  # (E, A)
    elements = np.flatnonzero(((t_cell > 0) & (t_cell.min(axis=1, keepdims=True) < 1))
                              .any(axis=1))
    phi = _shape_values(a.order, a.parent)
    t_q = np.einsum("qa,ea->eq", phi, t_cell[elements])
    grad_t = np.einsum("eqaJ,ea->eqJ", a.grad[elements], t_cell[elements])
    dw = (_smoothstep_slope(t_q, a.order) * a.dV[elements])[..., None] * grad_t
    keep = np.abs(dw).sum(axis=(1, 2)) > 0
    return ClampBand(elements[keep], phi, dw[keep], ell)


def quadrature_stress(fe_model, x: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """First Piola–Kirchhoff stress (B, Q, 3, 3), MPa, of the condensed mixed energy at
    the volume quadrature points of ``elements``: P = μJ^{-2/3}(F − I1/3 F⁻ᵀ) + p_h J F⁻ᵀ
    with the element pressure p_h (the stress whose work the nodal forces are)."""
    a = fe_model.assembly
    ue = a.gather(np.asarray(x, dtype=float))[elements]
    H = asm.deformation_gradient(a.grad[elements], ue)
    J = 1.0 + mat.det_minus_one(H)
    F = H + np.eye(3)
    Finv = asm.inverse_3x3(F, J)
    pe = element_pressure_coefficients(fe_model, x, elements)
    ph = pe @ fe_model.modes.T  # (B, Q)
    P = mat.isochoric_stress(F, J, Finv, fe_model.law.shear_modulus)
    return P + (ph * J)[..., None, None] * np.swapaxes(Finv, -1, -2)


def band_loads(fe_model, band: ClampBand, x: np.ndarray) -> tuple[float, float]:
    """(M_w, T_w): moment about the z axis (N·mm) and axial force (N) that the clamp of
    ``band`` exerts on the rod, from the stress at dofs x (mm), module docstring."""
    x = np.asarray(x, dtype=float)
    if getattr(fe_model, "kernel", "numpy") == "numba":
        from solver.stress_kernel import band_element_loads

        torque_e, tension_e = band_element_loads(fe_model, band, x)
        return float(torque_e.sum()), float(tension_e.sum())
    a = fe_model.assembly
    torque = tension = 0.0
    for start in range(0, band.elements.size, a.chunk):
        part = slice(start, start + a.chunk)
        elems = band.elements[part]
        P = quadrature_stress(fe_model, x, elems)
        flux = np.einsum("eqiJ,eqJ->eqi", P, band.dw[part])  # P ∇w dV, N
        pos = fe_model.reference[a.cells[elems]] + x.reshape(-1, 3)[a.cells[elems]]
        xq = np.einsum("qa,eai->eqi", band.phi, pos)  # current quadrature points, mm
        torque += float(np.sum(xq[..., 0] * flux[..., 1] - xq[..., 1] * flux[..., 0]))
        tension += float(flux[..., 2].sum())
    return torque, tension


def _cached(fe_model) -> dict:
    # the band weights and face data depend on the mesh only: built once, kept on the
    # model (a model refusing attributes rebuilds them on each call)
    cache = getattr(fe_model, "_traction_data", None)
    if cache is None:
        cache = {"band": {e: clamp_band(fe_model, e) for e in ("bottom", "top")},
                 "face": {e: clamp_faces(fe_model.rod_mesh, e) for e in ("bottom", "top")}}
        try:
            fe_model._traction_data = cache
        except AttributeError:
            pass
    return cache


def clamp_traction_loads(fe_model, x: np.ndarray) -> dict[str, float]:
    """Clamp loads from the stress at the dof vector x (mm) of ``fe_model``
    (``solver.hyperelastic.FERod``), signs of docs/outputs.md (the mandrel on the rod).

    ``torque_traction``, ``tension_traction``: top clamp, from the band integral
    (module docstring), N·mm about +z and N along +z — what history.csv records;
    ``torque_traction_bottom``, ``tension_traction_bottom``: the same at the bottom
    (≈ −top at equilibrium); ``torque_face``, ``tension_face`` (and ``*_face_bottom``):
    the pointwise ∫ P·N dA over the clamp faces (solver.face_traction), a diagnostic.
    """
    data = _cached(fe_model)
    mt, tt = band_loads(fe_model, data["band"]["top"], x)
    mb, tb = band_loads(fe_model, data["band"]["bottom"], x)
    ft, fz = face_loads(fe_model, data["face"]["top"], x)
    fbt, fbz = face_loads(fe_model, data["face"]["bottom"], x)
    return {"torque_traction": mt, "tension_traction": tt,
            "torque_traction_bottom": mb, "tension_traction_bottom": tb,
            "torque_face": ft, "tension_face": fz,
            "torque_face_bottom": fbt, "tension_face_bottom": fbz}

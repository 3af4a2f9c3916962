"""The compiled stress of the FE rod at its quadrature points, for what a converged state
writes besides Newton: the clamp loads from the band integral (``solver.tractions``) and
the cell fields of its VTU frame (``solver.fields``).

Both evaluate the first Piola–Kirchhoff stress of the condensed mixed energy at every
volume quadrature point of the rod (the two clamp bands cover it),

    P = μ J^{-2/3} (F − I1/3 F⁻ᵀ) + p_h J F⁻ᵀ,    p_h = qᵀ K M⁻¹ ∫ q (J − 1) dV,

once per state. In numpy that is a chain of batched einsums over (E, Q, 3, 3) arrays:
0.23 s for the band loads and 0.13 s for the fields on the default mesh (2 736 hex27),
~0.4 s a state, as much as a Newton iteration's factorisation (benchmarks/step_output.py).
Here one pass per element computes it in registers. The numpy functions stay the
reference the tests compare these with (``solver.tractions.quadrature_stress``,
``solver.fields.element_fields`` with a 'numpy' model).

Each element writes its own entries of a per-element output array; the sums over
elements are numpy's, after the parallel loop, so the result does not depend on the
number of threads.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from solver.fused_kernel import SCHEDULE_CHUNK, kernel_threads_in_use

__all__ = ["band_element_loads", "cell_fields"]

_FASTMATH = {"reassoc", "contract"}  # as solver.fused_kernel: no finite-math assumption


@njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _element_stress(ue, G, dV, modes, minv, mu, bulk, P, Jq, H):
    """P (Q, 3, 3) MPa, J (Q,) and the displacement gradient H = F − I (Q, 3, 3) of one
    element; ue (A, 3) mm, G (A, 3·Q) dN_a/dX_J at point q in G[a, J·Q + q], dV (Q,),
    modes (Q, P), minv (P, P) as in solver.fused_kernel._element."""
    na = G.shape[0]
    nq = dV.shape[0]
    npm = modes.shape[1]
    for q in range(nq):
        for i in range(3):
            for J in range(3):
                H[q, i, J] = 0.0
    for a in range(na):
        for i in range(3):
            u = ue[a, i]
            for J in range(3):
                g_row = G[a, J * nq:(J + 1) * nq]
                for q in range(nq):
                    H[q, i, J] += u * g_row[q]
    jm1 = np.empty(nq)
    for q in range(nq):
        h00, h01, h02 = H[q, 0, 0], H[q, 0, 1], H[q, 0, 2]
        h10, h11, h12 = H[q, 1, 0], H[q, 1, 1], H[q, 1, 2]
        h20, h21, h22 = H[q, 2, 0], H[q, 2, 1], H[q, 2, 2]
        # J − 1 without cancellation (solver.material.det_minus_one)
        tr = h00 + h11 + h22
        tr_h2 = h00 * h00 + h11 * h11 + h22 * h22 + 2.0 * (h01 * h10 + h02 * h20 + h12 * h21)
        det_h = (h00 * (h11 * h22 - h12 * h21) - h01 * (h10 * h22 - h12 * h20)
                 + h02 * (h10 * h21 - h11 * h20))
        jm1[q] = tr + 0.5 * (tr * tr - tr_h2) + det_h
        Jq[q] = 1.0 + jm1[q]
    gp = np.zeros(npm)
    for q in range(nq):
        for p in range(npm):
            gp[p] += modes[q, p] * jm1[q] * dV[q]
    pe = np.zeros(npm)
    for p in range(npm):
        for r in range(npm):
            pe[p] += bulk * minv[p, r] * gp[r]
    for q in range(nq):
        f00, f01, f02 = H[q, 0, 0] + 1.0, H[q, 0, 1], H[q, 0, 2]
        f10, f11, f12 = H[q, 1, 0], H[q, 1, 1] + 1.0, H[q, 1, 2]
        f20, f21, f22 = H[q, 2, 0], H[q, 2, 1], H[q, 2, 2] + 1.0
        j = Jq[q]
        # F⁻ᵀ = cof(F) / J
        c00 = (f11 * f22 - f12 * f21) / j
        c01 = (f12 * f20 - f10 * f22) / j
        c02 = (f10 * f21 - f11 * f20) / j
        c10 = (f02 * f21 - f01 * f22) / j
        c11 = (f00 * f22 - f02 * f20) / j
        c12 = (f01 * f20 - f00 * f21) / j
        c20 = (f01 * f12 - f02 * f11) / j
        c21 = (f02 * f10 - f00 * f12) / j
        c22 = (f00 * f11 - f01 * f10) / j
        i1 = (f00 * f00 + f01 * f01 + f02 * f02 + f10 * f10 + f11 * f11 + f12 * f12
              + f20 * f20 + f21 * f21 + f22 * f22)
        ph = 0.0
        for p in range(npm):
            ph += modes[q, p] * pe[p]
        a = mu * j ** (-2.0 / 3.0) if j > 0.0 else math.nan
        b = ph * j - a * i1 / 3.0
        P[q, 0, 0] = a * f00 + b * c00
        P[q, 0, 1] = a * f01 + b * c01
        P[q, 0, 2] = a * f02 + b * c02
        P[q, 1, 0] = a * f10 + b * c10
        P[q, 1, 1] = a * f11 + b * c11
        P[q, 1, 2] = a * f12 + b * c12
        P[q, 2, 0] = a * f20 + b * c20
        P[q, 2, 1] = a * f21 + b * c21
        P[q, 2, 2] = a * f22 + b * c22


@njit(parallel=True, cache=True, fastmath=_FASTMATH)
def _band(u, reference, cells, grad, dV, modes, mass_inv, mu, bulk, elements, dw, phi,
          torque, tension):
    na = cells.shape[1]
    nq = dV.shape[1]
    for t in prange(elements.size):
        e = elements[t]
        ue = np.empty((na, 3))
        pos = np.empty((na, 3))
        for a in range(na):
            for i in range(3):
                ue[a, i] = u[3 * cells[e, a] + i]
                pos[a, i] = reference[cells[e, a], i] + ue[a, i]
        P = np.empty((nq, 3, 3))
        H = np.empty((nq, 3, 3))
        Jq = np.empty(nq)
        _element_stress(ue, grad[e], dV[e], modes, mass_inv[e], mu, bulk, P, Jq, H)
        m = 0.0
        f = 0.0
        for q in range(nq):
            x0 = 0.0
            x1 = 0.0
            for a in range(na):
                x0 += phi[q, a] * pos[a, 0]
                x1 += phi[q, a] * pos[a, 1]
            flux0 = P[q, 0, 0] * dw[t, q, 0] + P[q, 0, 1] * dw[t, q, 1] + P[q, 0, 2] * dw[t, q, 2]
            flux1 = P[q, 1, 0] * dw[t, q, 0] + P[q, 1, 1] * dw[t, q, 1] + P[q, 1, 2] * dw[t, q, 2]
            flux2 = P[q, 2, 0] * dw[t, q, 0] + P[q, 2, 1] * dw[t, q, 1] + P[q, 2, 2] * dw[t, q, 2]
            m += x0 * flux1 - x1 * flux0
            f += flux2
        torque[t] = m
        tension[t] = f


@njit(parallel=True, cache=True, fastmath=_FASTMATH)
def _cells(u, cells, grad, dV, modes, mass_inv, mu, bulk, J_out, pressure, von_mises):
    na = cells.shape[1]
    nq = dV.shape[1]
    for e in prange(cells.shape[0]):
        ue = np.empty((na, 3))
        for a in range(na):
            for i in range(3):
                ue[a, i] = u[3 * cells[e, a] + i]
        P = np.empty((nq, 3, 3))
        H = np.empty((nq, 3, 3))
        Jq = np.empty(nq)
        s = np.empty((3, 3))
        _element_stress(ue, grad[e], dV[e], modes, mass_inv[e], mu, bulk, P, Jq, H)
        vol = 0.0
        sj = 0.0
        sp = 0.0
        sv = 0.0
        for q in range(nq):
            j = Jq[q]
            # σ = P Fᵀ / J, F = I + H
            for i in range(3):
                for k in range(3):
                    acc = P[q, i, k]
                    for J in range(3):
                        acc += P[q, i, J] * H[q, k, J]
                    s[i, k] = acc / j
            mean = (s[0, 0] + s[1, 1] + s[2, 2]) / 3.0
            dev2 = 0.0
            for i in range(3):
                for k in range(3):
                    d = s[i, k] - (mean if i == k else 0.0)
                    dev2 += d * d
            w = dV[e, q]
            vol += w
            sj += j * w
            sp += -mean * w
            sv += math.sqrt(1.5 * dev2) * w
        J_out[e] = sj / vol
        pressure[e] = sp / vol
        von_mises[e] = sv / vol


def _run(threads: int, fn, *args) -> None:
    previous = numba.get_num_threads()
    numba.set_num_threads(kernel_threads_in_use(threads))
    chunk = numba.set_parallel_chunksize(SCHEDULE_CHUNK)
    try:
        fn(*args)
    finally:
        numba.set_parallel_chunksize(chunk)
        numba.set_num_threads(previous)


def band_element_loads(fe_model, band, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per element of ``band`` (``solver.tractions.ClampBand``): its share of the band
    integral's moment about z, ∫ (x × P ∇w)·e_z dV (N·mm), and of its axial force,
    ∫ (P ∇w)·e_z dV (N), at the dof vector x (mm) of ``fe_model``
    (``solver.hyperelastic.FERod``); their sums are ``solver.tractions.band_loads``."""
    a = fe_model.assembly
    u = np.ascontiguousarray(x, dtype=float)
    grad = a.gradT.reshape(a.n_elements, a.n_local_nodes, -1)
    torque = np.empty(band.elements.size)
    tension = np.empty(band.elements.size)
    _run(fe_model.threads, _band, u, np.ascontiguousarray(fe_model.reference, dtype=float),
         a.cells, grad, a.dV, np.ascontiguousarray(fe_model.modes, dtype=float),
         np.ascontiguousarray(fe_model.mass_inv, dtype=float),
         fe_model.law.shear_modulus, fe_model.law.bulk_modulus,
         np.ascontiguousarray(band.elements, dtype=np.int64),
         np.ascontiguousarray(band.dw, dtype=float),
         np.ascontiguousarray(band.phi, dtype=float), torque, tension)
    return torque, tension


def cell_fields(fe_model, x: np.ndarray) -> dict[str, np.ndarray]:
    """The cell fields of ``solver.fields`` (reference-volume averages over each
    element's quadrature points): 'J', 'pressure' (−tr σ/3, MPa), 'von_mises' (MPa)."""
    a = fe_model.assembly
    u = np.ascontiguousarray(x, dtype=float)
    grad = a.gradT.reshape(a.n_elements, a.n_local_nodes, -1)
    out = {k: np.empty(a.n_elements) for k in ("J", "pressure", "von_mises")}
    _run(fe_model.threads, _cells, u, a.cells, grad, a.dV,
         np.ascontiguousarray(fe_model.modes, dtype=float),
         np.ascontiguousarray(fe_model.mass_inv, dtype=float),
         fe_model.law.shear_modulus, fe_model.law.bulk_modulus,
         out["J"], out["pressure"], out["von_mises"])
    return out

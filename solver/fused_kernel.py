"""The compiled element kernel of the FE rod: energy, forces and tangent in one pass.

One numba function evaluates the condensed mixed neo-Hookean energy of
``solver.material`` element by element, fused over the quadrature points (pointwise
kinematics, projected pressure, nodal forces, element stiffness), and adds each
element's forces and stiffness straight into the global gradient and into ``csr.data``
of the fixed sparsity pattern of ``solver.assembly.HexAssembly``, or of its free-free
and free-clamped blocks (``solver.assembly.BlockScatter``, what the solvers use): no
element matrices are stored and no COO → CSR conversion, ``bincount`` or split of the
whole matrix runs per tangent.

Parallel over elements (``numba.prange``) one colour at a time: elements of one colour
share no node (``HexAssembly.colours``), so no two threads ever add into the same entry,
and every entry receives its element contributions in the same order on any number of
threads: the result does not depend on the thread count, bit for bit.

The element stiffness is computed on its upper triangle (81·82/2 of the 81² entries of
a hex27) and mirrored. With the spatial gradients g_a = F⁻ᵀ G_a and f_a = F G_a of the
reference shape-function gradients G_a = dN_a/dX (see ``assembly.mixed_neo_hookean``,
the numpy reference this must equal)

    K[(a,i),(b,k)] = Σ_q [ U_ai g_bk + c2 g_ai f_bk + c4 g_ak g_bi ] + δ_ik S_ab
                     + K Σ_p b_p,ai (M⁻¹ b)_p,bk

with U = c2 f + c3 g, S_ab = Σ_q c1 G_a·G_b (weights dV folded into the c's): three
dot products over the quadrature points per entry, the arrays laid out with the
quadrature index innermost so that the compiler vectorises them.

Compiled on first use with ``cache=True``: the machine code is kept next to this file
(or in NUMBA_CACHE_DIR) and reused by later processes, so the compilation is paid once
per machine: 16 s of CPU (23–60 s of wall time on the shared machine), against 1.2 s
for a process that loads it (benchmarks/newton.py assembly prints both).
The isochoric energy density is summed as μ/2 [(J^{-2/3} − 1) I1 + (I1 − 3)], both
parts from the displacement gradient (expm1/log1p, 2 tr H + H:H), not as
μ/2 (J^{-2/3} I1 − 3): that difference of O(1) numbers left a round-off of ~eps·μ·V in
the energy, which near convergence exceeds the decrease of a Newton step (measured on
a 1-coil ci-size helix at a relative residual of 1e-7: noise 1.2e-16 N·mm against a
decrease of 2e-19 N·mm, Π = 1e-4 N·mm), so line searches decided on noise.
Floating point: 'reassoc' lets the compiler reorder the sums over quadrature points
(vectorised reductions) and 'contract' fuse multiply-adds; the non-finite values are
left alone ('nnan'/'ninf' are not set), since an inverted element must give inf.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

__all__ = ["evaluate", "kernel_threads_in_use"]

# reorder sums (vectorised reductions over quadrature points) and fuse multiply-adds;
# no assumption of finite values (inverted elements must give inf energy)
_FASTMATH = {"reassoc", "contract"}

#: elements a thread takes at a time from a colour (numba's dynamic schedule)
SCHEDULE_CHUNK = 8


@njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _element(ue, G, dV, modes, minv, mu, bulk, level, geometric, fe, ke):
    """One element: returns (energy N·mm, max |p_h| MPa, admissible); fills fe (3A,)
    when level ≥ 1 and ke (3A, 3A) when level ≥ 2.

    ue (A, 3) mm; G (A, 3·Q) dN_a/dX_J at point q in G[a, J·Q + q], 1/mm; dV (Q,) mm³;
    modes (Q, P); minv (P, P) 1/mm³; mu, bulk MPa; geometric: keep the pressure's
    geometric stiffness. Every innermost loop runs from 0 over a contiguous row (a
    view), which is what lets LLVM vectorise it.
    """
    na = G.shape[0]
    nq = dV.shape[0]
    npm = modes.shape[1]
    m3 = 3 * na
    # displacement gradient H = Σ_a u_a ⊗ G_a at every point, [i, J, q]; F = I + H
    F = np.zeros((3, 3, nq))
    for a in range(na):
        for i in range(3):
            u = ue[a, i]
            for J in range(3):
                f_row = F[i, J]
                g_row = G[a, J * nq:(J + 1) * nq]
                for q in range(nq):
                    f_row[q] += u * g_row[q]
    jm1 = np.empty(nq)
    Jd = np.empty(nq)
    i1 = np.empty(nq)
    jm23 = np.empty(nq)
    admissible = True
    w_iso = 0.0
    for q in range(nq):
        h00, h01, h02 = F[0, 0, q], F[0, 1, q], F[0, 2, q]
        h10, h11, h12 = F[1, 0, q], F[1, 1, q], F[1, 2, q]
        h20, h21, h22 = F[2, 0, q], F[2, 1, q], F[2, 2, q]
        # J − 1 = tr H + ½[(tr H)² − tr H²] + det H, without cancellation (material.py)
        tr = h00 + h11 + h22
        tr_h2 = h00 * h00 + h11 * h11 + h22 * h22 + 2.0 * (h01 * h10 + h02 * h20 + h12 * h21)
        det_h = (h00 * (h11 * h22 - h12 * h21) - h01 * (h10 * h22 - h12 * h20)
                 + h02 * (h10 * h21 - h11 * h20))
        d = tr + 0.5 * (tr * tr - tr_h2) + det_h
        jm1[q] = d
        j = 1.0 + d
        Jd[q] = j
        if not (j > 0.0 and math.isfinite(j)):
            admissible = False
        # W_iso without the cancellation of J^{-2/3} I1 against 3 (module docstring):
        # I1 − 3 = 2 tr H + H:H and J^{-2/3} − 1 = expm1(−2/3 log1p(J − 1))
        hh = 0.0
        for i in range(3):
            for J in range(3):
                hh += F[i, J, q] * F[i, J, q]
        i1m3 = 2.0 * tr + hh
        e23 = math.expm1((-2.0 / 3.0) * math.log1p(d)) if j > 0.0 else math.nan
        F[0, 0, q] = h00 + 1.0
        F[1, 1, q] = h11 + 1.0
        F[2, 2, q] = h22 + 1.0
        i1[q] = 3.0 + i1m3
        jm23[q] = 1.0 + e23
        w_iso += 0.5 * mu * (e23 * i1[q] + i1m3) * dV[q]
    # condensed pressure: g = ∫ q (J − 1) dV, p_e = K M⁻¹ g, p_h = qᵀ p_e
    gp = np.zeros(npm)
    for q in range(nq):
        for p in range(npm):
            gp[p] += modes[q, p] * jm1[q] * dV[q]
    mg = np.zeros(npm)
    vol = 0.0
    for p in range(npm):
        for r in range(npm):
            mg[p] += minv[p, r] * gp[r]
        vol += gp[p] * mg[p]
    energy = w_iso + 0.5 * bulk * vol
    if not (admissible and math.isfinite(energy)):
        energy = math.inf
        admissible = False
    ph = np.zeros(nq)
    max_pressure = 0.0
    for q in range(nq):
        for p in range(npm):
            ph[q] += bulk * modes[q, p] * mg[p]
        max_pressure = max(max_pressure, abs(ph[q]))
    if level < 1:
        return energy, max_pressure, admissible
    # F⁻¹ = adj F / J, [J, i, q]
    Finv = np.empty((3, 3, nq))
    for q in range(nq):
        f00, f01, f02 = F[0, 0, q], F[0, 1, q], F[0, 2, q]
        f10, f11, f12 = F[1, 0, q], F[1, 1, q], F[1, 2, q]
        f20, f21, f22 = F[2, 0, q], F[2, 1, q], F[2, 2, q]
        rj = 1.0 / Jd[q]
        Finv[0, 0, q] = (f11 * f22 - f12 * f21) * rj
        Finv[0, 1, q] = (f02 * f21 - f01 * f22) * rj
        Finv[0, 2, q] = (f01 * f12 - f02 * f11) * rj
        Finv[1, 0, q] = (f12 * f20 - f10 * f22) * rj
        Finv[1, 1, q] = (f00 * f22 - f02 * f20) * rj
        Finv[1, 2, q] = (f02 * f10 - f00 * f12) * rj
        Finv[2, 0, q] = (f10 * f21 - f11 * f20) * rj
        Finv[2, 1, q] = (f01 * f20 - f00 * f21) * rj
        Finv[2, 2, q] = (f00 * f11 - f01 * f10) * rj
    # f_a = F G_a, g_a = F⁻ᵀ G_a, [(a, i), q]
    fT = np.zeros((m3, nq))
    gT = np.zeros((m3, nq))
    for a in range(na):
        for i in range(3):
            f_row = fT[3 * a + i]
            g_row = gT[3 * a + i]
            for J in range(3):
                G_row = G[a, J * nq:(J + 1) * nq]
                F_row = F[i, J]
                Fi_row = Finv[J, i]
                for q in range(nq):
                    f_row[q] += F_row[q] * G_row[q]
                    g_row[q] += Fi_row[q] * G_row[q]
    c1 = np.empty(nq)  # μ J^{-2/3} dV
    third = np.empty(nq)  # I1/3
    pjdv = np.empty(nq)  # p_h J dV
    for q in range(nq):
        c1[q] = mu * jm23[q] * dV[q]
        third[q] = i1[q] / 3.0
        pjdv[q] = ph[q] * Jd[q] * dV[q]
    # P·G_a = c1 (f_a − I1/3 g_a) + p_h J g_a, integrated; the difference is formed
    # first so that it is exactly 0 at F = I (f = g, I1 = 3) with or without a fused
    # multiply-add: the natural state has no forces, not forces of round-off
    for m in range(m3):
        f_row = fT[m]
        g_row = gT[m]
        s = 0.0
        for q in range(nq):
            s += c1[q] * (f_row[q] - third[q] * g_row[q]) + pjdv[q] * g_row[q]
        fe[m] = s
    if level < 2:
        return energy, max_pressure, admissible
    # weights of the stiffness terms (module docstring), per point
    c2 = np.empty(nq)
    c3 = np.empty(nq)
    c4 = np.empty(nq)
    jdv = np.empty(nq)
    for q in range(nq):
        pg = ph[q] * Jd[q] if geometric else 0.0
        c2[q] = (-2.0 / 3.0) * c1[q]
        c3[q] = ((2.0 / 9.0) * mu * jm23[q] * i1[q] + pg) * dV[q]
        c4[q] = (mu * jm23[q] * i1[q] / 3.0 - pg) * dV[q]
        jdv[q] = Jd[q] * dV[q]
    # the same f, g laid out [q, (a, i)], for loops along the rows of the stiffness
    fv = np.empty((nq, m3))
    gv = np.empty((nq, m3))
    for m in range(m3):
        for q in range(nq):
            fv[q, m] = fT[m, q]
            gv[q, m] = gT[m, q]
    # the rank-P pressure term: b_p = ∫ q_p J g dV, bm = K M⁻¹ b
    b = np.zeros((npm, m3))
    for q in range(nq):
        g_row = gv[q]
        for p in range(npm):
            w = modes[q, p] * Jd[q] * dV[q]
            b_row = b[p]
            for m in range(m3):
                b_row[m] += w * g_row[m]
    bm = np.zeros((npm, m3))
    for p in range(npm):
        bm_row = bm[p]
        for r in range(npm):
            w = bulk * minv[p, r]
            b_row = b[r]
            for m in range(m3):
                bm_row[m] += w * b_row[m]
    # the upper triangle by node rows (the three rows of node a share their loads):
    # K[m, n≥3a] accumulates U_m g_n + c2 g_m f_n + the pressure term, W[m, n≥3a] =
    # Σ_q c4 g_m g_n (added block-transposed below)
    W = np.empty((m3, m3))
    for a in range(na):
        m = 3 * a
        length = m3 - m
        k0 = ke[m, m:]
        k1 = ke[m + 1, m:]
        k2 = ke[m + 2, m:]
        w0 = W[m, m:]
        w1 = W[m + 1, m:]
        w2 = W[m + 2, m:]
        for n in range(length):
            k0[n] = 0.0
            k1[n] = 0.0
            k2[n] = 0.0
            w0[n] = 0.0
            w1[n] = 0.0
            w2[n] = 0.0
        for q in range(nq):
            u0 = c2[q] * fv[q, m] + c3[q] * gv[q, m]
            u1 = c2[q] * fv[q, m + 1] + c3[q] * gv[q, m + 1]
            u2 = c2[q] * fv[q, m + 2] + c3[q] * gv[q, m + 2]
            v0 = c2[q] * gv[q, m]
            v1 = c2[q] * gv[q, m + 1]
            v2 = c2[q] * gv[q, m + 2]
            x0 = c4[q] * gv[q, m]
            x1 = c4[q] * gv[q, m + 1]
            x2 = c4[q] * gv[q, m + 2]
            g_row = gv[q, m:]
            f_row = fv[q, m:]
            for n in range(length):
                g = g_row[n]
                f = f_row[n]
                k0[n] += u0 * g + v0 * f
                k1[n] += u1 * g + v1 * f
                k2[n] += u2 * g + v2 * f
                w0[n] += x0 * g
                w1[n] += x1 * g
                w2[n] += x2 * g
        for p in range(npm):
            bm_row = bm[p, m:]
            b0 = b[p, m]
            b1 = b[p, m + 1]
            b2 = b[p, m + 2]
            for n in range(length):
                k0[n] += b0 * bm_row[n]
                k1[n] += b1 * bm_row[n]
                k2[n] += b2 * bm_row[n]
    # S_ab = Σ_q c1 G_a·G_b on a ≤ b: dot products over (J, q)
    Gw = np.empty((na, 3 * nq))
    for a in range(na):
        for J in range(3):
            for q in range(nq):
                Gw[a, J * nq + q] = c1[q] * G[a, J * nq + q]
    S = np.empty((na, na))
    for a in range(na):
        w_row = Gw[a]
        for bb in range(a, na):
            G_row = G[bb]
            s = 0.0
            for t in range(3 * nq):
                s += w_row[t] * G_row[t]
            S[a, bb] = s
    # K[(a,i),(b,k)] += W[(a,k),(b,i)] + δ_ik S_ab on b ≥ a, and its mirror image
    for a in range(na):
        for bb in range(a, na):
            for i in range(3):
                m = 3 * a + i
                for k in range(3):
                    n = 3 * bb + k
                    if bb == a and k < i:
                        continue
                    v = ke[m, n] + W[3 * a + k, 3 * bb + i]
                    if i == k:
                        v += S[a, bb]
                    ke[m, n] = v
                    ke[n, m] = v
    return energy, max_pressure, admissible


@njit(parallel=True, cache=True, fastmath=_FASTMATH)
def _assemble(u, cells, grad, dV, modes, mass_inv, mu, bulk, level, geometric,
              colour_ptr, colour_elements, row, pos3, indptr_ff, indptr_fc, energy,
              max_pressure, admissible, gradient, data_ff, data_fc):
    """All elements, colour by colour (grad (E, A, 3·Q), see _element): per-element
    energy / max |p_h| / admissible into the (E,) arrays; forces added into gradient
    (n_dofs,) when level ≥ 1 and stiffnesses, when level ≥ 2, into the blocks of
    ``solver.assembly.BlockScatter`` (row, pos3, indptr_ff, indptr_fc): H_ff's data_ff
    and H_fc's data_fc (all zeroed by the caller; the whole matrix is the block of a
    scatter with every node free)."""
    na = cells.shape[1]
    m3 = 3 * na
    for c in range(colour_ptr.size - 1):
        start = colour_ptr[c]
        for t in prange(colour_ptr[c + 1] - start):
            e = colour_elements[start + t]
            ue = np.empty((na, 3))
            for a in range(na):
                for i in range(3):
                    ue[a, i] = u[3 * cells[e, a] + i]
            fe = np.empty(m3)
            ke = np.empty((m3, m3) if level >= 2 else (1, 1))
            en, mp, ok = _element(ue, grad[e], dV[e], modes, mass_inv[e], mu, bulk, level,
                                  geometric, fe, ke)
            energy[e] = en
            max_pressure[e] = mp
            admissible[e] = ok
            if level >= 1:
                for a in range(na):
                    r = 3 * cells[e, a]
                    for i in range(3):
                        gradient[r + i] += fe[3 * a + i]
            if level >= 2:
                # entry ((a,i),(b,k)) sits at indptr[row(n_a) + i] + pos3[e, a, b] + k of
                # its block (pos3 < 0: H_fc's, at −1 − pos3); a clamped node's rows are
                # not assembled
                for a in range(na):
                    ra = row[cells[e, a]]
                    if ra < 0:
                        continue
                    for i in range(3):
                        m = 3 * a + i
                        for bb in range(na):
                            p = pos3[e, a, bb]
                            if p >= 0:
                                slot = indptr_ff[ra + i] + p
                                for k in range(3):
                                    data_ff[slot + k] += ke[m, 3 * bb + k]
                            else:
                                slot = indptr_fc[ra + i] - 1 - p
                                for k in range(3):
                                    data_fc[slot + k] += ke[m, 3 * bb + k]


def kernel_threads_in_use(threads: int) -> int:
    """The numba threads a kernel call with ``threads`` requested runs on: at least 1,
    at most numba's pool (NUMBA_NUM_THREADS, the cores at start-up)."""
    return max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))


def evaluate(assembly, law, modes: np.ndarray, mass_inv: np.ndarray, u: np.ndarray,
             level: int, pressure_geometric: bool = True, threads: int = 1,
             blocks=None, zeros=np.zeros) -> dict:
    """Energy (level 0), + gradient (1), + Hessian (2) of the rod at displacements u.

    assembly: ``solver.assembly.HexAssembly``; law: ``material.NeoHookean``; modes (Q,
    P), mass_inv (E, P, P) 1/mm³ as in ``assembly.mixed_neo_hookean``; u (n_dofs,) mm;
    threads: numba threads for this call. Returns a dict with 'energy' (N·mm, inf when
    any quadrature point has J ≤ 0 or a non-finite value), 'admissible', 'max_pressure'
    (max |p_h|, MPa), and 'gradient' (n_dofs,) N, 'hessian' CSR N/mm by level.
    blocks: a ``solver.assembly.BlockScatter``; with it, level 2 gives 'hessian_blocks'
    = (data of H_ff, data of H_fc) (nnz_ff,), (nnz_fc,), assembled straight into the
    free blocks, instead of 'hessian'. zeros: makes the zeroed array of the tangent's
    entries (``solver.buffers.BufferPool.zeros``, to reuse one).
    """
    a = assembly
    u = np.ascontiguousarray(u, dtype=float)
    ne = a.n_elements
    grad = a.gradT.reshape(ne, a.n_local_nodes, -1)  # a view: (E, A, 3·Q)
    # one layout for every mesh, so one compiled specialisation serves them all
    modes = np.ascontiguousarray(modes, dtype=float)
    mass_inv = np.ascontiguousarray(mass_inv, dtype=float)
    energy = np.empty(ne)
    max_pressure = np.empty(ne)
    admissible = np.empty(ne, dtype=np.bool_)
    gradient = np.zeros(a.n_dofs if level >= 1 else 0)
    scatter = a.full_blocks if blocks is None else blocks
    data_ff = zeros(scatter.nnz_ff) if level >= 2 else np.zeros(0)
    data_fc = np.zeros(scatter.nnz_fc if level >= 2 else 0)
    previous = numba.get_num_threads()
    numba.set_num_threads(kernel_threads_in_use(threads))
    # dynamic scheduling in chunks of elements: a thread that another process holds up
    # leaves its share to the others instead of holding up every colour's barrier
    chunk = numba.set_parallel_chunksize(SCHEDULE_CHUNK)
    try:
        _assemble(u, a.cells, grad, a.dV, modes, mass_inv, law.shear_modulus,
                  law.bulk_modulus, int(level), bool(pressure_geometric), a.colour_ptr,
                  a.colour_elements, scatter.row, scatter.pos3, scatter.indptr_ff,
                  scatter.indptr_fc, energy, max_pressure, admissible, gradient, data_ff,
                  data_fc)
    finally:
        numba.set_parallel_chunksize(chunk)
        numba.set_num_threads(previous)
    ok = bool(admissible.all())
    total = float(energy.sum()) if ok else math.inf
    out = {"level": level, "energy": total if math.isfinite(total) else math.inf,
           "admissible": ok, "max_pressure": float(max_pressure.max(initial=0.0))}
    if level >= 1:
        out["gradient"] = gradient
    if level >= 2 and blocks is None:
        out["hessian"] = a.csr(data_ff)
    elif level >= 2:
        out["hessian_blocks"] = (data_ff, data_fc)
    return out

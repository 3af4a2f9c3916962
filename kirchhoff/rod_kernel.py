"""The compiled stencil derivatives of the discrete rod: the arithmetic of
:mod:`kirchhoff.rod_derivatives`, one stencil at a time.

:func:`bend_twist_gradient` and :func:`bend_twist_hessian` return exactly what the
functions of the same names in kirchhoff/rod_derivatives.py return — ∇_q F (S, 8) and
∇²_q F (S, 8, 8) of the bending-twisting energies in the stencil variables
q = (e0, e1, θ0, θ1) — from the same per-edge (N, 13) and per-node (S, 10) arrays
(rod_derivatives.EDGE_COLUMNS, NODE_COLUMNS); the formulas, their derivation and their
names are those of that module's docstring, written out per stencil with 3-vectors and
small matrices instead of stacks of them. That module stays the reference: the two agree
to rounding (tests/test_rod.py), and the finite-difference tests check the rod through
this one.

Why: the vectorised chain rule runs ~150 numpy operations on (S, 8, 8)-sized stacks per
Hessian, and on the paper's rod (685 stencils at 72 elements per coil) its cost was the
operations' overhead, not their arithmetic: ~5 ms a Hessian and ~2 ms a gradient, the
largest share of the rod's path following (cProfile of the fig3 protocol: 109 s of
379 s in the Hessian, 49 s in the gradient). Here the same arithmetic is a few thousand
flops per stencil in registers (benchmarks/rod_bench.py calls).

Compiled on first use with ``cache=True`` (the machine code is kept in __pycache__ beside
this file and reused by later processes): with an empty cache the first Hessian and
contact gap of a process took 10 s of CPU (23 s wall, loaded machine), from the cache
1.4 s including the imports. No fastmath: the sums are evaluated in the
order written, so the results do not depend on the compiler's vectorisation choices.
error_model="numpy": a division by zero gives inf or NaN as numpy's does (the rod's
admissibility test then rejects the state) instead of raising inside the kernel.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["bend_twist_gradient", "bend_twist_hessian"]


@njit(cache=True, nogil=True, error_model="numpy")
def _common(edge, node, s, t, a, b, w, ln, cs, sn, kb, jkb, dchi, ddet, dden):
    """Fill the stencil's per-edge values (t, a, b (2, 3); w, length, cos, sin (2,)),
    kb (3,), J_kb (3, 6), ∇χ, ∇D, ∇Q (6,) for stencil s; returns (χ, D, Q, r²)."""
    for j in range(2):
        row = edge[s + j]
        for k in range(3):
            t[j, k] = row[k]
            a[j, k] = row[3 + k]
            b[j, k] = row[6 + k]
        w[j] = row[9]
        ln[j] = row[10]
        cs[j] = row[11]
        sn[j] = row[12]
    nd = node[s]
    kb[0], kb[1], kb[2] = nd[0], nd[1], nd[2]
    chi = nd[3]
    det, den = nd[8], nd[9]
    for k in range(3):
        dchi[k] = t[1, k]
        dchi[3 + k] = t[0, k]
        dden[k] = t[1, k]
        dden[3 + k] = t[0, k]
    dden[2] += 1.0
    dden[5] += 1.0
    ddet[0], ddet[1], ddet[2] = t[1, 1], -t[1, 0], 0.0
    ddet[3], ddet[4], ddet[5] = -t[0, 1], t[0, 0], 0.0
    # J_kb = ([−2[t1]×, 2[t0]×] − kb ∇χᵀ)/χ
    t0, t1 = t[0], t[1]
    inv = 1.0 / chi
    jkb[0, 0], jkb[0, 1], jkb[0, 2] = 0.0, 2.0 * t1[2], -2.0 * t1[1]
    jkb[1, 0], jkb[1, 1], jkb[1, 2] = -2.0 * t1[2], 0.0, 2.0 * t1[0]
    jkb[2, 0], jkb[2, 1], jkb[2, 2] = 2.0 * t1[1], -2.0 * t1[0], 0.0
    jkb[0, 3], jkb[0, 4], jkb[0, 5] = 0.0, -2.0 * t0[2], 2.0 * t0[1]
    jkb[1, 3], jkb[1, 4], jkb[1, 5] = 2.0 * t0[2], 0.0, -2.0 * t0[0]
    jkb[2, 3], jkb[2, 4], jkb[2, 5] = -2.0 * t0[1], 2.0 * t0[0], 0.0
    for r in range(3):
        for c in range(6):
            jkb[r, c] = (jkb[r, c] - kb[r] * dchi[c]) * inv
    r2 = det * det + den * den
    return chi, det, den, r2


@njit(cache=True, nogil=True, error_model="numpy")
def _strain_gradients(t, a, b, w, cs, sn, kb, jkb, p, q, kn, g):
    """∇_u of (κ1, κ2, τ) into g (3, 8) (rod_derivatives._Stencils._strain_gradients);
    g[2, 0:6] holds ∇φ on entry."""
    for k in range(2):
        for j in range(2):
            if k == 0:
                rho, sig = -0.5 * sn[j], 0.5 * cs[j]
            else:
                rho, sig = -0.5 * cs[j], -0.5 * sn[j]
            # U_k's share of edge j and ∇_t_j[kb·(ρa + σb)] at fixed kb
            psi = w[j] * (rho * t[j, 0] + sig * t[j, 1])
            d0, d1, d2 = w[j] * rho, w[j] * sig, -w[j] * psi
            for c in range(3):
                u_c = rho * a[j, c] + sig * b[j, c]
                for col in range(6):
                    if j == 0 and c == 0:
                        g[k, col] = 0.0
                    g[k, col] += u_c * jkb[c, col]
            g[k, 3 * j + 0] += -kn[j] * d0 - psi * kb[0]
            g[k, 3 * j + 1] += -kn[j] * d1 - psi * kb[1]
            g[k, 3 * j + 2] += -kn[j] * d2 - psi * kb[2]
            g[k, 6 + j] = rho * q[j] - sig * p[j]
    for col in range(6):
        g[2, col] = -2.0 * g[2, col]
    g[2, 6], g[2, 7] = -1.0, 1.0


@njit(cache=True, nogil=True, error_model="numpy")
def _stencil_gradient(t, a, b, w, cs, sn, kb, jkb, p, q, ddet, dden, den, det, r2, kn,
                      g, lam_s, gu):
    """∇_u F of one stencil into gu (8,), its strain gradients into g (3, 8)."""
    # ∇φ = (Q∇D − D∇Q)/(D² + Q²): τ's row of g, written there first
    for c in range(6):
        g[2, c] = (den / r2) * ddet[c] - (det / r2) * dden[c]
    _strain_gradients(t, a, b, w, cs, sn, kb, jkb, p, q, kn, g)
    for c in range(8):
        gu[c] = lam_s[0] * g[0, c] + lam_s[1] * g[1, c] + lam_s[2] * g[2, c]


@njit(cache=True, nogil=True, error_model="numpy")
def _kn(t, kb, kn):
    for j in range(2):
        kn[j] = kb[2] + kb[0] * t[j, 0] + kb[1] * t[j, 1] + kb[2] * t[j, 2]


@njit(cache=True, nogil=True, error_model="numpy")
def _stencil(edge, node, lam, s, t, a, b, w, ln, cs, sn, kb, jkb, dchi, ddet, dden, p, q,
             kn, g, gu):
    """Stencil s's values into the work arrays (_scratch), its strain gradients into g
    and ∇_u F into gu; returns (χ, D, Q, D² + Q²)."""
    chi, det, den, r2 = _common(edge, node, s, t, a, b, w, ln, cs, sn, kb, jkb, dchi, ddet,
                                dden)
    p[0], p[1], q[0], q[1] = node[s, 4], node[s, 5], node[s, 6], node[s, 7]
    _kn(t, kb, kn)
    _stencil_gradient(t, a, b, w, cs, sn, kb, jkb, p, q, ddet, dden, den, det, r2, kn, g,
                      lam[s], gu)
    return chi, det, den, r2


@njit(cache=True, nogil=True, error_model="numpy")
def _scratch():
    """One stencil's work arrays, shared by the gradient and the Hessian: t, a, b (2, 3);
    w, length, cos, sin (2,); kb (3,); J_kb (3, 6); ∇χ, ∇D, ∇Q (6,); p, q, kb·n (2,);
    the strain gradients (3, 8) and ∇_u F (8,)."""
    return (np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3)), np.empty(2), np.empty(2),
            np.empty(2), np.empty(2), np.empty(3), np.empty((3, 6)), np.empty(6),
            np.empty(6), np.empty(6), np.empty(2), np.empty(2), np.empty(2),
            np.empty((3, 8)), np.empty(8))


@njit(cache=True, nogil=True, error_model="numpy")
def bend_twist_gradient(edge, node, lam):
    """∇_q F (S, 8); edge (N, 13), node (S, 10), lam (S, 3) as in
    rod_derivatives.bend_twist_gradient."""
    n = node.shape[0]
    out = np.empty((n, 8))
    t, a, b, w, ln, cs, sn, kb, jkb, dchi, ddet, dden, p, q, kn, g, gu = _scratch()
    for s in range(n):
        chi, det, den, r2 = _stencil(edge, node, lam, s, t, a, b, w, ln, cs, sn, kb, jkb,
                                     dchi, ddet, dden, p, q, kn, g, gu)
        _to_q_gradient(t, ln, gu, out[s])
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _to_q_gradient(t, ln, gu, gq):
    """∇_u → ∇_q through t = e/|e| (rod_derivatives._Stencils.to_q_gradient)."""
    for j in range(2):
        tg = t[j, 0] * gu[3 * j] + t[j, 1] * gu[3 * j + 1] + t[j, 2] * gu[3 * j + 2]
        for c in range(3):
            gq[3 * j + c] = (gu[3 * j + c] - t[j, c] * tg) / ln[j]
    gq[6], gq[7] = gu[6], gu[7]


@njit(cache=True, nogil=True, error_model="numpy")
def bend_twist_hessian(edge, node, lam, stiff):
    """∇²_q F (S, 8, 8), exactly symmetric; edge, node, lam as in
    :func:`bend_twist_gradient`, stiff (S, 3) = h_k (rod_derivatives.bend_twist_hessian).
    Each stencil's Hessian is computed on its upper triangle and mirrored."""
    n = node.shape[0]
    out = np.empty((n, 8, 8))
    t, a, b, w, ln, cs, sn, kb, jkb, dchi, ddet, dden, p, q, kn, g, gu = _scratch()
    hu = np.empty((8, 8))
    v, df = np.empty(3), np.empty(6)
    psi, dpsi = np.empty(2), np.empty((2, 3))
    rho, sig = np.empty(2), np.empty(2)
    z, y6, y7 = np.empty((2, 6)), np.empty(6), np.empty(6)
    pm = np.empty((2, 3, 3))
    tmp = np.empty((8, 8))
    for s in range(n):
        chi, det, den, r2 = _stencil(edge, node, lam, s, t, a, b, w, ln, cs, sn, kb, jkb,
                                     dchi, ddet, dden, p, q, kn, g, gu)
        # Σ_k h_k ∇s_k ∇s_kᵀ (upper triangle)
        h0, h1, h2 = stiff[s, 0], stiff[s, 1], stiff[s, 2]
        for i in range(8):
            gi0, gi1, gi2 = h0 * g[0, i], h1 * g[1, i], h2 * g[2, i]
            for j in range(i, 8):
                hu[i, j] = gi0 * g[0, j] + gi1 * g[1, j] + gi2 * g[2, j]
        _weighted_hessian(t, a, b, w, cs, sn, kb, jkb, p, q, dchi, ddet, dden, chi, det,
                          den, r2, kn, lam[s], hu, v, df, psi, dpsi, rho, sig, z, y6, y7)
        for i in range(8):
            for j in range(i):
                hu[i, j] = hu[j, i]
        _to_q_hessian(t, ln, hu, gu, pm, tmp, out[s])
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _weighted_hessian(t, a, b, w, cs, sn, kb, jkb, p, q, dchi, ddet, dden, chi, det, den,
                      r2, kn, lam_s, hu, v, df, psi, dpsi, rho, sig, z, y6, y7):
    """Add ∇²_u (λ·s) at fixed λ to the upper triangle of hu (8, 8)
    (rod_derivatives._Stencils.weighted_hessian, whose comments name the terms). Its
    low-rank part Yᵀ L of (14, 6) rows is summed term by term without the rows' zeros:
    the rows Ψ_j and Dψ have 3 and 2 nonzero entries of 6."""
    lam1, lam2, lam3 = lam_s[0], lam_s[1], lam_s[2]
    inv = 1.0 / chi
    for j in range(2):
        rho[j] = -0.5 * (lam1 * sn[j] + lam2 * cs[j])
        sig[j] = 0.5 * (lam1 * cs[j] - lam2 * sn[j])
    for c in range(3):
        v[c] = rho[0] * a[0, c] + rho[1] * a[1, c] + sig[0] * b[0, c] + sig[1] * b[1, c]
    f = v[0] * kb[0] + v[1] * kb[1] + v[2] * kb[2]
    for j in range(2):
        psi[j] = w[j] * (rho[j] * t[j, 0] + sig[j] * t[j, 1])
        dpsi[j, 0], dpsi[j, 1], dpsi[j, 2] = w[j] * rho[j], w[j] * sig[j], -w[j] * psi[j]
    for c in range(6):
        df[c] = v[0] * jkb[0, c] + v[1] * jkb[1, c] + v[2] * jkb[2, c]
    r4 = r2 * r2
    c66 = (-2.0 * lam3) * (-2.0 * den * det / r4)
    c67 = (-2.0 * lam3) * ((det * det - den * den) / r4)
    for c in range(6):
        y6[c] = c66 * ddet[c] + c67 * dden[c]
        y7[c] = c67 * ddet[c] - c66 * dden[c]
    for j in range(2):
        # Z_j = r_j (slot j) − ν_j, ν_j = J_kbᵀ n_j, n_j = e_z + t_j
        for c in range(6):
            z[j, c] = -(t[j, 0] * jkb[0, c] + t[j, 1] * jkb[1, c]
                        + (t[j, 2] + 1.0) * jkb[2, c])
        z[j, 3 * j + 0] -= kb[0]
        z[j, 3 * j + 1] -= kb[1]
        z[j, 3 * j + 2] += kn[j] * w[j] - kb[2]
    for i in range(6):
        ji, ki = i // 3, i % 3
        for k in range(i, 6):
            jk, kk = k // 3, k % 3
            acc = -(dchi[i] * df[k] + df[i] * dchi[k]) * inv  # kb·V at fixed V
            acc += y6[i] * ddet[k] + y7[i] * dden[k]  # the atan2's
            acc += z[jk, i] * dpsi[jk, kk] + dpsi[ji, ki] * z[ji, k]  # Ψ_j, Z_j
            acc -= psi[ji] * jkb[ki, k] + jkb[kk, i] * psi[jk]  # J_kb, Dψ
            hu[i, k] += acc
    # the full-rank t0–t1 block: −2[V]×/χ − (f/χ + 2λ3 φ_Q) I − 2λ3 φ_D ∂²D/∂t0∂t1
    phi_d, phi_q = den / r2, -det / r2
    diag = f * inv + 2.0 * lam3 * phi_q
    cross = -2.0 * inv
    dterm = 2.0 * lam3 * phi_d
    hu[0, 3] += -diag
    hu[0, 4] += cross * -v[2] - dterm
    hu[0, 5] += cross * v[1]
    hu[1, 3] += cross * v[2] + dterm
    hu[1, 4] += -diag
    hu[1, 5] += cross * -v[0]
    hu[2, 3] += cross * -v[1]
    hu[2, 4] += cross * v[0]
    hu[2, 5] += -diag
    # (t, θ_j): ∇_t (kb·W_j), W_j = −σ_j a_j + ρ_j b_j
    for j in range(2):
        rr, ss = -sig[j], rho[j]
        psi_w = w[j] * (rr * t[j, 0] + ss * t[j, 1])
        dw0, dw1, dw2 = w[j] * rr, w[j] * ss, -w[j] * psi_w
        for c in range(6):
            acc = 0.0
            for k in range(3):
                acc += (rr * a[j, k] + ss * b[j, k]) * jkb[k, c]
            if c // 3 == j:
                k = c - 3 * j
                dk = dw0 if k == 0 else (dw1 if k == 1 else dw2)
                acc += -kn[j] * dk - psi_w * kb[k]
            hu[c, 6 + j] += acc
        # (θ_j, θ_j): −kb·(ρ_j a_j + σ_j b_j)
        hu[6 + j, 6 + j] -= rho[j] * p[j] + sig[j] * q[j]


@njit(cache=True, nogil=True, error_model="numpy")
def _to_q_hessian(t, ln, hu, gu, pm, tmp, hq):
    """∇²_u, ∇_u → ∇²_q: P ∇²_u P + Σ_i g_i ∂²t_i/∂e² (rod_derivatives._Stencils.
    to_q_hessian), into hq (8, 8): its upper triangle computed, then mirrored."""
    for j in range(2):
        inv = 1.0 / ln[j]
        for r in range(3):
            for c in range(3):
                pm[j, r, c] = ((1.0 if r == c else 0.0) - t[j, r] * t[j, c]) * inv
    # tmp = hu P (P block diagonal: two 3×3 projections and a 2×2 identity)
    for i in range(8):
        for jb in range(2):
            for c in range(3):
                acc = 0.0
                for k in range(3):
                    acc += hu[i, 3 * jb + k] * pm[jb, k, c]
                tmp[i, 3 * jb + c] = acc
        tmp[i, 6], tmp[i, 7] = hu[i, 6], hu[i, 7]
    # hq = P tmp, upper triangle
    for ib in range(2):
        for r in range(3):
            row = 3 * ib + r
            for c in range(row, 8):
                acc = 0.0
                for k in range(3):
                    acc += pm[ib, r, k] * tmp[3 * ib + k, c]
                hq[row, c] = acc
    hq[6, 6], hq[6, 7], hq[7, 7] = tmp[6, 6], tmp[6, 7], tmp[7, 7]
    for j in range(2):
        gt0, gt1, gt2 = gu[3 * j], gu[3 * j + 1], gu[3 * j + 2]
        tg = t[j, 0] * gt0 + t[j, 1] * gt1 + t[j, 2] * gt2
        inv2 = 1.0 / (ln[j] * ln[j])
        gt = (gt0, gt1, gt2)
        for r in range(3):
            for c in range(r, 3):
                val = (3.0 * tg * t[j, r] * t[j, c] - gt[r] * t[j, c] - t[j, r] * gt[c]
                       - (tg if r == c else 0.0))
                hq[3 * j + r, 3 * j + c] += val * inv2
    for i in range(8):
        for c in range(i):
            hq[i, c] = hq[c, i]


# ---------------------------------------------------------------- stencils → the rod's dofs
# A stencil's variables q = (e0, e1, θ0, θ1) are its 11 dofs D = (x0, θ0, x1, θ1, x2)
# through e0 = x1 − x0, e1 = x2 − x1 (a constant linear map): dof a of the stencil
# is q's entries _Q_OF[a, :_NQ[a]] with signs _SIGN_OF[a, :_NQ[a]].
_Q_OF = np.array([[0, 0], [1, 0], [2, 0], [6, 0], [0, 3], [1, 4], [2, 5], [7, 0],
                  [3, 0], [4, 0], [5, 0]], dtype=np.int64)
_SIGN_OF = np.array([[-1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [1.0, -1.0],
                     [1.0, -1.0], [1.0, -1.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0],
                     [1.0, 0.0]])
_NQ = np.array([1, 1, 1, 1, 2, 2, 2, 1, 1, 1, 1], dtype=np.int64)


@njit(cache=True, nogil=True, error_model="numpy")
def _add_stretch(t, length, rest, k, j, block, hq):
    """K/(2 l̄)(|e| − l̄)²'s Hessian of edge j, K/l̄ [t tᵀ + (1 − l̄/|e|)(I − t tᵀ)], added
    to hq's block (0: e0, 1: e1)."""
    c = k / rest[j]
    soft = 1.0 - rest[j] / length[j]
    o = 3 * block
    for r in range(3):
        for col in range(3):
            tt = t[j, r] * t[j, col]
            hq[o + r, o + col] += c * (tt + soft * ((1.0 if r == col else 0.0) - tt))


@njit(cache=True, nogil=True, error_model="numpy")
def scatter_gradient(g_loc, g_stretch, n_dofs):
    """The rod's gradient (n_dofs,) from the stencils' ∇_q F (S, 8) and the edges'
    stretching gradients (N, 3) (edge j is e0 of stencil j, the last edge also e1 of the
    last stencil); the stencil s holds dofs 4s … 4s + 10."""
    g = np.zeros(n_dofs)
    n = g_loc.shape[0]
    gq = np.empty(8)
    for s in range(n):
        for c in range(8):
            gq[c] = g_loc[s, c]
        for c in range(3):
            gq[c] += g_stretch[s, c]
            if s == n - 1:
                gq[3 + c] += g_stretch[n, c]
        base = 4 * s
        for a in range(11):
            acc = 0.0
            for m in range(_NQ[a]):
                acc += _SIGN_OF[a, m] * gq[_Q_OF[a, m]]
            g[base + a] += acc
    return g


def _filled_entries():
    """Which entries (a, b) of a stencil's 11 × 11 dof block scatter_hessian computes
    (the others are their mirrors): x0, x1, x2 at 0–2, 4–6, 8–10, θ0, θ1 at 3, 7."""
    f = np.zeros((11, 11), dtype=np.bool_)
    x = (slice(0, 3), slice(4, 7), slice(8, 11))
    for i, rows in enumerate(x):
        for cols in x[i:]:
            f[rows, cols] = True
        f[rows, 3] = f[rows, 7] = True
    f[3, 3] = f[3, 7] = f[7, 7] = True
    return f


_FILLED = _filled_entries()


@njit(cache=True, nogil=True, error_model="numpy")
def scatter_hessian(h_loc, t, length, rest, k, positions, nnz):
    """The rod's Hessian as the data (nnz,) of its CSR pattern: each stencil's ∇²_q F
    (8, 8) with its edges' stretching Hessians added (as in scatter_gradient), mapped to
    its 11 dofs and added at ``positions`` (S, 11, 11), the CSR index of each pair of the
    stencil's dofs. The map written out by blocks: with A, B, C the (e0, e0), (e0, e1),
    (e1, e1) blocks, H[x0, x1] = B − A, H[x1, x1] = A − B − Bᵀ + C, H[x1, x2] = B − C …
    (e0 = x1 − x0, e1 = x2 − x1); each pair of mirrored entries gets one value, so H is
    exactly symmetric."""
    data = np.zeros(nnz)
    n = h_loc.shape[0]
    hq = np.empty((8, 8))
    hd = np.empty((11, 11))
    for s in range(n):
        for i in range(8):
            for j in range(8):
                hq[i, j] = h_loc[s, i, j]
        _add_stretch(t, length, rest, k, s, 0, hq)
        if s == n - 1:
            _add_stretch(t, length, rest, k, n, 1, hq)
        for r in range(3):
            for c in range(3):
                a_ = hq[r, c]
                b_ = hq[r, 3 + c]
                bt = hq[3 + r, c]
                c_ = hq[3 + r, 3 + c]
                hd[r, c] = a_  # x0 x0
                hd[r, 4 + c] = b_ - a_  # x0 x1
                hd[r, 8 + c] = -b_  # x0 x2
                hd[4 + r, 4 + c] = a_ - b_ - bt + c_  # x1 x1
                hd[4 + r, 8 + c] = b_ - c_  # x1 x2
                hd[8 + r, 8 + c] = c_  # x2 x2
            for m, col in ((6, 3), (7, 7)):  # θ0, θ1
                p0, p1 = hq[r, m], hq[3 + r, m]
                hd[r, col] = -p0
                hd[4 + r, col] = p0 - p1
                hd[8 + r, col] = p1
        hd[3, 3], hd[3, 7], hd[7, 7] = hq[6, 6], hq[6, 7], hq[7, 7]
        for a in range(11):
            for b in range(a, 11):
                v = hd[a, b] if _FILLED[a, b] else hd[b, a]
                data[positions[s, a, b]] += v
                if b != a:
                    data[positions[s, b, a]] += v
    return data

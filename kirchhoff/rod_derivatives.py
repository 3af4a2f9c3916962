"""Exact gradient and Hessian of the discrete rod's energy (kirchhoff/rod.py), by the chain
rule written out once and vectorised over all stencils: fixed-size arrays (S, 8) and
(S, 8, 8), batched matrix products, no loop over stencils or edges.

Variables. A bending-twisting stencil (interior node i, S = N − 1 of them) has the local
variables q = (e0, e1, θ0, θ1) (8: its two edge vectors and their twist angles), which the
rod maps linearly onto its 11 dofs. The strains of kirchhoff/rod.py are functions of
u = (t0, t1, θ0, θ1), t = e/|e| the unit tangents (treated as free 3-vectors):

    kb = 2 t0×t1/χ,  χ = 1 + t0·t1,   p_j = a(t_j)·kb,  q_j = b(t_j)·kb,
    κ1 = ½ Σ_j (cos θ_j q_j − sin θ_j p_j),   κ2 = −½ Σ_j (cos θ_j p_j + sin θ_j q_j),
    τ = θ1 − θ0 − 2φ,  φ = atan2(D, Q),  D = t0x t1y − t0y t1x,  Q = 1 + t0z + t1z + t0·t1.

The gauge frame a(t) = (1 − tx² w, −tx ty w, −tx), b(t) = (−tx ty w, 1 − ty² w, −ty),
w = 1/(1 + tz), is a(t) = e_x − w tx n, b(t) = e_y − w ty n with n = e_z + t, so any
combination is ρa + σb = μ − ψ n with μ = (ρ, σ, 0), ψ = w(ρ tx + σ ty), and at fixed k

    ∇_t [k·(ρa + σb)] = −(k·n) ∇ψ − ψ k,     ∇ψ = w(μ − ψ e_z),
    ∇²_t [k·(ρa + σb)] = ∇ψ rᵀ + r ∇ψᵀ,       r = (k·n) w e_z − k,
    ∂(ρa + σb)/∂t = −n ∇ψᵀ − ψ I.

κ1 and κ2 are such combinations: κ_k = kb·Σ_j (ρ_kj a_j + σ_kj b_j), (ρ1, σ1) = ½(−sin θ,
cos θ), (ρ2, σ2) = −½(cos θ, sin θ), and ∂κ_k/∂θ_j = kb·(−σ_kj a_j + ρ_kj b_j).

Energy. F = Σ_k ½ h_k (s_k − s̄_k)² over s = (κ1, κ2, τ), h = (B, B, C)/l_i. With
λ_k = h_k (s_k − s̄_k):  ∇F = Σ_k λ_k ∇s_k,  ∇²F = Σ_k h_k ∇s_k ∇s_kᵀ + ∇²(λ·s)|_λ fixed,
and λ·s = kb·V + λ3 τ, V = Σ_j ρ_j a_j + σ_j b_j with (ρ, σ) = λ1 (ρ1, σ1) + λ2 (ρ2, σ2):
one weighted Hessian instead of three. Its parts: kb·V at fixed V, f = 2g/χ with
g = V·(t0×t1), ∇²f = (2∇²g − f∇²χ − ∇f∇χᵀ − ∇χ∇fᵀ)/χ; the cross terms
J_kbᵀ J_V + J_Vᵀ J_kb; V's own curvature (above); −2λ3 ∇²φ from the derivatives of
atan2; the θ rows from ∂(kb·V)/∂θ_j = kb·W_j, W_j = −σ_j a_j + ρ_j b_j, and
∂²/∂θ_j² = −kb·V_j. The low-rank terms are summed as one product Yᵀ L of (S, 14, 6)
stacks of vectors.

From u to q: ∂t/∂e = (I − t tᵀ)/l =: P (symmetric) and Σ_i g_i ∂²t_i/∂e∂e = [3(g·t) t tᵀ
− g tᵀ − t gᵀ − (g·t) I]/l², so ∇_q F = P ∇_u F and ∇²_q F = P ∇²_u F P + that term per
edge. tests/test_rod.py checks gradient and Hessian against central differences.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EDGE_COLUMNS", "NODE_COLUMNS", "bend_twist_gradient", "bend_twist_hessian",
           "stretch_gradient", "stretch_hessian"]

_EYE3 = np.eye(3)
_EZ = np.array([0.0, 0.0, 1.0])
# ∂²D/∂t0∂t1 (the t0–t1 block; ∂²Q/∂t0∂t1 = ∂²χ/∂t0∂t1 = I)
_D2_DET_01 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
# constant linear maps of (t0, t1) (S, 6): ∇D = (t1y, −t1x, 0, −t0y, t0x, 0), ∇χ = (t1, t0),
# and the skew part 2 ∂(t0×t1)/∂(t0, t1) = [−2[t1]×, 2[t0]×] (3 × 6, flattened)
_GRAD_DET = np.zeros((6, 6))
_GRAD_DET[4, 0], _GRAD_DET[3, 1], _GRAD_DET[1, 3], _GRAD_DET[0, 4] = 1.0, -1.0, -1.0, 1.0
_SWAP = np.zeros((6, 6))
_SWAP[3:6, 0:3] = _SWAP[0:3, 3:6] = _EYE3
_SKEW_PAIR = np.zeros((6, 18))
for _k in range(3):
    _v = np.zeros(3)
    _v[_k] = 1.0
    _m = np.array([[0.0, -_v[2], _v[1]], [_v[2], 0.0, -_v[0]], [-_v[1], _v[0], 0.0]])
    _SKEW_PAIR[3 + _k] = np.hstack([-2.0 * _m, np.zeros((3, 3))]).ravel()  # t1 → −2[t1]×
    _SKEW_PAIR[_k] = np.hstack([np.zeros((3, 3)), 2.0 * _m]).ravel()  # t0 → 2[t0]×
_SKEW = np.zeros((3, 9))  # v → [v]× (flattened)
_SKEW[2, 1], _SKEW[1, 2], _SKEW[2, 3], _SKEW[0, 5], _SKEW[1, 6], _SKEW[0, 7] = (
    -1.0, 1.0, 1.0, -1.0, -1.0, 1.0)

#: columns of the per-edge array (N, 13) and of the per-node array (S, 10)
EDGE_COLUMNS = ("tx", "ty", "tz", "ax", "ay", "az", "bx", "by", "bz", "w", "length", "cos",
                "sin")
NODE_COLUMNS = ("kbx", "kby", "kbz", "chi", "p0", "p1", "q0", "q1", "det", "den")


def _outer(a, b):
    return a[..., :, None] * b[..., None, :]


def _dot(a, b):
    return (a * b).sum(axis=-1)


class _Stencils:
    """The per-stencil arrays of one state shared by its gradient and its Hessian.

    edge (N, 13), node (S, 10): the columns EDGE_COLUMNS and NODE_COLUMNS, computed by
    kirchhoff/rod.py for the energy."""

    def __init__(self, edge, node):
        self.n = n = node.shape[0]
        pairs = np.stack([edge[:-1], edge[1:]], axis=1)  # (S, 2 edges, 13)
        self.tp, self.ap, self.bp = pairs[..., 0:3], pairs[..., 3:6], pairs[..., 6:9]
        self.wp, self.lp, self.cp, self.sp = (pairs[..., 9], pairs[..., 10], pairs[..., 11],
                                              pairs[..., 12])
        self.kb, self.chi = node[:, 0:3], node[:, 3]
        self.p, self.q = node[:, 4:6], node[:, 6:8]  # a_j·kb, b_j·kb
        self.det, self.den = node[:, 8], node[:, 9]
        t01 = self.tp.reshape(n, 6)
        self.normal = self.tp + _EZ  # n_j = e_z + t_j, (S, 2, 3)
        self.kn = self.kb[:, 2:3] + _dot(self.kb[:, None, :], self.tp)  # kb·n_j, (S, 2)
        # J_kb = ∂kb/∂(t0, t1) = ([−2[t1]×, 2[t0]×] − kb ∇χᵀ)/χ, (S, 3, 6)
        self.dchi = t01 @ _SWAP  # ∇χ = (t1, t0)
        self.jkb = (((t01 @ _SKEW_PAIR).reshape(n, 3, 6) - _outer(self.kb, self.dchi))
                    * (1.0 / self.chi)[:, None, None])
        # ∇D, ∇Q over (t0, t1); ∇φ = (Q∇D − D∇Q)/(D² + Q²)
        self.ddet = t01 @ _GRAD_DET
        self.dden = self.dchi.copy()
        self.dden[:, 2] += 1.0
        self.dden[:, 5] += 1.0
        self.r2 = self.det * self.det + self.den * self.den
        self.dphi = ((self.den / self.r2)[:, None] * self.ddet
                     - (self.det / self.r2)[:, None] * self.dden)
        self.strain_gradients = self._strain_gradients()

    def _combination(self, rho, sig):
        """For coefficients ρ_j, σ_j (…, S, 2) of the frames of the two edges: ψ_j (…, S, 2),
        ∇ψ_j and ∇_t_j[kb·(ρ_j a_j + σ_j b_j)] at fixed kb (…, S, 2, 3) (module docstring)."""
        lead = (self.n,) + (1,) * (rho.ndim - 2)
        tx, ty, wp, kn = (x.reshape(lead + (2,)) for x in
                          (self.tp[..., 0], self.tp[..., 1], self.wp, self.kn))
        psi = wp * (rho * tx + sig * ty)
        dpsi = np.stack([wp * rho, wp * sig, -wp * psi], axis=-1)
        grad = -kn[..., None] * dpsi - psi[..., None] * self.kb.reshape(lead + (1, 3))
        return psi, dpsi, grad

    def _strain_gradients(self):
        """∇_u of (κ1, κ2, τ), (S, 3, 8)."""
        c, s = self.cp[:, None, :], self.sp[:, None, :]
        rho = np.concatenate([-0.5 * s, -0.5 * c], axis=1)  # (S, 2 strains, 2 edges)
        sig = np.concatenate([0.5 * c, -0.5 * s], axis=1)
        u = np.matmul(rho, self.ap) + np.matmul(sig, self.bp)  # κ_k = kb·U_k, (S, 2, 3)
        _, _, fgrad = self._combination(rho, sig)
        g = np.empty((self.n, 3, 8))
        g[:, 0:2, 0:6] = np.matmul(u, self.jkb) + fgrad.reshape(self.n, 2, 6)
        g[:, 0:2, 6:8] = rho * self.q[:, None, :] - sig * self.p[:, None, :]
        g[:, 2, 0:6] = -2.0 * self.dphi
        g[:, 2, 6], g[:, 2, 7] = -1.0, 1.0
        return g

    def to_q_gradient(self, gu):
        """∇_u → ∇_q (the chain through t = e/|e|), (S, 8)."""
        gt = gu[:, 0:6].reshape(-1, 2, 3)
        tg = _dot(self.tp, gt)
        gq = gu.copy()
        gq[:, 0:6] = ((gt - self.tp * tg[..., None]) / self.lp[..., None]).reshape(-1, 6)
        return gq

    def weighted_hessian(self, lam, hu):
        """Add ∇²_u (λ·s) at fixed λ (S, 3) to hu (S, 8, 8), in place."""
        n = self.n
        lam1, lam2, lam3 = lam[:, 0:1], lam[:, 1:2], lam[:, 2]
        c, s = self.cp, self.sp
        rho = -0.5 * (lam1 * s + lam2 * c)  # (S, 2)
        sig = 0.5 * (lam1 * c - lam2 * s)
        kb, chi, jkb = self.kb, self.chi, self.jkb
        inv = 1.0 / chi
        v = (np.matmul(rho[:, None, :], self.ap) + np.matmul(sig[:, None, :], self.bp))[:, 0]
        f = _dot(v, kb)
        psi, dpsi, _ = self._combination(rho, sig)
        df = np.matmul(v[:, None, :], jkb)[:, 0]  # ∇(kb·V) at fixed V, (S, 6)
        nu = np.matmul(self.normal, jkb)  # J_kbᵀ n_j, (S, 2, 6)
        r = (self.kn * self.wp)[..., None] * _EZ - kb[:, None, :]  # (S, 2, 3)
        # low-rank part Σ_m y_m l_mᵀ (S, 6, 6), as Yᵀ L with rows (S, 14, 6): kb·V at fixed
        # V (∇f, ∇χ), J_kbᵀ J_V + J_Vᵀ J_kb + V's own curvature (∇ψ_j, J_kb, ψ_j), and the
        # atan2's (∇D, ∇Q); with J_V,j = −n_j ∇ψ_jᵀ − ψ_j I, J_kbᵀ J_V + J_Vᵀ J_kb
        # = −Σ_j (ν_j Ψ_jᵀ + Ψ_j ν_jᵀ) − J_kbᵀ Dψ − Dψᵀ J_kb, ν_j = J_kbᵀ n_j, Dψ = [ψ_0 I, ψ_1 I]
        det, den, r2 = self.det, self.den, self.r2
        r4 = r2 * r2
        c66 = (-2.0 * lam3) * (-2.0 * den * det / r4)  # −2λ3 φ_DD (and φ_QQ = −φ_DD)
        c67 = (-2.0 * lam3) * ((det * det - den * den) / r4)  # −2λ3 φ_DQ
        lows, ys = np.empty((n, 14, 6)), np.empty((n, 14, 6))
        lows[:, 0], lows[:, 1] = df, self.dchi
        ys[:, 0], ys[:, 1] = -self.dchi * inv[:, None], -df * inv[:, None]
        psi_rows = np.zeros((n, 2, 6))  # Ψ_j: ∇ψ_j in the slot of t_j
        psi_rows[:, 0, 0:3], psi_rows[:, 1, 3:6] = dpsi[:, 0], dpsi[:, 1]
        z = -nu  # Z_j = r_j (slot j) − ν_j: V's curvature ∇ψ_j r_jᵀ + r_j ∇ψ_jᵀ and −ν_j
        z[:, 0, 0:3] += r[:, 0]
        z[:, 1, 3:6] += r[:, 1]
        lows[:, 2:4], ys[:, 2:4] = psi_rows, z
        lows[:, 4:6], ys[:, 4:6] = z, psi_rows
        lows[:, 6], lows[:, 7] = self.ddet, self.dden
        ys[:, 6] = c66[:, None] * self.ddet + c67[:, None] * self.dden
        ys[:, 7] = c67[:, None] * self.ddet - c66[:, None] * self.dden
        dpsi_m = (psi[:, None, :, None] * _EYE3[:, None, :]).reshape(n, 3, 6)  # Dψ
        lows[:, 8:11], ys[:, 8:11] = jkb, -dpsi_m
        lows[:, 11:14], ys[:, 11:14] = dpsi_m, -jkb
        htt = np.matmul(np.swapaxes(ys, 1, 2), lows)
        # full-rank t0–t1 block: 2∇²g/χ − f∇²χ/χ − 2λ3(φ_D ∇²D + φ_Q ∇²Q)
        phi_d, phi_q = den / r2, -det / r2
        b01 = ((v @ _SKEW).reshape(n, 3, 3) * (-2.0 * inv)[:, None, None]
               - (f * inv + 2.0 * lam3 * phi_q)[:, None, None] * _EYE3
               - (2.0 * lam3 * phi_d)[:, None, None] * _D2_DET_01)
        htt[:, 0:3, 3:6] += b01
        htt[:, 3:6, 0:3] += np.swapaxes(b01, 1, 2)
        hu[:, 0:6, 0:6] += htt
        # (t, θ_j): ∇_t (kb·W_j), W_j = −σ_j a_j + ρ_j b_j
        wj = -sig[..., None] * self.ap + rho[..., None] * self.bp  # (S, 2, 3)
        _, _, fw = self._combination(-sig, rho)
        col = np.matmul(wj, jkb)  # (S, 2, 6)
        col[:, 0, 0:3] += fw[:, 0]
        col[:, 1, 3:6] += fw[:, 1]
        hu[:, 6:8, 0:6] += col
        hu[:, 0:6, 6:8] += np.swapaxes(col, 1, 2)
        # (θ_j, θ_j): −kb·(ρ_j a_j + σ_j b_j)
        diag = rho * self.p + sig * self.q
        hu[:, 6, 6] -= diag[:, 0]
        hu[:, 7, 7] -= diag[:, 1]
        return hu

    def to_q_hessian(self, hu, gu):
        """∇²_u, ∇_u → ∇²_q: P ∇²_u P + Σ_i g_i ∂²t_i/∂e², (S, 8, 8)."""
        tp, inv = self.tp, 1.0 / self.lp
        tt = _outer(tp, tp)
        pm = np.zeros((self.n, 8, 8))
        proj = (_EYE3 - tt) * inv[..., None, None]  # (S, 2, 3, 3)
        pm[:, 0:3, 0:3], pm[:, 3:6, 3:6] = proj[:, 0], proj[:, 1]
        pm[:, 6, 6] = pm[:, 7, 7] = 1.0
        hq = np.matmul(np.matmul(pm, hu), pm)
        gt = gu[:, 0:6].reshape(-1, 2, 3)
        tg = _dot(tp, gt)
        gtt = _outer(gt, tp)
        curv = ((3.0 * tg)[..., None, None] * tt - gtt - np.swapaxes(gtt, -1, -2)
                - tg[..., None, None] * _EYE3) * (inv * inv)[..., None, None]
        hq[:, 0:3, 0:3] += curv[:, 0]
        hq[:, 3:6, 3:6] += curv[:, 1]
        return hq


def bend_twist_gradient(edge: np.ndarray, node: np.ndarray, lam: np.ndarray):
    """∇_q F (S, 8) of the bending-twisting energies, and the arrays shared with
    :func:`bend_twist_hessian`. edge (N, 13), node (S, 10): the state's per-edge and
    per-node arrays (EDGE_COLUMNS, NODE_COLUMNS); lam (S, 3) = h_k (s_k − s̄_k) = ∂F/∂s_k."""
    st = _Stencils(edge, node)
    gu = np.matmul(lam[:, None, :], st.strain_gradients)[:, 0]
    return st.to_q_gradient(gu), (st, gu)


def bend_twist_hessian(shared, lam: np.ndarray, stiff: np.ndarray) -> np.ndarray:
    """∇²_q F (S, 8, 8) (symmetric to rounding); stiff (S, 3) = h_k = ∂²F/∂s_k²;
    ``shared`` from :func:`bend_twist_gradient` at the same state and λ."""
    st, gu = shared
    gs = st.strain_gradients
    hu = np.matmul(np.swapaxes(gs * stiff[:, :, None], 1, 2), gs)
    st.weighted_hessian(lam, hu)
    return st.to_q_hessian(hu, gu)


def stretch_gradient(t, length, rest, k):
    """∇_e of K/(2 l̄) (|e| − l̄)² per edge, (N, 3)."""
    return (k / rest * (length - rest))[:, None] * t


def stretch_hessian(t, length, rest, k):
    """∇²_e of K/(2 l̄) (|e| − l̄)² per edge, (N, 3, 3): K/l̄ [t tᵀ + (1 − l̄/|e|)(I − t tᵀ)]."""
    tt = _outer(t, t)
    soft = (1.0 - rest / length)[:, None, None]
    return (k / rest)[:, None, None] * (tt + soft * (_EYE3 - tt))

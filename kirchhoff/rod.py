"""The Kirchhoff clamped rod: a discrete elastic rod (DER) implementing ``ClampedModel``.

Discretisation (Bergou et al. 2008, 2010). N straight edges between N + 1 nodes; one twist
angle θ_j per edge, the angle of the material frame (m1, m2) about the edge tangent t_j,
measured from a reference frame a(t_j). Dofs are interleaved per node,
``x = [x_0, θ_0, x_1, θ_1, …, θ_{N−1}, x_N]`` (mm, rad), 4N + 3 in all, so that the bending
and twisting stencil of interior node i is the contiguous block 4(i−1) … 4(i−1)+10.

Why this discretisation: the path follower wants an energy with an exact gradient and a
sparse Hessian of fixed pattern plus a set of clamped dofs, which is exactly what a DER is;
clamping the first and last edge (two nodes and one angle at each end) reproduces a clamped
end frame exactly; it converges at second order in the edge length; and a 9.5-coil rod
needs only ~10³ dofs. The end edges straddle the clamps: their midpoints are the clamped
sections s = 0 and s = L, and their frames the natural helix's end frames, exactly the FE
clamps of docs/outputs.md (the nodes h/2 beyond lie inside the mandrels).

Reference frames. Instead of reference frames carried in time (the usual DER state, which
would make E depend on the history), the reference frame of an edge is a fixed function of
its tangent: a(t) = P(e_z → t) e_x, the minimal rotation from the helix axis e_z to t
applied to e_x. Then
- E depends on x only, and the follower's dof vector is the whole state;
- the reference twist between edges i−1 and i has the closed form of the solid angle of the
  geodesic triangle (e_z, t_{i−1}, t_i), small and smooth for neighbouring edges, so the
  total twist is carried continuously by the θ's, never modulo 2π;
- the frame is equivariant under turns about e_z: turning a clamped edge by φ about the axis
  changes its θ by exactly +φ, so the top clamp value θ_top = θ_top(natural) + 2π(n − n0)
  accumulates the many turns of the protocol exactly.
The price is a gauge singularity at t = −e_z (a rod element pointing straight down): the
energy is ``inf`` there. On the protocols of this project (z ≥ z0 > 0) every tangent of a
helix, of either hand, and of a perversion between two has t_z > 0.

Energy (Kirchhoff law of the paper, eq. 2, in discrete form), N·mm:
    E = Σ_i B/(2 l_i) |κ_i − κ̄_i|² + C/(2 l_i) (τ_i − τ̄_i)² + Σ_j K/(2 l̄_j) (|e_j| − l̄_j)²
with κ_i the material curvature (integrated, dimensionless) at node i, τ_i the integrated
twist, l_i the Voronoi length, and κ̄_i, τ̄_i their values on the discrete natural helix, so
that E = 0 there exactly. The rod is inextensible in the limit K → ∞; K = stretch_factor·EA
([rod] stretch_factor, default 100: the loads are then within ~0.15% of the limit, which
tests/test_rod.py checks; 1000 made Newton need 5–17 iterations per step instead of 3–9,
its convergence region shrinking as the constraint stiffens). Gradient and Hessian are the
exact chain rule of this energy written out in :mod:`kirchhoff.rod_derivatives`,
vectorised over all stencils (dense (S, 8) and (S, 8, 8) arrays in the stencil
variables, S = N − 1), and evaluated by its compiled twin :mod:`kirchhoff.rod_kernel`
(the same arithmetic one stencil at a time: ~15× faster on the paper's rod, equal to
rounding), which also adds each stencil's share, with the stretching terms of its edges,
into the gradient and into the data of the fixed CSR pattern (each stencil's 11 × 11
block computed on its upper triangle and mirrored: H is exactly symmetric). They agree
with central differences of the energy to rounding (tests/test_rod.py). The last
evaluation is cached (as solver/hyperelastic.py's FERod does), so energy, gradient and
Hessian at the same x share one evaluation of the terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg.lapack as lapack
import scipy.sparse as sp

from kirchhoff import rod_derivatives as rd
from kirchhoff import rod_kernel as rk
from solver.model import Chirality, Loads
from solver.sparse_pattern import csr_on_pattern

__all__ = ["KirchhoffRod", "RodStiffness", "build_rod", "write_rod_results"]

#: Gauss–Newton steps of KirchhoffRod.retract's return to the linearised edge lengths:
#: the lengths' error after x + dx is O(|de|²) and each step squares it
RETRACT_STEPS = 2


# ---------------------------------------------------------------------------- vector algebra
# Vectors are 3-tuples of components, each an (N,) array (the energy's one code path; the
# derivatives in kirchhoff/rod_derivatives.py reuse its intermediate arrays).


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _gauge_frame(t):
    """Reference frame (a, b) of a unit tangent t: P(e_z → t) applied to e_x and e_y."""
    tx, ty, tz = t
    w = 1.0 / (1.0 + tz)
    a = (1.0 - tx * tx * w, -tx * ty * w, -tx)
    b = (-tx * ty * w, 1.0 - ty * ty * w, -ty)
    return a, b


def _reference_twist_parts(t0, t1, dot):
    """(D, Q) of the reference twist −2 atan2(D, Q), given dot = t0·t1 (the derivatives
    of kirchhoff/rod_derivatives.py need D and Q themselves)."""
    return t0[0] * t1[1] - t0[1] * t1[0], 1.0 + t0[2] + t1[2] + dot


def _reference_twist(t0, t1):
    """Twist, rad, of a(t1) relative to a(t0) parallel-transported from t0 to t1: minus the
    signed solid angle of the geodesic triangle (e_z, t0, t1), tan(Ω/2) = det/(1 + Σ dots)."""
    det, den = _reference_twist_parts(t0, t1, _dot(t0, t1))
    return -2.0 * np.arctan2(det, den)


def _unit(e):
    length = np.sqrt(_dot(e, e))
    inv = 1.0 / length
    return _scale(e, inv), length


def _edge_terms(e, th):
    """Per-edge arrays of the energy: |e|, t = e/|e|, w = 1/(1 + t_z), the gauge frame
    (a, b) of t, cos θ and sin θ (e a 3-tuple of (m,) arrays, th (m,))."""
    t, length = _unit(e)
    a, b = _gauge_frame(t)
    return {"e": e, "length": length, "t": t, "w": 1.0 / (1.0 + t[2]), "a": a, "b": b,
            "theta": th, "cos": np.cos(th), "sin": np.sin(th)}


def _slice_terms(terms, sl):
    return {k: tuple(c[sl] for c in v) if isinstance(v, tuple) else v[sl]
            for k, v in terms.items()}


def _node_terms(n0, n1):
    """Per-node arrays from the edge terms n0, n1 of the edges before and after it:
    kb, χ = 1 + t0·t1, p_j = a_j·kb, q_j = b_j·kb, the reference twist's D and Q, and the
    strains κ1, κ2, τ (see node_strains)."""
    t0, t1 = n0["t"], n1["t"]
    dot = _dot(t0, t1)
    chi = 1.0 + dot
    kb = _scale(_cross(t0, t1), 2.0 / chi)
    a0, b0, a1, b1 = n0["a"], n0["b"], n1["a"], n1["b"]
    # kb in the reference frames first (these depend on the positions only), then turned
    # by the twist angles: m1 = cos θ a + sin θ b, m2 = −sin θ a + cos θ b
    p0, q0, p1, q1 = _dot(a0, kb), _dot(b0, kb), _dot(a1, kb), _dot(b1, kb)
    c0, s0, c1, s1 = n0["cos"], n0["sin"], n1["cos"], n1["sin"]
    kappa1 = 0.5 * ((c0 * q0 - s0 * p0) + (c1 * q1 - s1 * p1))
    kappa2 = -0.5 * ((c0 * p0 + s0 * q0) + (c1 * p1 + s1 * q1))
    # reference twist (_reference_twist, its D and Q kept for the derivatives)
    det, den = _reference_twist_parts(t0, t1, dot)
    tau = n1["theta"] - n0["theta"] + -2.0 * np.arctan2(det, den)
    return {"dot": dot, "chi": chi, "kb": kb, "p": (p0, p1), "q": (q0, q1), "det": det,
            "den": den, "strains": (kappa1, kappa2, tau)}


def node_strains(e0, e1, th0, th1):
    """Material curvature (κ1, κ2) and twist τ at the node between edges e0 and e1.

    e0, e1: edge vectors (mm) as 3-tuples; th0, th1: their twist angles (rad). Integrated
    (dimensionless) strains: κ = 2 t0×t1/(1 + t0·t1) in the mean material frame of the two
    edges, τ = θ1 − θ0 + reference twist.
    """
    return _node_terms(_edge_terms(e0, th0), _edge_terms(e1, th1))["strains"]


# ---------------------------------------------------------------------------- the model


@dataclass(frozen=True)
class RodStiffness:
    """Kirchhoff stiffnesses of the rod: bending B and twisting C (N·mm²), and the
    stretching stiffness K (N) of the inextensibility penalty."""

    bending: float
    twisting: float
    stretching: float


def _helix_nodes(radius, c, chirality, theta):
    """Points r(θ) = (R cos θ, χ R sin θ, c θ) of the natural helix, (m, 3), mm."""
    return np.column_stack([radius * np.cos(theta), chirality * radius * np.sin(theta),
                            c * theta])


def _rotation_z(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class KirchhoffRod:
    """A clamped discrete Kirchhoff rod of the natural helix of ``geometry``.

    Implements :class:`solver.model.ClampedModel`. Built with :meth:`from_case` or
    :func:`build_rod`. Attributes: ``n_edges`` N, ``n_dofs`` = 4N + 3, ``clamped`` (the
    14 dofs of the first and last edge), ``s`` (N + 1,) natural arclength of the nodes, mm,
    ``stiffness`` (B, C, K), ``h`` = L/(N − 1) the edge length, mm.
    """

    def __init__(self, geometry, stiffness: RodStiffness, n_edges: int):
        if n_edges < 3:
            raise ValueError("a clamped rod needs at least 3 edges")
        self.geometry = geometry
        self.stiffness = stiffness
        self.n_edges = n = int(n_edges)
        self.n_nodes = n + 1
        self.n_dofs = 4 * n + 3
        self.length = geometry.length
        # the first and last edges straddle the clamps: their midpoints are the clamped
        # sections s = 0 and s = L, so the N − 1 free intervals of length h = L/(N − 1)
        # fill the rod exactly (clamping a whole end edge would lose h of the rod's length)
        self.h = self.length / (n - 1)
        self.s_nodes = (np.arange(n + 1) - 0.5) * self.h
        self.s = np.concatenate([[0.0], self.s_nodes[1:-1], [self.length]])
        self._pos = (4 * np.arange(n + 1))[:, None] + np.arange(3)  # (N+1, 3) position dofs
        self._theta = 4 * np.arange(n) + 3  # (N,) twist dofs
        self.bottom_dofs = np.concatenate([self._pos[0], [self._theta[0]], self._pos[1]])
        self.top_dofs = np.concatenate([self._pos[n - 1], [self._theta[n - 1]], self._pos[n]])
        self.clamped = np.concatenate([self.bottom_dofs, self.top_dofs])

        x_nat = self._natural_dofs()
        self._x_natural = x_nat
        self._x_ref_clamp = x_nat[self.clamped].copy()
        nodes = x_nat[self._pos]
        self.rest_lengths = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
        self.voronoi_lengths = 0.5 * (self.rest_lengths[:-1] + self.rest_lengths[1:])
        k1, k2, tw = node_strains(*self._stencil_arrays(x_nat))
        self.natural_strains = np.column_stack([k1, k2, tw])  # (N−1, 3), dimensionless
        self._build_pattern()

    # -- construction
    @classmethod
    def from_case(cls, case) -> KirchhoffRod:
        return build_rod(case.geometry, case.material, case.rod.elements_per_coil,
                         case.rod.stretch_factor)

    def _natural_dofs(self) -> np.ndarray:
        g = self.geometry
        n = self.n_edges
        x = np.zeros(self.n_dofs)
        if g.straight:
            nodes = np.column_stack([np.zeros(n + 1), np.zeros(n + 1), self.s_nodes])
            normals = np.tile([1.0, 0.0, 0.0], (n, 1))
        else:
            theta = self.s_nodes / self.length * g.theta_max
            nodes = _helix_nodes(g.radius, g.c, g.chirality, theta)
            mid = 0.5 * (theta[:-1] + theta[1:])
            # principal normal at the edge midpoint: exactly ⊥ to the chord by symmetry
            normals = np.column_stack([-np.cos(mid), -g.chirality * np.sin(mid),
                                       np.zeros(n)])
        x[self._pos] = nodes
        t = np.diff(nodes, axis=0)
        t /= np.linalg.norm(t, axis=1)[:, None]
        a, b = _gauge_frame(tuple(t.T))
        # unwrapped, so that the natural twists θ_i − θ_{i−1} + m_i are the small ones
        x[self._theta] = np.unwrap(np.arctan2(_dot(normals.T, b), _dot(normals.T, a)))
        return x

    def _build_pattern(self):
        """Fixed sparsity pattern: the COO entries of all stencils mapped once to CSR, and
        for each bending stencil the CSR index of each pair of its 11 dofs, where
        kirchhoff.rod_kernel.scatter_hessian adds the stencil's Hessian (the stretching
        stencil of edge j lies inside the bending stencil of node j + 1, as its e0; the
        last edge as e1 of the last node: its derivatives are added there)."""
        n = self.n_edges
        bend = 4 * np.arange(n - 1)[:, None] + np.arange(11)  # (N−1, 11)
        stretch = np.concatenate([self._pos[:-1], self._pos[1:]], axis=1)  # (N, 6)
        rows = np.concatenate([np.repeat(bend, 11, axis=1).ravel(),
                               np.repeat(stretch, 6, axis=1).ravel()])
        cols = np.concatenate([np.tile(bend, (1, 11)).ravel(), np.tile(stretch, (1, 6)).ravel()])
        key = rows.astype(np.int64) * self.n_dofs + cols
        uniq, coo_to_csr = np.unique(key, return_inverse=True)
        r, c = np.divmod(uniq, self.n_dofs)
        self._csr_indptr = np.searchsorted(r, np.arange(self.n_dofs + 1)).astype(np.int32)
        self._csr_indices = c.astype(np.int32)
        n_bend = bend.shape[0] * 121
        self._bend_positions = np.ascontiguousarray(
            coo_to_csr[:n_bend].reshape(-1, 11, 11), dtype=np.int64)
        stiff = np.array([self.stiffness.bending, self.stiffness.bending,
                          self.stiffness.twisting])
        self._strain_stiffness = stiff[None, :] / self.voronoi_lengths[:, None]  # (N−1, 3)
        self._cache = None
        self._chirality = None  # (x, Chirality) of the last chirality(x)

    # -- helpers on states
    def _stencil_arrays(self, x):
        """Stencil variables (e0, e1, θ0, θ1) of all interior nodes, plain arrays."""
        nodes = x[self._pos]
        e = np.diff(nodes, axis=0)
        th = x[self._theta]
        return tuple(e[:-1].T), tuple(e[1:].T), th[:-1], th[1:]

    def nodes(self, x: np.ndarray) -> np.ndarray:
        """Node positions (N + 1, 3), mm; the first and last lie h/2 inside the mandrels."""
        return x[self._pos]

    def centerline(self, x: np.ndarray) -> np.ndarray:
        """The rod's centerline from s = 0 to s = L at the stations ``self.s``, (N + 1, 3),
        mm: the clamped sections (midpoints of the end edges) and the interior nodes."""
        p = x[self._pos].copy()
        p[0] = 0.5 * (p[0] + p[1])
        p[-1] = 0.5 * (p[-2] + p[-1])
        return p

    def diagnose(self, x: np.ndarray) -> str:
        """Why a state may be a dead end for the solvers (solver/model.py's optional
        ``diagnose``): an edge at the frame's gauge singularity t = −e_z, where E is inf
        just beyond (the module docstring), and self-contact (a negative
        mesh.contact.contact_gap, which this rod does not resist). '' if neither."""
        from mesh.contact import contact_gap

        notes = []
        with np.errstate(divide="ignore", invalid="ignore"):
            tz = _unit(tuple(np.diff(self.nodes(x), axis=0).T))[0][2]
        worst = int(np.argmin(tz))
        if tz[worst] < -0.999:
            notes.append(f"edge {worst} of {tz.size} points straight down (t_z = "
                         f"{tz[worst]:.6f}), at the rod frame's singularity t = −e_z")
        gap = contact_gap(self.centerline(x), self.s, self.geometry.thickness)
        if gap < 0:
            notes.append(f"the rod passes through itself (contact gap {gap:.3g} mm)")
        return "; ".join(notes)

    def twist_angles(self, x: np.ndarray) -> np.ndarray:
        """Edge twist angles θ (N,), rad."""
        return x[self._theta]

    def strains(self, x: np.ndarray) -> np.ndarray:
        """(κ1, κ2, τ) per unit length at the interior nodes, (N − 1, 3), 1/mm."""
        k1, k2, tw = node_strains(*self._stencil_arrays(x))
        return np.column_stack([k1, k2, tw]) / self.voronoi_lengths[:, None]

    def _admissible(self, x, terms) -> bool:
        if not np.all(np.isfinite(x)) or np.any(terms["length"] <= 1e-9 * self.rest_lengths):
            return False
        # gauge singularity at t = −e_z; curvature binormal singular at a hairpin t0 = −t1
        return bool(np.all(terms["t"][2] > -1 + 1e-6) and np.all(terms["dot"] > -1 + 1e-6))

    # -- energy and derivatives
    def _evaluate(self, x, level):
        """The shared terms of x, with the gradient (level 1) and the Hessian (level 2)
        added as asked; the last x is cached, so energy, gradient and Hessian at one x
        cost one evaluation of the terms."""
        x = np.asarray(x, dtype=float)
        ev = self._cache
        if ev is None or not np.array_equal(x, ev["x"]):
            ev = self._cache = self._terms(x)
        if level >= 1 and "gradient" not in ev:
            self._add_gradient(ev)
        if level >= 2 and "hessian_data" not in ev:
            self._add_hessian(ev)
        return ev

    def _terms(self, x):
        """Per-edge and per-node arrays of x and the stencils' energies, plain arrays."""
        edges = np.diff(x[self._pos], axis=0)
        th = x[self._theta]
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = _edge_terms(tuple(edges.T), th)
            nodes = _node_terms(_slice_terms(terms, slice(None, -1)),
                                _slice_terms(terms, slice(1, None)))
        terms.update(nodes)
        b, c, k = self.stiffness.bending, self.stiffness.twisting, self.stiffness.stretching
        k1, k2, tw = nodes["strains"]
        bar = self.natural_strains
        d1, d2, dt = k1 - bar[:, 0], k2 - bar[:, 1], tw - bar[:, 2]
        lv = self.voronoi_lengths
        e_bt = (d1 * d1 + d2 * d2) * (0.5 * b / lv) + dt * dt * (0.5 * c / lv)
        stretch = terms["length"] - self.rest_lengths
        e_st = stretch * stretch * (0.5 * k / self.rest_lengths)
        admissible = self._admissible(x, terms)
        return {"x": x.copy(), "terms": terms, "deviation": np.column_stack([d1, d2, dt]),
                "energy": float(e_bt.sum() + e_st.sum()) if admissible else math.inf}

    def _add_gradient(self, ev):
        t = ev["terms"]
        edge = np.stack([*t["t"], *t["a"], *t["b"], t["w"], t["length"], t["cos"], t["sin"]],
                        axis=1)  # rd.EDGE_COLUMNS
        node = np.stack([*t["kb"], t["chi"], *t["p"], *t["q"], t["det"], t["den"]],
                        axis=1)  # rd.NODE_COLUMNS
        lam = self._strain_stiffness * ev["deviation"]  # dE_i/d(κ1, κ2, τ)
        g_loc = rk.bend_twist_gradient(edge, node, lam)
        tangents = np.ascontiguousarray(edge[:, 0:3])
        g_st = rd.stretch_gradient(tangents, t["length"], self.rest_lengths,
                                   self.stiffness.stretching)
        # edge j: e0 of node j + 1, the last also e1 of the last node (see _build_pattern)
        ev["gradient"] = rk.scatter_gradient(g_loc, g_st, self.n_dofs)
        ev["shared"] = (edge, node, lam, tangents)

    def _add_hessian(self, ev):
        edge, node, lam, t = ev["shared"]
        h_loc = rk.bend_twist_hessian(edge, node, lam, self._strain_stiffness)
        ev["hessian_data"] = rk.scatter_hessian(
            h_loc, t, ev["terms"]["length"], self.rest_lengths, self.stiffness.stretching,
            self._bend_positions, self._csr_indices.size)

    def _hessian_matrix(self, ev) -> sp.csr_matrix:
        # on the pattern's own arrays, flagged canonical: the solver's layers then know
        # the pattern by identity instead of comparing and scanning 57 k indices at each
        # of a protocol's ~4 000 tangents (solver.sparse_pattern)
        return csr_on_pattern(ev["hessian_data"].copy(), self._csr_indptr, self._csr_indices,
                              (self.n_dofs, self.n_dofs))

    def energy(self, x: np.ndarray) -> float:
        """Stored energy, N·mm (inf where x is inadmissible, see _admissible)."""
        return self._evaluate(x, 0)["energy"]

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """dE/dx, (n_dofs,), N (positions) and N·mm (angles)."""
        return self._evaluate(x, 1)["gradient"].copy()

    def gradient_and_hessian(self, x: np.ndarray):
        ev = self._evaluate(x, 2)
        return ev["gradient"].copy(), self._hessian_matrix(ev)

    def hessian(self, x: np.ndarray) -> sp.csr_matrix:
        """d²E/dx², symmetric CSR with a fixed pattern, N/mm (mixed units for angles)."""
        return self._hessian_matrix(self._evaluate(x, 2))

    def energy_gradient(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        ev = self._evaluate(x, 1)
        return ev["energy"], ev["gradient"].copy()

    def energy_gradient_hessian(self, x: np.ndarray):
        """Energy, gradient and Hessian from one evaluation."""
        ev = self._evaluate(x, 2)
        return ev["energy"], ev["gradient"].copy(), self._hessian_matrix(ev)

    # -- clamps and loads
    def natural_state(self) -> np.ndarray:
        return self._x_natural.copy()

    def clamp_values(self, n: float, z: float) -> np.ndarray:
        """x[clamped] at (n, z): bottom edge fixed; top edge turned about e_z by
        φ = 2π(n − n0) and lifted by z − z0; its twist angle advanced by φ (frame
        equivariance, module docstring), so many turns accumulate exactly."""
        g = self.geometry
        phi = 2 * math.pi * (n - g.coils)
        out = self._x_ref_clamp.copy()
        top = out[7:].copy()
        rz = _rotation_z(phi)
        lift = np.array([0.0, 0.0, z - g.z0])
        top[0:3] = rz @ top[0:3] + lift
        top[4:7] = rz @ top[4:7] + lift
        top[3] += phi
        out[7:] = top
        return out

    def _end_loads(self, x, gradient, dofs):
        """Axial moment (N·mm) and force (N) of the reactions at one clamp's dofs."""
        p = x[dofs[[0, 1, 2, 4, 5, 6]]].reshape(2, 3)
        f = gradient[dofs[[0, 1, 2, 4, 5, 6]]].reshape(2, 3)
        torque = float(np.sum(p[:, 0] * f[:, 1] - p[:, 1] * f[:, 0]) + gradient[dofs[3]])
        return torque, float(f[:, 2].sum())

    def loads(self, x: np.ndarray, gradient: np.ndarray) -> Loads:
        """M and T at both mandrels: moment about e_z of the reaction forces at the
        clamped nodes (current positions) plus the reaction moment of the clamped twist
        angle (whose value moves one-for-one with the mandrel's turn)."""
        m_top, t_top = self._end_loads(x, gradient, self.top_dofs)
        m_bot, t_bot = self._end_loads(x, gradient, self.bottom_dofs)
        return Loads(torque=m_top, tension=t_top, torque_bottom=m_bot, tension_bottom=t_bot)

    def chirality(self, x: np.ndarray) -> Chirality:
        """Local handedness along the centerline (mesh.rodgeometry's one definition).

        alpha and the handedness are those of the default filter. The perversions are
        counted ignoring runs of one handedness shorter than one coil (L/|n0|): the
        clamps impose the natural helix's end frame, so 0.3–0.5 coil next to each clamp
        keeps the natural winding sense whatever the state (measured on the paper's rod);
        with the default filter (2% of L) these boundary layers count as two extra
        perversions, and the injection was classified as a 0 → 2 'snap'. They do belong
        to α (natural-handed length): on the paper's rod at n = 0 the rod's α is 0.519
        with them and 0.464 without, the biphasic model's 0.535."""
        from mesh.rodgeometry import clamped_rod_chirality

        # the last answer is kept: the follower asks it of each state up to three times
        # (its step's branch check, the state's output, the next step's check)
        x = np.asarray(x, dtype=float)
        last = self._chirality
        if last is not None and np.array_equal(x, last[0]):
            return last[1]
        coil = self.length / max(abs(self.geometry.coils), 1.0)
        result = clamped_rod_chirality(self.s, self.centerline(x), self.geometry.chirality,
                                       self.length, coil)
        self._chirality = (x.copy(), result)
        return result

    # -- the solvers' update (optional ClampedModel extension, solver/model.py)
    def retract(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """x moved by the increment dx, the edges' lengths kept at their linearised
        values: x + dx, then the smallest move of the free nodes (Gauss–Newton steps,
        RETRACT_STEPS of them) that makes |e_j| = |e_j| + t_j·de_j again for every edge
        with a free node. The clamped dofs get x + dx exactly (the solvers pass dx = 0
        there), the twist angles x + dx.

        Why: a step that turns an edge by δ lengthens it by |e|δ²/2 at second order, and
        the stretching stiffness K/l ~ 3·10³ N/mm (the inextensibility penalty) returns
        that as the next iterate's residual, so Newton zig-zagged between 1e-3 and
        1e-4 N for 5–10 iterations a step on fig3's plateau, and failed on steps of
        0.06 turn. Kept to the linearised lengths, the same steps converge in 4–6
        iterations (benchmarks/rod_bench.py retract). The move is −Jᵀ(JJᵀ)⁻¹c with J
        the lengths' Jacobian over the free nodes: JJᵀ is tridiagonal (neighbouring
        edges share a node), one LAPACK dptsv per step; the move is O(|de|²), so the
        update agrees with x + dx to first order and Newton stays quadratic."""
        x = np.asarray(x, dtype=float)
        y = x + dx
        p_old, p = x[self._pos], y[self._pos]
        e_old = np.diff(p_old, axis=0)[1:-1]  # edges 1 … N−2: at least one free node
        length = np.sqrt(_dot(e_old.T, e_old.T))
        t_old = e_old / length[:, None]
        target = length + np.einsum("ij,ij->i", t_old, np.diff(p, axis=0)[1:-1] - e_old)
        free = p[2:-2]  # nodes 2 … N−2 (a view into p)
        for _ in range(RETRACT_STEPS):
            e = np.diff(p, axis=0)[1:-1]
            now = np.sqrt(_dot(e.T, e.T))
            t = e / now[:, None]
            # JJᵀ: diagonal = free end nodes per edge (1 at the two end edges, else 2),
            # off-diagonal −t_j·t_{j+1} over the shared (free) node
            diag = np.full(now.size, 2.0)
            diag[0] = diag[-1] = 1.0
            off = -np.einsum("ij,ij->i", t[:-1], t[1:])
            _, _, mu, info = lapack.dptsv(diag, off, now - target)
            if info != 0:  # not positive definite (a straight, taut chain): no move
                break
            # −Jᵀμ at the free node k: μ_k t_k − μ_{k−1} t_{k−1} (edges k−1 in, k out)
            free += mu[1:, None] * t[1:] - mu[:-1, None] * t[:-1]
        y[self._pos] = p
        y[self.clamped] = x[self.clamped] + np.asarray(dx)[self.clamped]
        return y

    @cached_property
    def free(self) -> np.ndarray:
        mask = np.ones(self.n_dofs, dtype=bool)
        mask[self.clamped] = False
        return np.flatnonzero(mask)


def build_rod(geometry, material, elements_per_coil: int,
              stretch_factor: float = 100.0) -> KirchhoffRod:
    """The clamped Kirchhoff rod of a natural helix.

    B = E π d⁴/64, C = B/(1 + ν) (docs/outputs.md); stretching stiffness
    K = stretch_factor · E π d²/4 (the inextensible limit is K → ∞).
    elements_per_coil: edges per coil (per pitch length for a straight rod).
    """
    bending = material.youngs_modulus * geometry.second_moment
    twisting = bending / (1.0 + material.poisson_ratio)
    stretching = stretch_factor * material.youngs_modulus * geometry.area
    # elements = the N − 1 free intervals between the clamped sections
    n_elements = max(2, int(round(elements_per_coil * abs(geometry.coils))))
    return KirchhoffRod(geometry, RodStiffness(bending, twisting, stretching), n_elements + 1)


def write_rod_results(case, results_dir, on_progress=None, **options):
    """Run the case's protocol on this rod with the shared path follower and write
    results/rod.csv and the ParaView series rod.pvd + rod_NNNNN.vtp; returns their paths.
    See :func:`kirchhoff.rod_output.write_rod_results` (imported here lazily: that module
    imports this one)."""
    from kirchhoff.rod_output import write_rod_results as run

    return run(case, results_dir, on_progress, **options)

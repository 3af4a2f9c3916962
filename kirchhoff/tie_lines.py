"""Tie lines of the biphasic model: the pairs of (+) and (−) helices that can coexist.

In the plane of the uniform-helix variables p = (ω, u) (kirchhoff/helix_energy.py), a rod
that is a fraction α of helix P = (ω+, u+) of the natural handedness and 1 − α of helix
Q = (ω−, u−) of the inverted one has, per unit length,

    energy  α f+(P) + (1 − α) f−(Q)                                   eq. (1)
    state   q = α P + (1 − α) Q = (2π n / L, z / L)                   eqs. (3a), (3b)

so the state q lies on the segment [Q, P]. Stationarity of the Lagrangian in P, Q and α
(eqs. (4a)–(4c) and (5)) says that the tangent planes of f+ at P and of f− at Q are one
and the same plane:

    ∇f+(P) = ∇f−(Q) = (M, T)                 (equal torque and tension, eqs. (4))
    f+(P) − P·∇f+(P) = f−(Q) − Q·∇f−(Q)      (equal "Legendre transform", eq. (5))

These three equations in the four unknowns (P, Q) do not contain the state q at all: they
define a one-parameter family of segments, the tie lines, and every mixed state is a
point on one of them, with the loads of that tie line. This module traces the family
once by pseudo-arclength continuation from the one tie line known in closed form, the
natural one (T = M = 0, P = natural helix, Q = natural helix turned upside down), and
then answers every question about the mixed state (which tie line passes through q,
where its ends cross a given height, where τ− = 0) by bracketing on the traced family and
a Newton refinement that starts inside the bracket.

Units: dimensionless, as in helix_energy (ω in units of k0, loads in B k0 and B k0²).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from kirchhoff.helix_energy import energy, energy_and_derivatives, gradient

__all__ = [
    "TieLineFamily",
    "tie_residual",
    "trace_family",
    "family",
    "solve_tie_fixed",
    "solve_through",
    "tie_through",
    "tie_at_height",
    "boundary_crossings",
    "natural_tie_line",
    "check_tie",
    "mixed_energy",
    "TieLineError",
    "beyond_family",
]

# Columns of a tie line vector x = (ω+, u+, ω−, u−).
W_PLUS, U_PLUS, W_MINUS, U_MINUS = 0, 1, 2, 3

_NEWTON_TOL = 1e-13  # on the Newton step, in units where P, Q are O(1): near machine precision
_NEWTON_MAXIT = 30


class TieLineError(RuntimeError):
    """The tie-line family could not be traced or a tie line not be refined."""


@dataclass(frozen=True)
class TieLineFamily:
    """The traced tie lines of one rod (dimensionless parameters Γ and u0 = z0/L).

    points (m, 4): (ω+, u+, ω−, u−) of each traced tie line, ordered by u+ ascending;
    loads  (m, 2): (M, T) of each, in units of B k0 and B k0².
    Both u+ and u− increase strictly along the family (checked when tracing), so either
    end height parametrises it.
    """

    gamma: float
    u0: float
    points: np.ndarray
    loads: np.ndarray


# ------------------------------------------------------------------ the tie equations


def tie_residual(x, gamma, u0):
    """Residual (3,) of the common-tangent equations at x = (ω+, u+, ω−, u−), and its
    Jacobian (3, 4)."""
    wp, up, wm, um = x
    fp, (mp, tp), (hp_ww, hp_wu, hp_uu) = energy_and_derivatives(wp, up, 1.0, gamma, u0)
    fm, (mm, tm), (hm_ww, hm_wu, hm_uu) = energy_and_derivatives(wm, um, -1.0, gamma, u0)
    r = np.array([mp - mm, tp - tm, (fp - wp * mp - up * tp) - (fm - wm * mm - um * tm)])
    # d/dP of f − P·∇f is −H P (the gradient terms cancel).
    jac = np.array([
        [hp_ww, hp_wu, -hm_ww, -hm_wu],
        [hp_wu, hp_uu, -hm_wu, -hm_uu],
        [-(wp * hp_ww + up * hp_wu), -(wp * hp_wu + up * hp_uu),
         wm * hm_ww + um * hm_wu, wm * hm_wu + um * hm_uu],
    ])
    return r, jac


def _admissible(x) -> bool:
    """Both helices inside the domain of their branch: ω+ > 0 > ω−, |u±| < 1."""
    return bool(
        np.all(np.isfinite(x)) and x[W_PLUS] > 0 > x[W_MINUS]
        and abs(x[U_PLUS]) < 1 and abs(x[U_MINUS]) < 1
    )


def _null_vector(jac, previous=None):
    """Unit tangent of the family: the null vector of the 3 × 4 Jacobian, oriented along
    ``previous`` (or with du+ > 0 when there is none)."""
    t = np.linalg.svd(jac)[2][-1]
    ref = previous if previous is not None else np.array([0.0, 1.0, 0.0, 0.0])
    return -t if t @ ref < 0 else t


# ------------------------------------------------------------------ tracing the family


def _trace_branch(gamma, u0, direction, h_max, u_limit, max_steps=20000):
    """Pseudo-arclength continuation from the natural tie line, one way (direction ±1)."""
    x = np.array([1.0, u0, -1.0, -u0])
    _, jac = tie_residual(x, gamma, u0)
    t = direction * _null_vector(jac)
    h = 0.25 * h_max
    rows = [x.copy()]
    for _ in range(max_steps):
        if max(abs(x[U_PLUS]), abs(x[U_MINUS])) >= u_limit:
            break
        accepted = False
        while h >= 1e-10:
            y = x + h * t  # predictor along the tangent
            its = 0
            ok = False
            while its < 12 and _admissible(y):
                r, jac = tie_residual(y, gamma, u0)
                # Keller's arclength condition keeps the corrector on the plane ⟂ t at h.
                a = np.vstack([jac, t])
                dy = np.linalg.solve(a, -np.append(r, t @ (y - x) - h))
                y = y + dy
                its += 1
                if np.max(np.abs(dy)) < _NEWTON_TOL:
                    ok = _admissible(y)
                    break
            if ok:
                accepted = True
                break
            h *= 0.5
        if not accepted:
            break
        _, jac = tie_residual(y, gamma, u0)
        t = _null_vector(jac, t)
        x = y
        rows.append(x.copy())
        # Step control from the corrector's effort; the table only seeds Newton, so it
        # need not be dense, but h_max keeps interpolated seeds within Newton's basin.
        h = min(h * 1.5, h_max) if its <= 3 else (h * 0.5 if its >= 7 else h)
    return np.array(rows)


def trace_family(gamma: float, u0: float, *, h_max: float = 0.01,
                 u_limit: float = 1 - 1e-5) -> TieLineFamily:
    """Trace the tie-line family of a rod with Γ = ``gamma`` and z0/L = ``u0``.

    Both ways from the natural tie line, until one end helix becomes straight
    (|u±| ≥ ``u_limit``: its (+) end reaches the straight untwisted rod at z/L → 1).
    The default stops at 1 − 1e-5: the last decades towards the wall, where f_uu ∝ 1/s³,
    cost many small steps (1 − 1e-6 triples the tracing time and adds 3e-4 of height).
    Raises TieLineError if u+ or u− is not strictly increasing along the result (the mixed
    region's boundaries would then not be single-valued in z, which this model assumes).
    """
    if not (0 < u0 < 1):
        raise TieLineError(f"z0/L = {u0} must be in (0, 1) for a helix")
    up = _trace_branch(gamma, u0, +1, h_max, u_limit)
    down = _trace_branch(gamma, u0, -1, h_max, u_limit)
    points = np.vstack([down[::-1], up[1:]])
    if points[0, U_PLUS] > points[-1, U_PLUS]:
        points = points[::-1]
    for col, name in ((U_PLUS, "u+"), (U_MINUS, "u-")):
        if not np.all(np.diff(points[:, col]) > 0):
            raise TieLineError(f"{name} is not monotone along the tie-line family "
                               f"(Γ = {gamma}, z0/L = {u0}): the biphasic model's mixed "
                               "region is not a simple band here")
    m, t = gradient(points[:, W_PLUS], points[:, U_PLUS], 1.0, gamma, u0)
    return TieLineFamily(gamma=float(gamma), u0=float(u0), points=points,
                         loads=np.column_stack([m, t]))


@functools.lru_cache(maxsize=32)
def family(gamma: float, u0: float) -> TieLineFamily:
    """The traced family of (Γ, z0/L), traced once per process and reused."""
    return trace_family(gamma, u0)


# ------------------------------------------------------------------ Newton refinements


def solve_tie_fixed(x_start, column: int, value: float, gamma: float, u0: float):
    """The tie line with x[column] = value, by Newton from ``x_start`` (3 × 3 system).

    Returns the (4,) vector, or None when Newton does not converge to an admissible pair.
    """
    x = np.array(x_start, dtype=float)
    x[column] = value
    free = [i for i in range(4) if i != column]
    for _ in range(_NEWTON_MAXIT):
        if not _admissible(x):
            return None
        r, jac = tie_residual(x, gamma, u0)
        dx = np.linalg.solve(jac[:, free], -r)
        x[free] += dx
        if np.max(np.abs(dx)) < _NEWTON_TOL:
            return x if _admissible(x) else None
    return None


def solve_through(q, x_start, alpha_start, gamma, u0):
    """The tie line through the state q = (ω, u) and the fraction α on it.

    Newton on the five unknowns (P, Q, α): three tie equations and α P + (1 − α) Q = q.
    Returns (x, α) or None when Newton fails.
    """
    y = np.append(np.asarray(x_start, dtype=float), alpha_start)
    q = np.asarray(q, dtype=float)
    for _ in range(_NEWTON_MAXIT):
        x, a = y[:4], y[4]
        if not _admissible(x):
            return None
        r, jac = tie_residual(x, gamma, u0)
        p, qq = x[:2], x[2:]
        res = np.concatenate([r, a * p + (1 - a) * qq - q])
        big = np.zeros((5, 5))
        big[:3, :4] = jac
        big[3:, 0:2] = a * np.eye(2)
        big[3:, 2:4] = (1 - a) * np.eye(2)
        big[3:, 4] = p - qq
        dy = np.linalg.solve(big, -res)
        y = y + dy
        if np.max(np.abs(dy)) < _NEWTON_TOL:
            return (y[:4], float(y[4])) if _admissible(y[:4]) else None
    return None


def _interpolate(fam: TieLineFamily, i: int, frac: float) -> np.ndarray:
    return (1 - frac) * fam.points[i] + frac * fam.points[i + 1]


def _tie_at_parameter(fam: TieLineFamily, column: int, value: float):
    """Tie line with x[column] = value: seeded from the bracketing table rows; if Newton
    fails from there, walked to ``value`` from the nearest row in small substeps."""
    col = fam.points[:, column]
    i = int(np.clip(np.searchsorted(col, value) - 1, 0, len(col) - 2))
    frac = (value - col[i]) / (col[i + 1] - col[i])
    x = solve_tie_fixed(_interpolate(fam, i, frac), column, value, fam.gamma, fam.u0)
    if x is not None:
        return x
    x = fam.points[i].copy()
    for v in np.linspace(col[i], value, 33)[1:]:
        x = solve_tie_fixed(x, column, v, fam.gamma, fam.u0)
        if x is None:
            raise TieLineError(f"no tie line with column {column} = {value}")
    return x


def tie_at_height(fam: TieLineFamily, end: str, z_over_L: float):
    """The tie line whose (+) end (``end='plus'``, the α → 1⁻ boundary) or (−) end
    (``end='minus'``, the α → 0⁺ boundary) is at height u = z_over_L; None outside the
    traced family. The height is bracketed by two traced tie lines, then refined."""
    column = U_PLUS if end == "plus" else U_MINUS
    col = fam.points[:, column]
    if not (col[0] <= z_over_L <= col[-1]):
        return None
    return _tie_at_parameter(fam, column, z_over_L)


def _cross(points, q):
    """Signed area (P − q) × (Q − q) for each tie line: zero when q is on its line."""
    pw, pu = points[:, W_PLUS] - q[0], points[:, U_PLUS] - q[1]
    qw, qu = points[:, W_MINUS] - q[0], points[:, U_MINUS] - q[1]
    return pw * qu - pu * qw


def _alpha_on(x, q) -> float:
    """Fraction α of the (+) helix for the projection of q on the line through Q, P."""
    d = x[:2] - x[2:]
    return float((np.asarray(q) - x[2:]) @ d / (d @ d))


def tie_through(fam: TieLineFamily, q, alpha_margin: float = 0.05):
    """All tie lines through q = (ω, u) with 0 < α < 1, each as (x, α).

    The signed area between q and each traced tie line changes sign exactly where the
    family sweeps across q; every such bracket whose interpolated α is near [0, 1] is
    refined by Newton on (P, Q, α), and, should Newton leave its bracket, by Brent's
    method on u+ inside it. Usually there is one tie line or none; the caller takes the
    least energy one when there are several.
    """
    q = np.asarray(q, dtype=float)
    c = _cross(fam.points, q)
    idx = np.flatnonzero(np.sign(c[:-1]) * np.sign(c[1:]) <= 0)
    found = []
    for i in idx:
        frac = c[i] / (c[i] - c[i + 1]) if c[i] != c[i + 1] else 0.0
        x0 = _interpolate(fam, i, frac)
        a0 = _alpha_on(x0, q)
        if not (-alpha_margin < a0 < 1 + alpha_margin):
            continue
        lo, hi = fam.points[i, U_PLUS], fam.points[i + 1, U_PLUS]
        sol = solve_through(q, x0, a0, fam.gamma, fam.u0)
        slack = 1e-9 * (hi - lo)
        if sol is None or not (lo - slack <= sol[0][U_PLUS] <= hi + slack):
            sol = _brent_through(fam, q, lo, hi)
        if sol is not None and 0.0 < sol[1] < 1.0:
            found.append(sol)
    return found


def _brent_through(fam: TieLineFamily, q, lo: float, hi: float):
    """Fallback: the tie line through q by Brent's method on u+ within [lo, hi]."""
    def area(v):
        x = _tie_at_parameter(fam, U_PLUS, v)
        return float(_cross(x[None, :], q)[0])

    try:
        v = brentq(area, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    except ValueError:
        return None
    x = _tie_at_parameter(fam, U_PLUS, v)
    return x, _alpha_on(x, q)


def boundary_crossings(fam: TieLineFamily, end: str, qa, qb):
    """Where the straight segment qa → qb crosses the locus of the tie lines' ``end``
    ('plus': the α = 1 boundary, 'minus': the α = 0 boundary).

    Returns a sorted list of segment parameters t in [0, 1]. The traced end points
    bracket each crossing; Brent's method on the end height refines it, each evaluation a
    Newton solve of the tie line at that height.
    """
    qa, qb = np.asarray(qa, float), np.asarray(qb, float)
    d = qb - qa
    span = float(np.hypot(*d))
    if span == 0:
        return []
    cw, cu = (W_PLUS, U_PLUS) if end == "plus" else (W_MINUS, U_MINUS)
    ends = fam.points[:, [cw, cu]]

    def side(x_end):  # signed distance of a boundary point from the segment's line
        return ((x_end[..., 0] - qa[0]) * d[1] - (x_end[..., 1] - qa[1]) * d[0]) / span

    def along(x_end):
        return ((x_end[..., 0] - qa[0]) * d[0] + (x_end[..., 1] - qa[1]) * d[1]) / span**2

    s = side(ends)
    out = []
    for i in np.flatnonzero(np.sign(s[:-1]) * np.sign(s[1:]) <= 0):
        lo, hi = fam.points[i, cu], fam.points[i + 1, cu]

        def g(v):
            x = _tie_at_parameter(fam, cu, v)
            return float(side(x[[cw, cu]]))

        v = lo if s[i] == 0 else (hi if s[i + 1] == 0 else
                                  brentq(g, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps))
        x = _tie_at_parameter(fam, cu, v)
        t = float(along(x[[cw, cu]]))
        if -1e-12 <= t <= 1 + 1e-12:
            out.append(min(max(t, 0.0), 1.0))
    return sorted(set(out))


def natural_tie_line(u0: float) -> np.ndarray:
    """The tie line of zero loads: the natural helix and the same helix upside down."""
    return np.array([1.0, u0, -1.0, -u0])


def check_tie(x, gamma, u0) -> float:
    """Largest residual of the tie equations at x (a diagnostic for tests)."""
    return float(np.max(np.abs(tie_residual(x, gamma, u0)[0])))


def mixed_energy(x, alpha, gamma, u0) -> float:
    """α f+(P) + (1 − α) f−(Q), eq. (1) per unit length, in units of B k0²."""
    return float(alpha * energy(x[0], x[1], 1.0, gamma, u0)
                 + (1 - alpha) * energy(x[2], x[3], -1.0, gamma, u0))



def beyond_family(fam: TieLineFamily, q) -> bool:
    """True when q lies past one of the two terminal tie lines, away from the family.

    The family ends where one helix of the pair becomes straight and untwisted (ω → 0,
    |u| → 1, the corner of the energy where both branches meet) while the other is still
    a helix, at a height |u| = h_end < 1 (0.9960 for the paper's rod, 0.927 for ν = 0).
    Past the terminal line neither the pure state nor a tie line of this family is the
    least energy everywhere: a brute-force convex envelope of the helix energy (ν = 0)
    lies up to 1e-3 B k0² below the pure (−) state there, on facets joining a nearly
    straight (−) helix (ω/k0 ≈ −0.05, u ≈ 0.999) to a coiled (−) helix (ω/k0 ≈ −0.33,
    u ≈ 0.945) at M ≈ −Γ u0: a (−)/(−) coexistence, outside the paper's (+)/(−) model.
    Such states are refused.
    """
    q = np.asarray(q, dtype=float)
    for end, inner, height_ok in (
        (-1, -10, lambda x: q[1] > x[U_MINUS]),
        (0, 9, lambda x: q[1] < x[U_PLUS]),
    ):
        x = fam.points[end]
        inner_mid = 0.5 * (fam.points[inner, :2] + fam.points[inner, 2:])
        s_family = _cross(x[None, :], inner_mid)[0]
        s_q = _cross(x[None, :], q)[0]
        if height_ok(x) and s_q * s_family < 0:
            return True
    return False

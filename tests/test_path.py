"""The path follower (solver/path.py, solver/stability.py) on analytic test models.

Models (all ClampedModels with loads from the clamp reactions, so that dE = 2πM dn + T dz):
- Truss: a von Mises truss pulled down through a soft spring — a limit point (fold) with
  a snap to the far stable branch; exact fold from E_yy = 0 in closed form.
- Column: a two-link column with hinge spring, compressed through springs — a symmetric
  pitchfork whose straight (unstable) branch continues; exact critical shortening and
  buckled branch w(θ) in closed form.
- Chain: an axial-torsional spring chain with a log barrier (E = inf for a
  non-positive stretch); uniform stiffness has the exact uniform solution.
Tolerances are stated where they are used, with why they are that size.
"""

from __future__ import annotations

import math
import os
import signal
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import brentq

from casemodel.case import case_from_dict, default_case
from solver.model import Chirality, Loads
from solver.newton import FreeBlocks, NewtonControls
from solver.path import (
    DescentStore,
    PathControls,
    PathError,
    controls_from_case,
    follow_path,
    waypoints_from_case,
)
from solver.stability import classify_event, lowest_eigenpairs


def _chir(alpha, perv=()):
    return Chirality(alpha, tuple(perv), np.array([0.5]), np.array([1 if alpha > 0.5 else -1]))


class Truss:
    """Von Mises truss: apex (X, Y) on two axial springs from (±a, 0), pulled by a soft
    vertical spring k_s towards the controlled point W = z. dofs [X, Y, W], W clamped."""

    def __init__(self, a=1.0, h=0.5, kb=1.0, ks=0.1):
        self.a, self.h, self.kb, self.ks = a, h, kb, ks
        self.l0 = math.hypot(a, h)
        self.n_dofs = 3
        self.clamped = np.array([2])

    def natural_state(self):
        return np.array([0.0, self.h, self.h])

    def clamp_values(self, n, z):
        return np.array([z])

    def _bars(self, x):
        X, Y = x[0], x[1]
        d = np.array([[X + self.a, Y], [X - self.a, Y]])
        l = np.linalg.norm(d, axis=1)
        return d, l

    def energy(self, x):
        _, length = self._bars(x)
        bars = 0.5 * self.kb * np.sum((length - self.l0) ** 2)
        return float(bars + 0.5 * self.ks * (x[1] - x[2]) ** 2)

    def gradient(self, x):
        d, l = self._bars(x)
        f = self.kb * (l - self.l0) / l
        g = np.zeros(3)
        g[:2] = (f[:, None] * d).sum(0)
        g[1] += self.ks * (x[1] - x[2])
        g[2] = -self.ks * (x[1] - x[2])
        return g

    def hessian(self, x):
        d, length = self._bars(x)
        u = d / length[:, None]
        uu = np.einsum("bi,bj->bij", u, u)  # per bar: axial stiffness + geometric part
        bars = uu + ((length - self.l0) / length)[:, None, None] * (np.eye(2) - uu)
        H = np.zeros((3, 3))
        H[:2, :2] = self.kb * bars.sum(axis=0)
        H[1, 1] += self.ks
        H[1, 2] -= self.ks
        H[2, 1] -= self.ks
        H[2, 2] += self.ks
        return sp.csr_matrix(H)

    def loads(self, x, g):
        return Loads(0.0, float(g[2]), 0.0, -float(g[2]))

    def chirality(self, x):
        return _chir(1.0 if x[1] > 0 else 0.0)


class Column:
    """Two rigid links (length l) with a hinge spring k_r, an axial spring k_c in the
    column, compressed through a platen spring k_t by the controlled shortening W = z.
    dofs [theta, s, W]; W clamped. Straight branch theta = 0 buckles at P = 2 k_r / l."""

    def __init__(self, l=1.0, kr=1.0, kc=10.0, kt=10.0):
        self.l, self.kr, self.kc, self.kt = l, kr, kc, kt
        self.n_dofs = 3
        self.clamped = np.array([2])

    def natural_state(self):
        return np.zeros(3)

    def clamp_values(self, n, z):
        return np.array([z])

    def _gap(self, x):
        th, s, w = x
        return s + 2 * self.l * (1 - math.cos(th)) - w

    def energy(self, x):
        th, s, _ = x
        springs = 0.5 * self.kc * s * s + 2 * self.kr * th * th
        return float(springs + 0.5 * self.kt * self._gap(x) ** 2)

    def gradient(self, x):
        th, s, w = x
        d = self._gap(x)
        return np.array([4 * self.kr * th + self.kt * d * 2 * self.l * math.sin(th),
                         self.kc * s + self.kt * d, -self.kt * d])

    def hessian(self, x):
        th, s, w = x
        d = self._gap(x)
        dth = 2 * self.l * math.sin(th)
        H = np.zeros((3, 3))
        H[0, 0] = 4 * self.kr + self.kt * (dth * dth + d * 2 * self.l * math.cos(th))
        H[0, 1] = H[1, 0] = self.kt * dth
        H[0, 2] = H[2, 0] = -self.kt * dth
        H[1, 1] = self.kc + self.kt
        H[1, 2] = H[2, 1] = -self.kt
        H[2, 2] = self.kt
        return sp.csr_matrix(H)

    def loads(self, x, g):
        return Loads(0.0, float(g[2]), 0.0, -float(g[2]))

    def chirality(self, x):
        return _chir(1.0)


class Chain:
    """Axial-torsional spring chain along z: nodes i = 0..m at heights u_i (mm) and
    twist angles phi_i (rad). Segment energy, with stretch lam = du/l and twist rate
    kap = dphi/l:  l*[k*((lam^2-1)/2 - ln lam) + c/2 * lam^2 * kap^2]  (inf for lam<=0).
    Clamps: u_0 = 0, phi_0 = 0, u_m = z, phi_m = 2 pi (n - n0). dofs [u_0..u_m, phi_0..phi_m].
    """

    def __init__(self, m=6, length=10.0, n0=1.0, k=None, c=None):
        self.m, self.n0 = m, n0
        self.l = np.full(m, length / m)
        self.k = np.ones(m) if k is None else np.asarray(k, float)
        self.c = np.ones(m) if c is None else np.asarray(c, float)
        self.n_dofs = 2 * (m + 1)
        self.clamped = np.array([0, m, m + 1, 2 * m + 1])
        self.length = length

    def natural_state(self):
        x = np.zeros(self.n_dofs)
        x[: self.m + 1] = np.concatenate([[0.0], np.cumsum(self.l)])
        return x

    def clamp_values(self, n, z):
        return np.array([0.0, z, 0.0, 2 * math.pi * (n - self.n0)])

    def _strains(self, x):
        u, p = x[: self.m + 1], x[self.m + 1:]
        return np.diff(u) / self.l, np.diff(p) / self.l

    def energy(self, x):
        lam, kap = self._strains(x)
        if not np.all(lam > 0):
            return math.inf
        e = self.l * (self.k * ((lam**2 - 1) / 2 - np.log(lam)) + 0.5 * self.c * lam**2 * kap**2)
        return float(e.sum())

    def gradient(self, x):
        lam, kap = self._strains(x)
        with np.errstate(divide="ignore", invalid="ignore"):
            dl = self.k * (lam - 1 / lam) + self.c * lam * kap**2   # d(e/l)/dlam
        dk = self.c * lam**2 * kap
        g = np.zeros(self.n_dofs)
        m = self.m
        # d lam / d u_{i+1} = 1/l ; energy is l * density, so dE/du = density'(lam)
        np.add.at(g, np.arange(m), -dl)
        np.add.at(g, np.arange(1, m + 1), dl)
        np.add.at(g, m + 1 + np.arange(m), -dk)
        np.add.at(g, m + 2 + np.arange(m), dk)
        return g

    def hessian(self, x):
        lam, kap = self._strains(x)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (self.k * (1 + 1 / lam**2) + self.c * kap**2) / self.l
        b = 2 * self.c * lam * kap / self.l
        cc = self.c * lam**2 / self.l
        m = self.m
        i = np.arange(m)
        dofs = np.stack([i, i + 1, m + 1 + i, m + 2 + i], axis=1)  # (m, 4)
        sgn = np.array([-1.0, 1.0, -1.0, 1.0])
        blk = np.zeros((m, 4, 4))
        kk = np.stack([np.stack([a, b], 1), np.stack([b, cc], 1)], 1)  # (m, 2, 2)
        for p in range(4):
            for q in range(4):
                blk[:, p, q] = sgn[p] * sgn[q] * kk[:, p // 2, q // 2]
        rows = np.repeat(dofs, 4, axis=1).ravel()
        cols = np.tile(dofs, (1, 4)).ravel()
        return sp.csr_matrix((blk.ravel(), (rows, cols)), shape=(self.n_dofs, self.n_dofs))

    def loads(self, x, g):
        m = self.m
        return Loads(float(g[2 * m + 1]), float(g[m]), float(g[m + 1]), float(g[0]))

    def chirality(self, x):
        return _chir(1.0)


# --------------------------------------------------------------------------- exact solutions


def truss_exact(m: Truss):
    """Closed-form fold of the truss (X = 0): F(y) = 2k_b(ℓ − ℓ0)y/ℓ, E_yy = 0 at
    ℓ_c³ = ℓ0 a² · 2k_b/(2k_b + k_s); returns (y_c, w_c) and branch solvers."""
    a, l0, kb, ks = m.a, m.l0, m.kb, m.ks
    lc = (l0 * a * a * 2 * kb / (2 * kb + ks)) ** (1 / 3)
    yc = math.sqrt(lc * lc - a * a)

    def force(y):
        return 2 * kb * (math.hypot(a, y) - l0) * y / math.hypot(a, y)

    wc = yc + force(yc) / ks

    def upper(w):
        return brentq(lambda y: force(y) + ks * (y - w), yc, 3 * m.h, xtol=1e-15)

    def far(w):
        return brentq(lambda y: force(y) + ks * (y - w), -3 * m.h, -yc, xtol=1e-15)

    def energy(y, w):
        return kb * (math.hypot(a, y) - l0) ** 2 + 0.5 * ks * (y - w) ** 2

    return yc, wc, upper, far, energy


def column_exact(m: Column):
    """Critical shortening w_c = 2k_r/(ℓ k_eff) of the straight column and the buckled
    branch θ(w) from w(θ) = s + 2ℓ(1 − cos θ) + k_c s/k_t, s = 2k_r θ/(ℓ k_c sin θ)."""
    keff = m.kc * m.kt / (m.kc + m.kt)
    wc = 2 * m.kr / (m.l * keff)

    def s_of(th):
        return 2 * m.kr * th / (m.l * m.kc * math.sin(th))

    def w_of(th):
        s = s_of(th)
        return s + 2 * m.l * (1 - math.cos(th)) + m.kc * s / m.kt

    def theta(w):
        return brentq(lambda th: w_of(th) - w, 1e-9, 1.5, xtol=1e-15)

    def energy_buckled(w):
        th = theta(w)
        return m.energy(np.array([th, s_of(th), w]))

    return wc, keff, theta, energy_buckled


def _run(model, waypoints, controls, **kw):
    delivered = []
    result = follow_path(model, waypoints, controls, on_step=delivered.append,
                         linear_solver="superlu", **kw)
    assert [r.step for r in delivered] == list(range(len(delivered)))
    return result, delivered


TRUSS_CONTROLS = PathControls(initial_step=0.05, min_step=1e-6, max_step=0.2,
                              locate_tolerance=1e-4, z_scale=0.5)


# --------------------------------------------------------------------------- the fold


def test_truss_limit_point_snap():
    m = Truss()
    yc, wc, upper, far, energy = truss_exact(m)
    result, recs = _run(m, [(0.0, m.h), (0.0, -1.5 * m.h)], TRUSS_CONTROLS)
    assert result.completed and recs[-1].z == -1.5 * m.h
    # only stable states are reported
    assert all(r.min_eigenvalue > 0 for r in recs)
    assert len(result.events) == 1
    ev = result.events[0]
    info = ev.event_info
    assert ev.event == "snap" and info["kind"] == "fold"
    # the fold is bracketed by the last stable state and the snap, within the bisection
    # tolerance (locate_tolerance in z/z_scale units, times z_scale = h)
    tol = TRUSS_CONTROLS.locate_tolerance * m.h
    assert info["z_hi"] < wc <= info["z_lo"]
    assert info["z_lo"] - info["z_hi"] <= tol * (1 + 1e-9)
    before = recs[ev.step - 1]
    assert before.z == info["z_lo"] == info["z_before"]
    # every state is an equilibrium of the right branch. 1e-6: Newton's tolerance 1e-8
    # on ‖g‖/‖g_c‖ (g_c ≈ 0.04 N) divided by the smallest stiffness met (≈ 2e-3 N/mm
    # next to the fold) gives ≤ 2e-7 in Y.
    for r in recs[1:]:
        y_exact = upper(r.z) if r.step < ev.step else far(r.z)
        assert abs(r.x[1] - y_exact) < 1e-6, (r.step, r.z, r.x[1], y_exact)
        assert abs(r.x[0]) < 1e-12  # the symmetric mode X stays untouched
    # energy released against the exact one at the fold: the measured value is taken
    # between w_lo and w_hi, both within tol of w_c, so it differs by at most
    # (|T_upper| + |T_far|)·tol (the loads are continuous on each branch) — here 6e-4
    # relative.
    released_exact = energy(yc, wc) - energy(far(wc), wc)
    bound = (abs(info["tension_before"]) + abs(info["tension_after"])) * tol
    print(f"\nfold at w_c = {wc:.9f}: bracket [{info['z_hi']:.9f}, {info['z_lo']:.9f}]; "
          f"released {info['energy_released']:.9g} vs exact {released_exact:.9g} "
          f"(bound {bound:.2g}); descent {info['descent_iterations']} iterations")
    assert abs(info["energy_released"] - released_exact) <= bound
    # the work's uncertainty over the bracket is of the same size as that bound, far
    # below the release: the snap is told from a step along the branch (_no_jump)
    assert 0 < info["work_uncertainty"] <= bound < 1e-2 * info["energy_released"]
    assert info["energy_after"] == pytest.approx(energy(far(ev.z), ev.z), abs=1e-12)
    assert info["alpha_before"] == 1.0 and info["alpha_after"] == 0.0


def test_jump_across_the_fold_is_caught():
    """With big steps Newton can slide across the fold straight onto the far branch (a
    snap without an event). The work–energy check turns that into a cut: with it off
    (jump_tolerance = inf) the jump goes unnoticed — this test shows the check is needed."""
    m = Truss()
    _, wc, *_ = truss_exact(m)
    big = PathControls(initial_step=0.2, min_step=1e-6, max_step=0.5, z_scale=m.h)
    path = [(0.0, m.h), (0.0, -1.5 * m.h)]
    checked, _ = _run(m, path, big)
    blind, _ = _run(m, path, PathControls(**{**big.__dict__, "jump_tolerance": math.inf}))
    assert len(checked.events) == 1 and abs(checked.events[0].z - wc) <= 1e-4 * m.h
    assert blind.events == []  # the snap was silently taken in one step
    jumps = [b for a, b in zip(blind.records, blind.records[1:], strict=False)
             if a.x[1] > 0 > b.x[1]]
    assert jumps and jumps[0].z < wc - 0.01


# --------------------------------------------------------------------------- the pitchfork


def test_pitchfork_symmetric_branch_not_followed():
    m = Column()
    wc, keff, theta, energy_buckled = column_exact(m)
    controls = PathControls(initial_step=0.05, min_step=1e-6, max_step=0.1,
                            locate_tolerance=1e-4)
    result, recs = _run(m, [(0.0, 0.0), (0.0, 1.0)], controls)
    assert result.completed
    assert all(r.min_eigenvalue > 0 for r in recs)
    assert len(result.events) == 1
    ev = result.events[0]
    info = ev.event_info
    assert info["kind"] == "bifurcation" and info["min_eigenvalue_before"] < 0
    assert info["z_lo"] <= wc < info["z_hi"] and info["z_hi"] - info["z_lo"] <= 1e-4 + 1e-15
    for r in recs:
        if r.step < ev.step:  # straight, below the critical shortening
            assert r.x[0] == 0.0 and r.z <= wc
        else:  # buckled; the unstable straight branch beyond w_c is never reported.
            # 1e-6: residual tolerance 1e-8·T (T ≈ 2 N) over the smallest stiffness
            # (1.5e-3 N/rad at the snap) bounds the error in θ by 1.3e-5 there; further
            # on the stiffness is > 0.4, i.e. < 1e-7.
            tol = 2e-5 if r.step == ev.step else 1e-6
            assert r.x[0] > 0 and abs(r.x[0] - theta(r.z)) < tol, (r.z, r.x[0], theta(r.z))
    # energy released = E(straight, w) − E(buckled, w) at the same w; both exact.
    # 1e-11: the energies are quadratic in the residual error (≤ 1e-13 here).
    exact = 0.5 * keff * ev.z**2 - energy_buckled(ev.z)
    assert exact > 0
    assert info["energy_released"] == pytest.approx(exact, abs=1e-11)


# --------------------------------------------------------------------------- step control


@pytest.mark.parametrize("step_cost", [True, False])
def test_failing_newton_cuts_and_fast_newton_grows(step_cost):
    """Non-uniform chain compressed to λ = 0.05 (stiffening log barrier) with only 3
    Newton iterations allowed: big steps fail and are halved, easy ones grow by 1.5;
    slower ones follow the cost rule, or with step_cost off keep their length."""
    m = Chain(m=6, length=10.0, k=[1, 3, 1, 2, 5, 1], c=[1, 0.5, 2, 1, 1, 0.3])
    controls = PathControls(initial_step=0.1, min_step=1e-4, max_step=0.4, growth=1.5,
                            cut=0.5, fast_iterations=2, z_scale=10.0, predictor="linear",
                            descent_corrector=0, newton=NewtonControls(max_iterations=3),
                            step_cost=step_cost)
    path = [(1.0, 10.0), (1.0, 0.5), (3.0, 0.5)]
    result, recs = _run(m, path, controls)
    assert result.completed
    seg_len = [0.95, 2.0]  # normalised: |Δz|/10, |Δn|/1
    cut = [r for r in recs[1:] if r.cuts > 0]
    grown = [r for r in recs[1:] if r.cuts == 0 and r.iterations <= 2]
    # (a slow step after a grown one goes back to the length before, which spares
    # most of the failures a kept long step met: 1 cut here, 2 before that rule)
    assert len(cut) >= 1 and len(grown) >= 4
    for prev, r in zip(recs, recs[1:], strict=False):
        landing = r.arc == seg_len[r.stage]
        assert r.iterations <= 3
        if r.cuts and not landing:  # each failure halved the step tried (exact in binary)
            assert r.step_size == prev.next_step * 0.5**r.cuts
        if r.cuts:  # no growth right after a cut
            assert r.next_step == r.step_size
        elif step_cost:
            assert r.next_step == _expected_next_step(prev, r, 2, 1.5, 0.4)
        else:
            assert r.next_step == (min(prev.next_step * 1.5, 0.4) if r.iterations <= 2
                                   else prev.next_step)
    assert max(r.step_size for r in recs) == 0.4


def _expected_next_step(prev, r, fast, growth, cap):
    """The step control's rule restated on two consecutive cut-free records: grow
    after a fast step; after a slow one compare the cost per unit of path with the
    regular step before (same stage, no cut, no event)."""
    grown = min(prev.next_step * growth, cap)
    if r.iterations <= fast:
        return grown
    regular = (prev.cuts == 0 and not prev.event and prev.x_previous is not None
               and prev.stage == r.stage and prev.step_size > 0)
    if not regular or r.stage != prev.stage:
        return prev.next_step
    if r.step_size > prev.step_size:
        cheaper = r.iterations / r.step_size < prev.iterations / prev.step_size
        return grown if cheaper else prev.step_size
    if r.step_size == prev.step_size and r.iterations <= prev.iterations:
        return grown
    return prev.next_step


def test_steps_grow_where_newton_has_a_floor_of_iterations():
    """A Newton that takes about as many iterations for any step (here: no step is
    'fast', fast_iterations = 0) must not keep the first step to the end: the steps
    grow while a longer step costs fewer iterations per unit of path, and every
    decision follows the rule (_expected_next_step). Without the cost comparison the
    path would take 0.95/0.002 + 2/0.002 ≈ 1 500 steps at the initial step."""
    m = Chain(m=6, length=10.0, k=[1, 3, 1, 2, 5, 1], c=[1, 0.5, 2, 1, 1, 0.3])
    controls = PathControls(initial_step=0.002, min_step=1e-4, max_step=0.2, growth=1.5,
                            cut=0.5, fast_iterations=0, z_scale=10.0, predictor="linear",
                            descent_corrector=0)
    path = [(1.0, 10.0), (1.0, 0.5), (3.0, 0.5)]
    result, recs = _run(m, path, controls)
    assert result.completed
    assert len(recs) < 150
    assert max(r.step_size for r in recs) > 20 * controls.initial_step
    for prev, r in zip(recs, recs[1:], strict=False):
        if r.cuts:
            assert r.next_step == r.step_size
        else:
            assert r.next_step == _expected_next_step(prev, r, 0, 1.5, 0.2)


def test_waypoints_are_hit_exactly():
    m = Chain(m=4, length=10.0)
    path = [(1.0, 10.0), (1.3, 12.0), (0.7, 11.0), (0.7, 9.0), (0.7000001, 9.0)]
    controls = PathControls(initial_step=0.01, min_step=1e-5, max_step=0.07, z_scale=10.0)
    result, recs = _run(m, path, controls)
    ends = {}
    for r in recs:
        ends[r.stage] = r  # the last record of each stage
    for stage in range(len(path) - 1):
        assert (ends[stage].n, ends[stage].z) == path[stage + 1]
    # nothing passes a waypoint: along each stage the arc grows monotonically
    for a, b in zip(recs, recs[1:], strict=False):
        assert (b.stage, b.arc) > (a.stage, a.arc)
    # the uniform chain's equilibrium is the uniform state: M = cλ²κ, T = k(λ − 1/λ) + cλκ²
    # with λ = z/L, κ = 2π(n − n0)/L (here k = c = 1); 1e-9 is far above round-off and
    # far below any error of the state (Newton's tolerance is 1e-8 of the reactions).
    for r in recs:
        lam, kap = r.z / 10.0, 2 * math.pi * (r.n - 1.0) / 10.0
        assert r.loads.torque == pytest.approx(lam**2 * kap, rel=1e-9, abs=1e-12)
        assert r.loads.tension == pytest.approx(lam - 1 / lam + lam * kap**2, rel=1e-9,
                                                abs=1e-12)


def test_each_segment_keeps_its_own_largest_step():
    """segment_max_steps: a large cap on the first segment, a small one on the second;
    the step carried over a waypoint is clipped to the new segment's cap at once."""
    m = Chain(m=4, length=10.0)
    path = [(1.0, 10.0), (1.0, 20.0), (0.5, 20.0)]
    controls = PathControls(initial_step=0.01, min_step=1e-5, max_step=0.4, z_scale=10.0,
                            segment_max_steps=(0.2, 0.03))
    _, recs = _run(m, path, controls)
    first = [r.step_size for r in recs[1:] if r.stage == 0]
    second = [r.step_size for r in recs if r.stage == 1 and r.step_size > 0]
    assert max(first) == pytest.approx(0.2) and max(second) <= 0.03 + 1e-15
    assert second[0] <= 0.03 + 1e-15 and all(r.cuts == 0 for r in recs)


def test_min_step_failure_is_clear_and_keeps_the_steps():
    m = Chain(m=4, length=10.0)  # E = inf once z <= 0: the path cannot pass z = 0
    controls = PathControls(initial_step=0.05, min_step=1e-3, max_step=0.1, z_scale=10.0)
    delivered = []
    with pytest.raises(PathError) as err:
        follow_path(m, [(1.0, 10.0), (1.0, -2.0)], controls, on_step=delivered.append,
                    linear_solver="superlu")
    e = err.value
    msg = str(e)
    assert "min_step" in msg and "n = 1" in msg and f"z = {e.z:.8g} mm" in msg
    assert delivered and e.result.records == delivered and e.result.last is delivered[-1]
    assert 0 < delivered[-1].z < 0.5 and e.n == 1.0
    assert e.z < delivered[-1].z


def test_predictors_save_iterations():
    """Measured: Newton iterations along the same path with fixed steps on the
    non-uniform chain, for the three predictors. The quadratic one (tangent plus the
    curvature fitted to the state before) must beat the linearised response, which must
    beat none (old free dofs, new clamps)."""
    m = Chain(m=8, length=10.0, k=np.linspace(1, 3, 8), c=np.linspace(0.5, 1.5, 8))
    path = [(1.0, 10.0), (1.5, 14.0), (0.5, 12.0)]
    totals = {}
    for predictor in ("quadratic", "linear", "none"):
        controls = PathControls(initial_step=0.02, min_step=1e-4, max_step=0.02, growth=1.0,
                                z_scale=10.0, predictor=predictor)
        _, recs = _run(m, path, controls)
        totals[predictor] = sum(r.iterations for r in recs)
    print(f"\nNewton iterations: {totals}")
    assert totals["quadratic"] < 0.8 * totals["linear"] < 0.8 * 0.8 * totals["none"]


# --------------------------------------------------------------------------- energy balance


def test_energy_balance_along_a_smooth_path():
    """∫(2πM dn + T dz) = ΔE with the trapezoidal rule over the reported states; its
    error is O(h²), so halving the step divides it by ≈ 4 (measured: 4.01, 4.03, 4.00 for
    h = 0.04 → 0.005). The bound is 1e-4 of the total work ∑(|2πM dn| + |T dz|) ≈ 2.36 N·mm
    at h = 0.01, 3.6× the measured error 6.55e-5; a load off by a factor or a sign would
    miss it by orders of magnitude."""
    m = Chain(m=8, length=10.0, k=np.linspace(1, 3, 8), c=np.linspace(0.5, 1.5, 8))
    path = [(1.0, 10.0), (1.3, 12.0), (0.6, 11.0), (0.6, 9.0)]
    errors = []
    for h in (0.02, 0.01):
        controls = PathControls(initial_step=h, min_step=1e-4, max_step=h, growth=1.0,
                                z_scale=10.0)
        _, recs = _run(m, path, controls)
        n = np.array([r.n for r in recs])
        z = np.array([r.z for r in recs])
        torque = np.array([r.loads.torque for r in recs])
        tension = np.array([r.loads.tension for r in recs])
        work = np.sum(0.5 * (torque[1:] + torque[:-1]) * 2 * math.pi * np.diff(n)
                      + 0.5 * (tension[1:] + tension[:-1]) * np.diff(z))
        total = np.sum(np.abs(0.5 * (torque[1:] + torque[:-1]) * 2 * math.pi * np.diff(n))
                       + np.abs(0.5 * (tension[1:] + tension[:-1]) * np.diff(z)))
        de = recs[-1].energy - recs[0].energy
        errors.append(abs(work - de))
        # the bottom mandrel carries the opposite loads at equilibrium: the energy is
        # invariant under a common shift of all u (or all φ), so the sum of their
        # gradients vanishes and |T + T_bottom| ≤ Σ|g_f| ≤ sqrt(n_f)·‖g_f‖.
        for r in recs:
            bound = math.sqrt(m.n_dofs - 4) * r.residual + 1e-15
            assert abs(r.loads.tension_bottom + r.loads.tension) <= bound
            assert abs(r.loads.torque_bottom + r.loads.torque) <= bound
    ratio = errors[0] / errors[1]
    print(f"\nenergy balance errors {errors[0]:.3g}, {errors[1]:.3g} (total work "
          f"{total:.3g}), ratio {ratio:.2f}")
    assert errors[1] <= 1e-4 * total
    assert 3.5 < ratio < 4.5


# --------------------------------------------------------------------------- resume, Ctrl-C


@pytest.mark.parametrize("predictor", ["linear", "quadratic"])
def test_resume_reproduces_the_run_bit_for_bit(predictor):
    """A run started again from one of its records (inside the fold's bisection, and
    after the snap) delivers the same records. Exact, not to a tolerance: a record
    carries all the follower's state, so the resumed run repeats the same arithmetic
    in this process, with its BLAS kernel (another kernel may round the iterates
    differently in their last bits, which the other tests' tolerances allow for)."""
    m = Truss()
    controls = replace(TRUSS_CONTROLS, predictor=predictor)
    _, full = _run(m, [(0.0, m.h), (0.0, -1.5 * m.h)], controls)
    event_step = next(r.step for r in full if r.event)
    # resume from a state inside the bisection (cuts > 0) and from one after the snap
    for k in (next(r.step for r in full if r.cuts > 0 and not r.event), event_step + 1):
        rest = []
        follow_path(m, [(0.0, m.h), (0.0, -1.5 * m.h)], controls,
                    on_step=rest.append, start=full[k], linear_solver="superlu")
        assert len(rest) == len(full) - k - 1
        for a, b in zip(full[k + 1:], rest, strict=True):
            assert np.array_equal(a.x, b.x)
            assert (a.step, a.stage, a.n, a.z, a.arc, a.energy, a.loads, a.iterations,
                    a.min_eigenvalue, a.event, _timeless(a.event_info), a.step_size,
                    a.next_step, a.cuts) == (
                        b.step, b.stage, b.n, b.z, b.arc, b.energy, b.loads, b.iterations,
                        b.min_eigenvalue, b.event, _timeless(b.event_info), b.step_size,
                        b.next_step, b.cuts)


def _timeless(info):
    """A snap's info without its wall time, the one entry a rerun does not repeat."""
    if info is None:
        return None
    assert info["wall_time"] >= 0
    return {k: v for k, v in info.items() if k != "wall_time"}


def test_ctrl_c_propagates_after_the_step_is_delivered():
    # Python's own Ctrl-C handler, also when the suite runs as a background job (whose
    # shell starts it with SIGINT ignored, and then nothing would be raised)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _ctrl_c_during_delivery()
    finally:
        signal.signal(signal.SIGINT, previous)


def _ctrl_c_during_delivery():
    m = Chain(m=4, length=10.0)
    controls = PathControls(initial_step=0.01, min_step=1e-4, max_step=0.01, z_scale=10.0)
    written = []

    def on_step(record):
        if record.step == 3:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C in the middle of "writing"
        written.append(record.step)  # the write completes regardless

    with pytest.raises(KeyboardInterrupt):
        follow_path(m, [(1.0, 10.0), (1.0, 12.0)], controls, on_step=on_step,
                    linear_solver="superlu")
    assert written == [0, 1, 2, 3]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_handled_sigterm_is_deferred_like_ctrl_c():
    """``kill`` on the command line (helixfem.cli installs a SIGTERM handler that raises
    KeyboardInterrupt): the record being delivered is written, then the run stops; the
    handlers are restored."""
    from helixfem.cli import _terminate

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        m = Chain(m=4, length=10.0)
        controls = PathControls(initial_step=0.01, min_step=1e-4, max_step=0.01,
                                z_scale=10.0)
        written = []

        def on_step(record):
            if record.step == 2:
                os.kill(os.getpid(), signal.SIGTERM)
            written.append(record.step)

        with pytest.raises(KeyboardInterrupt):
            follow_path(m, [(1.0, 10.0), (1.0, 12.0)], controls, on_step=on_step,
                        linear_solver="superlu")
        assert written == [0, 1, 2]
        assert signal.getsignal(signal.SIGTERM) is _terminate
    finally:
        signal.signal(signal.SIGTERM, previous)


# --------------------------------------------------------------------------- pieces


def test_classify_event():
    assert classify_event(0, 1) == "injection"
    assert classify_event(1, 0) == "absorption"
    assert classify_event(0, 0) == "snap" and classify_event(1, 2) == "snap"


def test_lowest_eigenpairs_shift_invert_matches_dense():
    """The sparse path (ARPACK shift-invert at 0 with a reused factor) against dense
    eigh on a 298-dof chain tangent, and on the same tangent shifted to have exactly one
    negative eigenvalue. 1e-9 relative: ARPACK's tol is 1e-10."""
    m = Chain(m=150, length=10.0, k=np.linspace(1, 3, 150), c=np.linspace(0.5, 1.5, 150))
    x = m.natural_state()
    x[m.m + 1:] = np.linspace(0, 2.0, m.m + 1)
    h_ff, _ = FreeBlocks(m.n_dofs, m.clamped).split(m.hessian(x))
    exact = np.linalg.eigvalsh(h_ff.toarray())
    values, vectors = lowest_eigenpairs(h_ff, None, 3, "superlu")
    assert h_ff.shape[0] > 200  # the sparse branch
    assert np.allclose(values, exact[:3], rtol=1e-9)
    sigma = 0.5 * (exact[0] + exact[1])
    shifted = (h_ff - sigma * sp.identity(h_ff.shape[0])).tocsr()
    values, vectors = lowest_eigenpairs(shifted, None, 3, "superlu")
    assert values[0] < 0 < values[1]
    assert np.allclose(values, exact[:3] - sigma, rtol=1e-9)
    residual = shifted @ vectors[:, 0] - values[0] * vectors[:, 0]
    assert np.linalg.norm(residual) < 1e-8 * abs(values[0])


def test_controls_and_waypoints_from_case():
    case = default_case()
    c = controls_from_case(case)
    g = case.geometry
    assert (c.n_scale, c.z_scale) == (abs(g.coils), g.length)
    assert (c.initial_step, c.min_step, c.max_step) == (0.004, 1e-5, 0.02)
    assert c.newton.tolerance == case.solver.tolerance and c.predictor == "quadratic"
    assert controls_from_case(
        case_from_dict({"solver": {"predictor": "linear"}})).predictor == "linear"
    assert c.soft_mode_split and not controls_from_case(
        case_from_dict({"solver": {"soft_mode_split": False}})).soft_mode_split
    # the stretch (constant n) may have its own cap; 0 means max_step
    assert c.segment_max_steps == (0.02, 0.02)
    capped = controls_from_case(case_from_dict({"protocol": {"stretch_max_step": 0.05}}))
    assert capped.segment_max_steps == (0.05, 0.02) and capped.max_step_on(1) == 0.02
    wp = waypoints_from_case(case)
    assert wp[0] == (9.5, pytest.approx(g.z0))
    assert wp[1] == (9.5, pytest.approx(0.82 * g.length)) and wp[2][0] == -9.5


class SoftQuartic:
    """A free dof q on an almost flat well and a stiff free dof p, both driven by the
    clamped dof w = n: E = ½ ε q² + ¼ q⁴ − q·w + ½ (p − w)² + ½ w², equilibrium
    ε q + q³ = w, p = w. At q = 0 the tangent along q is ε (1e-10): Newton's first step
    w/ε lands 1e8 too far, as along the perversion's translation mode of the 3D rod's
    mixed state; the stiff p sets the scale of the descent's trust region, as the
    stiff modes of the rod do."""

    n_dofs = 3
    clamped = np.array([2])

    def __init__(self, eps=1e-10):
        self.eps = eps

    def natural_state(self):
        return np.zeros(3)

    def clamp_values(self, n, z):
        return np.array([n])

    def energy(self, x):
        q, p, w = x
        return float(0.5 * self.eps * q * q + 0.25 * q**4 - q * w + 0.5 * (p - w) ** 2
                     + 0.5 * w * w)

    def gradient(self, x):
        q, p, w = x
        return np.array([self.eps * q + q**3 - w, p - w, 2 * w - q - p])

    def hessian(self, x):
        q = x[0]
        return sp.csr_matrix(np.array([[self.eps + 3 * q * q, 0.0, -1.0],
                                       [0.0, 1.0, -1.0], [-1.0, -1.0, 2.0]]))

    def loads(self, x, g):
        return Loads(float(g[2]) / (2 * math.pi), 0.0, 0.0, 0.0)

    def chirality(self, x):
        return _chir(1.0)


def test_descent_corrector_finishes_where_newton_overshoots_a_soft_mode():
    from solver.correctors import _correct

    m = SoftQuartic()
    y = np.array([0.0, 0.0, 1e-3])  # the old state, the clamp moved: predictor 'none'
    blocks = FreeBlocks(m.n_dofs, m.clamped)
    plain = _correct(m, y, PathControls(descent_corrector=0), "superlu", blocks)
    assert not plain.converged  # 10 halvings leave a step ~1e4× too long
    res = _correct(m, y, PathControls(), "superlu", blocks)
    assert res.converged and res.iterations <= PathControls().descent_corrector + 20
    q = res.x[0]
    # the root of q³ + ε q = 1e-3 is 0.1 to 1e-8: Newton's residual test (1e-8 of the
    # reaction scale) leaves |Δq| ~ 1e-9
    assert abs(q - 0.1) < 1e-6 and abs(res.x[1] - 1e-3) < 1e-9 and res.x[2] == 1e-3
    # with the state's soft mode split off (solver.newton.soft_mode_solve), the same
    # equilibrium in fewer factorisations than the descent's
    split = _correct(m, y, PathControls(), "superlu", blocks,
                     soft_mode=(np.array([1.0, 0.0]), m.eps), max_move=0.5)
    assert split.converged and split.iterations < res.iterations
    assert abs(split.x[0] - 0.1) < 1e-6 and abs(split.x[1] - 1e-3) < 1e-9
    # a split that cannot get there (moves capped at 1e-4, 0.1 away): with fallback the
    # descent behind it still converges; without (a step's first try) the step fails
    # after the split's own factorisations, and the follower cuts it
    far = dict(soft_mode=(np.array([1.0, 0.0]), m.eps), max_move=1e-4)
    rescued = _correct(m, y, PathControls(), "superlu", blocks, **far)
    assert rescued.converged and abs(rescued.x[0] - 0.1) < 1e-6
    alone = _correct(m, y, PathControls(), "superlu", blocks, fallback=False, **far)
    assert not alone.converged and alone.iterations < rescued.iterations


def test_a_first_try_at_the_locate_tolerance_keeps_the_fallbacks(monkeypatch):
    """On a step's first try a failed split fails the step at once, but only where the
    failure leads to a cut. A first try already at the locate tolerance (a run resumed
    in a soft stretch, whose next step is that short) would snap instead: there the
    descent must still get its turn. SoftQuartic with ε = 1e-3 from its natural state
    (λ1 = 1e-3 against λ2 ≈ 1: soft), the clamp moved by 1e-6, which moves q by ~1e-3
    (εq ≈ w), and the split's moves capped at 1e-5 (30 rounds cannot get there): the
    step is taken by the descent, and no snap is tried."""
    import solver.snaps as snaps

    def no_snap(*args, **kwargs):
        raise AssertionError("the step snapped")

    monkeypatch.setattr(snaps, "snap_to_stable", no_snap)
    m = SoftQuartic(eps=1e-3)
    controls = PathControls(initial_step=1e-6, min_step=1e-6, max_step=1e-6,
                            locate_tolerance=1e-6, length_scale=1e-5, predictor="none")
    result, delivered = _run(m, [(0.0, 0.0), (1e-6, 0.0)], controls)
    assert result.completed and len(delivered) == 2 and not delivered[-1].event
    q = delivered[-1].x[0]
    assert abs(q**3 + m.eps * q - 1e-6) < 1e-12 and q > 9e-4


def test_a_soft_step_retries_from_the_linear_predictor_before_it_snaps(monkeypatch):
    """From a soft state, a step at the locate tolerance whose correctors all failed
    from the quadratic predictor is tried once more from the linear one before any
    snap (on the fig3 rod past its absorption the quadratic predictor's extrapolation
    along the soft mode failed every corrector where the linear one converged). The
    first quadratic try of SoftQuartic's path is made to fail: the step must then be
    predicted linearly, converge, and no snap be tried."""
    import solver.path as path
    import solver.snaps as snaps

    def no_snap(*args, **kwargs):
        raise AssertionError("the step snapped")

    used, correct = [], path._correct
    predict = path._predict

    def recording_predict(model, state, stage, arc_new, n, z, segments, controls, blocks):
        used.append(controls.predictor if state.x_previous is not None else "first")
        return predict(model, state, stage, arc_new, n, z, segments, controls, blocks)

    def failing_first_quadratic(*args, **kwargs):
        res = correct(*args, **kwargs)
        return replace(res, converged=False) if used.count("quadratic") == 1 and (
            used[-1] == "quadratic") else res

    monkeypatch.setattr(snaps, "snap_to_stable", no_snap)
    monkeypatch.setattr(path, "_predict", recording_predict)
    monkeypatch.setattr(path, "_correct", failing_first_quadratic)
    m = SoftQuartic(eps=1e-3)
    controls = PathControls(initial_step=1e-6, min_step=1e-6, max_step=1e-6,
                            locate_tolerance=1e-6, predictor="quadratic")
    result, delivered = _run(m, [(0.0, 0.0), (3e-6, 0.0)], controls)
    assert result.completed and len(delivered) == 4
    assert not any(r.event for r in delivered)
    assert used[:3] == ["first", "quadratic", "linear"] and used[3:] == ["quadratic"]


@pytest.mark.parametrize("soft_ratio,soft", [(1e-2, False), (5e-2, True)])
def test_a_mode_is_soft_below_soft_ratio_of_the_next(monkeypatch, soft_ratio, soft):
    """PathControls.soft_ratio decides which states' steps get the soft-mode correctors:
    SoftQuartic with ε = 0.02 has λ1 ≈ 0.02 against λ2 ≈ 1 at its natural state, soft
    for a ratio of 0.05 and not for 0.01. (On the default-mesh fig2-z088 rod past its
    absorption λ1/λ2 went 0.021 → 0.003 → 0.0107 → 0.053 from n = −3.959 to −4.152,
    and Newton failed its steps where the ratio was above 0.01.)"""
    import solver.path as path

    seen, correct = [], path._correct

    def recording_correct(model, y, controls, linear_solver, blocks, soft_, *a, **kw):
        seen.append(soft_)
        return correct(model, y, controls, linear_solver, blocks, soft_, *a, **kw)

    monkeypatch.setattr(path, "_correct", recording_correct)
    m = SoftQuartic(eps=2e-2)
    controls = PathControls(initial_step=1e-3, min_step=1e-6, max_step=1e-3,
                            soft_ratio=soft_ratio)
    result, _ = _run(m, [(0.0, 0.0), (1e-3, 0.0)], controls)
    assert result.completed and seen and seen[0] is soft


def test_soft_ratio_is_a_fraction():
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(ValueError, match="soft_ratio"):
            PathControls(soft_ratio=bad)


class _Interrupted(Exception):
    pass


class _CountingStore(DescentStore):
    """An in-memory descent store that counts its saves and can stop the run after k."""

    def __init__(self, stop_after: int | None = None):
        super().__init__()
        self.saves, self.stop_after, self.energies = 0, stop_after, []

    def save(self, step, n, z, x, energy=math.nan):
        super().save(step, n, z, x, energy)
        self.saves += 1
        self.energies.append(energy)
        if self.stop_after is not None and self.saves >= self.stop_after:
            raise _Interrupted


def test_a_snap_interrupted_during_its_descent_resumes_from_the_saved_iterate():
    """The truss's fold snap, stopped after two accepted descent iterates and resumed
    from the last stable state with the store: the same snap, the same state after it
    (to Newton's tolerance, 1e-9 in Y: the two descents end at the same minimum by
    different iterates), fewer descent iterations, and the store emptied afterwards."""
    m = Truss()
    waypoints = [(0.0, m.h), (0.0, -1.5 * m.h)]
    full_store = _CountingStore()
    _, full = _run(m, waypoints, TRUSS_CONTROLS, descent_store=full_store)
    ev = next(r for r in full if r.event)
    assert full_store.saves >= 3  # the descent is long enough to be interrupted
    # the iterates it hears of descend: each accepted one lowers E
    assert np.all(np.diff(full_store.energies) < 0)
    assert full_store.energies[-1] == pytest.approx(ev.energy, abs=1e-9)

    store = _CountingStore(stop_after=2)
    first = []
    with pytest.raises(_Interrupted):
        follow_path(m, waypoints, TRUSS_CONTROLS, on_step=first.append,
                    linear_solver="superlu", descent_store=store)
    assert first[-1].step == ev.step - 1 and store.load(
        first[-1].step, ev.n, ev.z, m.n_dofs) is not None

    store.stop_after = None
    rest = []
    follow_path(m, waypoints, TRUSS_CONTROLS, on_step=rest.append, start=first[-1],
                linear_solver="superlu", descent_store=store)
    again = rest[0]
    assert (again.step, again.event, again.n, again.z) == (ev.step, ev.event, ev.n, ev.z)
    assert again.event_info["kind"] == ev.event_info["kind"] == "fold"
    assert abs(again.x[1] - ev.x[1]) < 1e-9
    assert again.event_info["energy_released"] == pytest.approx(
        ev.event_info["energy_released"], rel=1e-9)
    assert again.event_info["descent_iterations"] < ev.event_info["descent_iterations"]
    assert store.load(first[-1].step, ev.n, ev.z, m.n_dofs) is None
    assert rest[-1].z == -1.5 * m.h


def test_a_bifurcation_snap_interrupted_during_its_relaxation_resumes_past_it():
    """The column's pitchfork: the relaxation along the critical mode reports its
    constrained minima to the store too (on the coarse fig3 rod it took ~65 min before
    the descent began). Stopped at the first minimum and resumed, the snap starts from
    it — no relaxation again, fewer saves — and ends in the same buckled state with the
    same energy released. Same state: both on the exact buckled branch to 2e-5 in θ, the
    pitchfork test's bound at the snap, where the stiffness is 1.5e-3 N/rad (measured
    1.5e-6 and 2.2e-6). Not to each other by less: they are 7e-7 apart, and the
    descents take different iterates; with every solve perturbed by 1e-11 of itself
    they ended 2.1e-6 apart."""
    m = Column()
    _, _, theta, _ = column_exact(m)
    controls = PathControls(initial_step=0.05, min_step=1e-6, max_step=0.1,
                            locate_tolerance=1e-4)
    waypoints = [(0.0, 0.0), (0.0, 1.0)]
    full_store = _CountingStore()
    _, full = _run(m, waypoints, controls, descent_store=full_store)
    ev = next(r for r in full if r.event)
    assert ev.event_info["kind"] == "bifurcation"
    assert full_store.saves >= 3 and np.all(np.diff(full_store.energies) < 0)

    store = _CountingStore(stop_after=1)
    first = []
    with pytest.raises(_Interrupted):
        follow_path(m, waypoints, controls, on_step=first.append,
                    linear_solver="superlu", descent_store=store)
    assert first[-1].step == ev.step - 1
    saved = store.load(first[-1].step, ev.n, ev.z, m.n_dofs)
    assert saved is not None and saved[0] != 0.0  # off the straight branch already

    store.stop_after, store.saves = None, 0
    rest = []
    follow_path(m, waypoints, controls, on_step=rest.append, start=first[-1],
                linear_solver="superlu", descent_store=store)
    again = rest[0]
    assert (again.step, again.event, again.z) == (ev.step, ev.event, ev.z)
    assert abs(again.x[0] - theta(ev.z)) < 2e-5 and abs(ev.x[0] - theta(ev.z)) < 2e-5
    assert again.event_info["energy_released"] == pytest.approx(
        ev.event_info["energy_released"], abs=1e-11)
    assert store.saves < full_store.saves - 1
    assert store.load(first[-1].step, ev.n, ev.z, m.n_dofs) is None


def test_a_failed_snap_leaves_its_last_iterate_in_the_store(monkeypatch):
    """A snap whose descent ends without a stable state (its budget spent: here every
    descent saves one iterate, then gives up) makes the follower stop, but the store
    keeps the iterate, so that --resume continues that descent with a new budget
    (``[solver] snap_iterations``) instead of starting it again."""
    import solver.snaps as snaps

    def failing(model, x, *args, on_accept=None, **kw):
        on_accept(x, float(model.energy(x)))
        return None

    monkeypatch.setattr(snaps, "snap_to_stable", failing)
    m = Truss()
    store = DescentStore()
    delivered = []
    with pytest.raises(PathError):
        follow_path(m, [(0.0, m.h), (0.0, -1.5 * m.h)], TRUSS_CONTROLS,
                    on_step=delivered.append, linear_solver="superlu",
                    descent_store=store)
    step, n, z, _x = store._saved
    assert step == delivered[-1].step
    assert store.load(step, n, z, m.n_dofs) is not None


@pytest.mark.parametrize("snap_extrapolate", [False, True])
def test_the_snap_descent_extrapolates_only_when_asked(monkeypatch, snap_extrapolate):
    """PathControls.snap_extrapolate reaches the snap's descent (snap_to_stable's
    controls) and nothing else: the path's own solves keep ``newton``'s setting. Either
    way the truss snaps to its far branch, exact to 1e-6 (as in the test above)."""
    import dataclasses

    import solver.snaps as snaps

    seen = []
    real = snaps.snap_to_stable

    def spy(model, x, mode, lam, blocks, controls, *args, **kw):
        seen.append(controls.extrapolate)
        return real(model, x, mode, lam, blocks, controls, *args, **kw)

    monkeypatch.setattr(snaps, "snap_to_stable", spy)
    m = Truss()
    _, wc, _, far, _ = truss_exact(m)
    controls = dataclasses.replace(TRUSS_CONTROLS, snap_extrapolate=snap_extrapolate)
    assert controls.newton.extrapolate  # the path's descents extrapolate by default
    result, recs = _run(m, [(0.0, m.h), (0.0, -1.5 * m.h)], controls)
    assert result.completed and seen == [snap_extrapolate]
    ev = result.events[0]
    assert abs(ev.x[1] - far(ev.z)) < 1e-6 and ev.event_info["kind"] == "fold"


def test_a_release_within_the_works_uncertainty_is_no_snap():
    """_no_jump: a descent that found the same branch again near a fold 'releases' the
    trapezoidal work's error. Figures of the 3D fig3 rod past its absorption (E = 10.66
    N·mm, released 1.2e-8 N·mm, above 1e-9·E, within the bracket's uncertainty
    ½|Δg_c·Δx_c| = 6.7e-8): no snap. The injection (0.5 N·mm against 2.7e-4), or the
    same small release with a changed perversion count, are snaps."""
    from solver.snaps import _no_jump

    controls = PathControls()
    near_fold = dict(energy_before=10.661932, energy_after=10.662119, work=1.87e-4,
                     energy_released=1.2e-8, work_uncertainty=6.7e-8,
                     perversions_before=0, perversions_after=0)
    assert _no_jump(near_fold, controls)
    assert not _no_jump({**near_fold, "work_uncertainty": 0.0}, controls)
    assert not _no_jump({**near_fold, "perversions_after": 1}, controls)
    injection = dict(energy_before=8.30, energy_after=7.80, work=8e-4, energy_released=0.4987,
                     work_uncertainty=2.7e-4, perversions_before=0, perversions_after=1)
    assert not _no_jump({**injection, "perversions_after": 0}, controls)


class StiffRing:
    """A bead (x, y) on a ring of radius 1 about the clamped point (0, c), the ring a
    spring of stiffness k, under a weight w: E = ½k(r − 1)² + w·y, r = |(x, y − c)|.
    The bead's top (0, c + 1 + …) is a saddle, its bottom the minimum. A Newton step
    along the ring leaves it by the square of the angle turned, which k penalises: the
    3D rod's volumes under a rotation and K = 2000 μ, in two dofs. ``stages``: the
    stiffnesses of its ``volumetric_continuation`` (softest first; none by default)."""

    n_dofs = 3
    clamped = np.array([2])

    def __init__(self, k=1e4, w=1.0, stages=(), w_stages=None):
        self.k, self.w, self.stages = k, w, tuple(stages)
        self.w_stages = w if w_stages is None else w_stages

    def volumetric_continuation(self):
        weights = np.broadcast_to(self.w_stages, (len(self.stages),))
        return [StiffRing(k, float(w)) for k, w in zip(self.stages, weights, strict=True)]

    def _d(self, x):
        d = np.array([x[0], x[1] - x[2]])
        return d, float(np.hypot(*d))

    def energy(self, x):
        _, r = self._d(x)
        return 0.5 * self.k * (r - 1.0) ** 2 + self.w * x[1]

    def gradient(self, x):
        d, r = self._d(x)
        f = self.k * (r - 1.0) * d / r
        return np.array([f[0], f[1] + self.w, -f[1]])

    def hessian(self, x):
        d, r = self._d(x)
        dd = np.outer(d, d) / r**2
        h_d = self.k * (dd + (r - 1.0) / r * (np.eye(2) - dd))
        j = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -1.0]])
        return sp.csr_matrix(j.T @ h_d @ j)


def _ring_snap(ring, start):
    from solver.stability import snap_to_stable

    blocks = FreeBlocks(ring.n_dofs, ring.clamped)
    return snap_to_stable(ring, start, None, math.nan, blocks,
                          NewtonControls(tolerance=1e-10), 1e-3, "superlu")


def test_the_snap_descends_through_the_softer_stages_to_the_same_minimum():
    """From beside the ring's top (1e-3 rad off it) to the bottom, half a turn away: the
    descent through the softer rings k = 1e2, 1e3 first ends at the same minimum as the
    direct descent at k = 1e4 (to 1e-9 of the radius: both converge to 1e-10 of the
    reaction w over stiffnesses ≥ w), in fewer factorisations (measured 27 against 85;
    asserted fewer by a third). A continuation whose stages lead the wrong way (their
    weight reversed: their minimum is the top) costs its iterations and falls back to the
    direct descent from the start, to the same minimum."""
    start = np.array([math.sin(1e-3), math.cos(1e-3), 0.0])
    bottom = np.array([0.0, -1.0 - 1.0 / 1e4, 0.0])  # r − 1 = w/k at the bottom

    def check(outcome):
        assert outcome is not None and outcome.linearisation.stable
        assert np.max(np.abs(outcome.x - bottom)) < 1e-9
        return outcome.iterations

    direct = check(_ring_snap(StiffRing(), start))
    staged = check(_ring_snap(StiffRing(stages=(1e2, 1e3)), start))
    wrong = check(_ring_snap(StiffRing(stages=(1e2, 1e3), w_stages=-1.0), start))
    print(f"\nfactorisations: direct {direct}, staged {staged}, wrong stages {wrong}")
    assert staged <= 2 * direct / 3
    assert wrong > direct


def test_a_snap_interrupted_inside_a_softer_stage_resumes_there():
    """The ring's staged snap stopped at its 3rd iterate of the stage k = 1e2 and
    resumed from that StageIterate: the same minimum as the uninterrupted snap (1e-9),
    in fewer factorisations than the whole chain again. Resumed instead from the last
    iterate of the stage k = 1e3, fewer still. Before this, an interrupted stage's
    progress was lost: the snap restarted its chain from the start."""
    from solver.stability import StageIterate, snap_to_stable

    class Stop(Exception):
        pass

    ring = StiffRing(stages=(1e2, 1e3))
    start = np.array([math.sin(1e-3), math.cos(1e-3), 0.0])
    bottom = np.array([0.0, -1.0 - 1.0 / 1e4, 0.0])
    blocks = FreeBlocks(ring.n_dofs, ring.clamped)

    def snap(**kw):
        return snap_to_stable(ring, start, None, math.nan, blocks,
                              NewtonControls(tolerance=1e-10), 1e-3, "superlu", **kw)

    seen: list[StageIterate] = []
    full = snap(on_stage=seen.append)
    assert full is not None and np.max(np.abs(full.x - bottom)) < 1e-9
    assert [it.stage for it in seen] == sorted(it.stage for it in seen)
    assert {it.stage for it in seen} == {0, 1} and all(it.first == 0 for it in seen)
    assert all(np.array_equal(it.y, seen[0].y) for it in seen)

    kept = []

    def stop_at_third(it):
        kept.append(it)
        if len(kept) == 3:
            raise Stop

    with pytest.raises(Stop):
        snap(on_stage=stop_at_third)
    assert kept[-1].stage == 0
    resumed = snap(resume_stage=kept[-1])
    assert resumed is not None and resumed.linearisation.stable
    assert np.max(np.abs(resumed.x - bottom)) < 1e-9
    assert resumed.iterations < full.iterations
    later = snap(resume_stage=[it for it in seen if it.stage == 1][-1])
    assert np.max(np.abs(later.x - bottom)) < 1e-9
    assert later.iterations < resumed.iterations


def test_a_stage_iterate_of_another_chain_restarts_the_chain_from_its_start(monkeypatch):
    """A StageIterate carries its chain's stage labels: resumed into the same chain, its
    stage's descent starts from its x; into a chain that changed since (here the ring's
    stages 1e2, 1e3 became 1e3 alone, as [solver] snap_softest_bulk_ratio = 200 did to
    K/μ = 20, 200), its stage index would name another rod, so the chain starts again
    from its y. Both end at the bottom. (Without the labels' test the second run's first
    descent, at k = 1e3 as well, would start from x.)"""
    import solver.stability as stability
    from solver.stability import StageIterate, snap_to_stable

    starts, minimize = [], stability.minimize_energy

    def recording(model, x, *args, **kwargs):
        starts.append((model.k, np.array(x, dtype=float)))
        return minimize(model, x, *args, **kwargs)

    monkeypatch.setattr(stability, "minimize_energy", recording)
    start = np.array([math.sin(1e-3), math.cos(1e-3), 0.0])
    bottom = np.array([0.0, -1.0 - 1.0 / 1e4, 0.0])
    blocks = FreeBlocks(3, np.array([2]))
    y = np.array([math.sin(0.3), math.cos(0.3), 0.0])
    x_mid = np.array([math.sin(1.0), math.cos(1.0), 0.0])
    saved = StageIterate(0, 1, x_mid, y, ("", ""))  # StiffRing's stages have no label
    for stages, first_start in (((1e2, 1e3), x_mid), ((1e3,), y)):
        starts.clear()
        ring = StiffRing(stages=stages)
        out = snap_to_stable(ring, start, None, math.nan, blocks,
                             NewtonControls(tolerance=1e-10), 1e-3, "superlu",
                             resume_stage=saved)
        assert out is not None and np.max(np.abs(out.x - bottom)) < 1e-9
        assert starts[0][0] == 1e3 and np.array_equal(starts[0][1], first_start)


def test_the_softer_stages_iterates_reach_the_progress_callback_and_never_the_store():
    """A stage's iterates lie above E(y) on the true model (its volumes are a softer
    rod's), so a resumed snap must not start from them: they go to ``on_progress`` with
    the stage's label, in the order the stages run, and ``on_accept`` (the descent
    store) only hears of the model's own iterates below E(y)."""
    from solver.stability import snap_to_stable

    ring = StiffRing(stages=(1e2, 1e3))
    start = np.array([math.sin(1e-3), math.cos(1e-3), 0.0])
    e_start = ring.energy(start)
    saved, shown = [], []
    outcome = snap_to_stable(ring, start, None, math.nan, FreeBlocks(3, ring.clamped),
                             NewtonControls(tolerance=1e-10), 1e-3, "superlu",
                             on_accept=lambda x, e: saved.append((ring.energy(x), e)),
                             on_progress=lambda label, e: shown.append(label))
    assert outcome is not None and outcome.linearisation.stable
    labels = [label for i, label in enumerate(shown) if i == 0 or shown[i - 1] != label]
    assert labels[:2] == ["stage 1/2", "stage 2/2"] and set(labels) <= {
        "stage 1/2", "stage 2/2", ""}
    assert saved and all(e_true == e and e < e_start for e_true, e in saved)
    # every accepted iterate is heard of once, by one of the two
    assert len(saved) + len(shown) <= outcome.iterations * (1 + NewtonControls().chord_steps)


def test_a_chain_that_goes_back_to_the_saddle_is_tried_again_without_its_first_stage():
    """The first softer ring has its weight reversed, so from beside the top its descent
    goes back to the top (the saddle y has left, like a softer rod whose symmetric helix
    is still stable there); the second one goes on, but from the top it stays there, and
    so does the true descent: that chain ends above E(y). The chain without the first
    stage then reaches the bottom, the same minimum (1e-9, as above), for fewer
    factorisations than the direct descent (measured 52 against 77; the failed chain
    followed by the direct descent costs more than that). y is relaxed across the ring
    (r − 1 = −w·cos θ/k), as the relaxation's constrained minima are, so it lies below
    the top's energy."""
    from solver.stability import _descend

    ring = StiffRing(stages=(1e2, 1e3), w_stages=(-1.0, 1.0))
    blocks = FreeBlocks(ring.n_dofs, ring.clamped)
    top = np.array([0.0, 1.0 - 1.0 / 1e4, 0.0])
    theta = 1e-3
    start = np.array([math.sin(theta), math.cos(theta), 0.0]) * (1 - math.cos(theta) / 1e4)
    assert ring.energy(start) < ring.energy(top) - 1e-7
    bottom = np.array([0.0, -1.0 - 1.0 / 1e4, 0.0])
    controls = NewtonControls(tolerance=1e-10)
    res = _descend(ring, start, controls, "superlu", blocks, 0.0, None)
    direct = _descend(StiffRing(), start, controls, "superlu", blocks, 0.0, None)
    print(f"\nfactorisations: {res.iterations}, the direct descent {direct.iterations}")
    for r in (res, direct):
        assert r.converged and np.max(np.abs(r.x - bottom)) < 1e-9
    assert res.iterations < direct.iterations

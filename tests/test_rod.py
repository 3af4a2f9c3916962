"""The Kirchhoff clamped rod (kirchhoff/rod.py) against independent references.

References: finite differences of the energy (gradient, Hessian, loads), parallel
transport computed directly (reference twist), rigid-motion invariance, the exact
uniformly twisted straight rod, Greenhill's buckling torque of a clamped straight rod,
the inextensible limit, and the shared path follower's energy balance.
All rods are short and coarse: the whole file runs in well under a minute.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse.linalg as spla
from scipy.optimize import brentq

from casemodel.case import case_from_dict
from kirchhoff.rod import KirchhoffRod, _gauge_frame, _reference_twist
from solver.model import ClampedModel


def _rod(**tables) -> KirchhoffRod:
    return KirchhoffRod.from_case(case_from_dict(tables))


def _short_helix(epc=8, coils=2.0, **rod) -> KirchhoffRod:
    return _rod(geometry={"coils": coils}, rod={"elements_per_coil": epc, **rod})


def _newton(rod, x, n, z, tol=1e-10, maxit=30):
    """Test-local Newton at fixed clamps (the production follower is solver.path).
    Converged at ‖g_f‖ ≤ tol·max(1 N, ‖g_c‖), or at the forces' round-off floor: a
    residual that fell by less than half in an iteration, below 100 times that bound.
    The floor grows with the stretching stiffness K (a force is K times a change of
    length known to eps·|x|): after convergence the residual measured, under the
    SkylakeX, Haswell and Sandybridge kernels, 1e-3, 1e-2 and 0.11 of the bound
    (median; at most 0.004, 0.04 and 0.36) at K = 10, 100 and 1000 EA, so the
    stiffest rod of test_inextensible_limit would otherwise hang on a factor 3."""
    x = x.copy()
    x[rod.clamped] = rod.clamp_values(n, z)
    f = rod.free
    previous = math.inf
    for _ in range(maxit):
        g, h = rod.gradient_and_hessian(x)
        r = np.linalg.norm(g[f])
        bound = tol * max(1.0, np.linalg.norm(g[rod.clamped]))
        if r <= bound or (r > 0.5 * previous and r <= 100 * bound):
            return x
        previous = r
        x[f] += spla.spsolve(h[f][:, f].tocsc(), -g[f])
    raise AssertionError(f"test Newton did not converge at n = {n}, z = {z}")


def _walk(rod, x, start, end, steps):
    """Equilibria along a straight line in (n, z), secant-predicted."""
    prev = None
    for k in range(1, steps + 1):
        n, z = (start[i] + k / steps * (end[i] - start[i]) for i in range(2))
        guess = x if prev is None else 2 * x - prev
        prev, x = x, _newton(rod, guess, n, z)
    return x


def test_implements_the_clamped_model_interface():
    rod = _short_helix()
    assert isinstance(rod, ClampedModel)
    assert rod.n_dofs == 4 * rod.n_edges + 3 and rod.clamped.size == 14
    # the clamp values at the natural state are the natural state's own clamped dofs
    x0 = rod.natural_state()
    g = case_from_dict({"geometry": {"coils": 2.0}}).geometry
    np.testing.assert_allclose(rod.clamp_values(g.coils, g.z0), x0[rod.clamped], atol=1e-12)


def test_natural_helix_is_stress_free_and_stable():
    rod = _short_helix()
    x0 = rod.natural_state()
    assert rod.energy(x0) == pytest.approx(0.0, abs=1e-14)
    g, h = rod.gradient_and_hessian(x0)
    assert np.abs(g).max() < 1e-12
    f = rod.free
    assert np.linalg.eigvalsh(h[f][:, f].toarray())[0] > 0
    # the discrete natural helix has the helix's curvature and torsion, O(h²) off:
    # 2 tan(φ/2)/h against κ for a turning angle φ = κh — 7% at 8 edges per coil,
    # 0.8% at 24 (measured), so 1.5% at 24 detects a wrong formula, not the O(h²)
    geo = case_from_dict({"geometry": {"coils": 2.0}}).geometry
    k = _short_helix(epc=24).strains(_short_helix(epc=24).natural_state())
    np.testing.assert_allclose(np.hypot(k[:, 0], k[:, 1]), geo.kappa0, rtol=1.5e-2)
    np.testing.assert_allclose(k[:, 2], geo.chirality * geo.tau0, rtol=1.5e-2)


def test_gradient_and_hessian_match_finite_differences():
    """Central differences with step 1e-6: truncation ~1e-12 relative, round-off
    ~1e-16·E/1e-6 ~ 1e-10 relative; 1e-6 leaves a wide margin, a wrong term is O(1)."""
    rod = _short_helix(epc=6, coils=1.5)
    rng = np.random.default_rng(1)
    x = rod.natural_state() + 0.05 * rng.standard_normal(rod.n_dofs)
    g, h = rod.gradient_and_hessian(x)
    np.testing.assert_allclose(rod.gradient(x), g, rtol=0, atol=1e-14 * np.abs(g).max())
    eye, step = np.eye(rod.n_dofs), 1e-6
    g_fd = np.array([(rod.energy(x + step * e) - rod.energy(x - step * e)) / (2 * step)
                     for e in eye])
    h_fd = np.array([(rod.gradient(x + step * e) - rod.gradient(x - step * e)) / (2 * step)
                     for e in eye])
    assert np.abs(g_fd - g).max() <= 1e-6 * np.abs(g).max()
    assert np.abs(h_fd - h.toarray()).max() <= 1e-6 * np.abs(h.toarray()).max()
    assert abs(h - h.T).max() <= 1e-12 * np.abs(h.toarray()).max()


def _deformed_helices(rod):
    """Two states far from the natural one, both admissible: a helix stretched 1.5×, its
    radius changed along the rod, turned by 3 coils plus 40 rad of twist offset (large
    θ), with noise; and a perversion-like state (the y coordinate × tanh: the handedness
    flips in the middle, large curvature and reference twist there), turned by 2 coils."""
    x0 = rod.natural_state()
    pos, th = rod._pos, rod._theta
    p = x0[pos]
    s = np.linspace(0.0, 1.0, len(p))
    rng = np.random.default_rng(7)
    a = x0.copy()
    a[pos] = np.column_stack([p[:, 0] * (1 + 0.2 * s), p[:, 1] * (1 - 0.1 * s), 1.5 * p[:, 2]])
    a[th] += 2 * math.pi * 3.0 * np.linspace(0, 1, len(th)) + 40.0
    a += 0.02 * rng.standard_normal(rod.n_dofs)
    b = x0.copy()
    b[pos] = np.column_stack([p[:, 0], p[:, 1] * np.tanh(4 * (2 * s - 1)), 1.3 * p[:, 2]])
    b[th] += 2 * math.pi * 2.0 * np.linspace(0, 1, len(th))
    b += 0.01 * rng.standard_normal(rod.n_dofs)
    return a, b


def test_vectorised_derivatives_match_finite_differences_on_deformed_helices():
    """The chain-rule gradient and Hessian (kirchhoff/rod_derivatives.py) against central
    differences of the energy and of the gradient, entry by entry, on two deformed
    helical states. stretch_factor = 1 (the smallest allowed) so that the stretching
    terms (K = 100 EA by default: 100× the others) do not hide a bending or twisting
    error under a tolerance relative to max |H|.

    Step 1e-5 (mm, rad): truncation ~h² × third derivatives ~ 1e-10 relative, round-off
    eps·|E|/h ~ 5e-10 (E ~ 20 N·mm). Measured: gradient error 1.5e-10·max|g|, Hessian
    error 6e-9 of |H_ij| + 1e-3·max|H| (the floor keeps the zero and tiny entries, where
    the FD noise is absolute, out of a relative test). Tolerances 1e-7 and 1e-6 leave a
    margin of ~200×; a wrong term is wrong by O(1) of itself, far above them."""
    rod = _short_helix(epc=8, coils=2.0, stretch_factor=1.0)
    eye, step = np.eye(rod.n_dofs), 1e-5
    for x in _deformed_helices(rod):
        assert math.isfinite(rod.energy(x))
        g, h = rod.gradient_and_hessian(x)
        hd = h.toarray()
        g_fd = np.array([(rod.energy(x + step * e) - rod.energy(x - step * e)) / (2 * step)
                         for e in eye])
        h_fd = np.array([(rod.gradient(x + step * e) - rod.gradient(x - step * e))
                         / (2 * step) for e in eye])
        assert np.abs(g_fd - g).max() <= 1e-7 * np.abs(g).max()
        floor = 1e-3 * np.abs(hd).max()
        assert np.max(np.abs(h_fd - hd) / (np.abs(hd) + floor)) <= 1e-6
        # exactly symmetric (the upper triangle is computed and mirrored), fixed pattern
        assert abs(h - h.T).max() == 0.0
        assert np.array_equal(h.indices, rod.hessian(rod.natural_state()).indices)


def test_compiled_stencil_derivatives_equal_the_vectorised_reference():
    """kirchhoff/rod_kernel.py (numba, one stencil at a time) against
    kirchhoff/rod_derivatives.py (numpy, all stencils at once): the same formulas summed
    in other orders, so equal to rounding — measured 4e-16 of max |·| on the paper's rod;
    1e-12 leaves a margin of 2 500 and a wrong or missing term is O(1) of itself. On the
    natural helix, the two deformed helices of _deformed_helices and a state with
    negative twist angles (every branch of the formulas' signs)."""
    from kirchhoff import rod_derivatives as rd
    from kirchhoff import rod_kernel as rk

    rod = _short_helix(epc=12, coils=3.0, stretch_factor=1.0)
    x0 = rod.natural_state()
    flipped = x0.copy()
    flipped[rod._theta] *= -1.0
    for x in (x0, *_deformed_helices(rod), flipped + 0.03):
        ev = rod._terms(x)
        t = ev["terms"]
        edge = np.stack([*t["t"], *t["a"], *t["b"], t["w"], t["length"], t["cos"],
                         t["sin"]], axis=1)
        node = np.stack([*t["kb"], t["chi"], *t["p"], *t["q"], t["det"], t["den"]], axis=1)
        lam = rod._strain_stiffness * ev["deviation"] + 0.1  # also where λ = 0 would hide
        g_ref, shared = rd.bend_twist_gradient(edge, node, lam)
        h_ref = rd.bend_twist_hessian(shared, lam, rod._strain_stiffness)
        g = rk.bend_twist_gradient(edge, node, lam)
        h = rk.bend_twist_hessian(edge, node, lam, rod._strain_stiffness)
        assert np.abs(g - g_ref).max() <= 1e-12 * np.abs(g_ref).max()
        assert np.abs(h - h_ref).max() <= 1e-12 * np.abs(h_ref).max()


def test_one_state_cache_is_consistent():
    """energy/gradient/hessian are cached on the last x: a new x, an x changed in place
    and the returned arrays changed by the caller must not give stale values. Compared
    exactly: a fresh rod repeats the same arithmetic on the same x in this process, so
    any other bits come from a stale or mixed-up cache."""
    rod = _short_helix(epc=6, coils=1.5)
    rng = np.random.default_rng(4)
    x1 = rod.natural_state() + 0.05 * rng.standard_normal(rod.n_dofs)
    x2 = x1 + 0.01 * rng.standard_normal(rod.n_dofs)

    def fresh(x):
        r = _short_helix(epc=6, coils=1.5)
        g, h = r.gradient_and_hessian(x)
        return r.energy(x), g, h.toarray()

    e1, g1, h1 = fresh(x1)
    e2, g2, h2 = fresh(x2)
    assert rod.energy(x1) == e1
    g = rod.gradient(x1)
    g[:] = 0.0  # the caller's copy: the cache keeps its own
    np.testing.assert_array_equal(rod.gradient(x1), g1)
    np.testing.assert_array_equal(rod.hessian(x1).toarray(), h1)
    assert rod.energy(x2) == e2
    np.testing.assert_array_equal(rod.gradient(x1), g1)
    y = x1.copy()
    rod.gradient(y)
    y[:] = x2  # changed in place after the call
    np.testing.assert_array_equal(rod.gradient(y), g2)
    np.testing.assert_array_equal(rod.hessian(y).toarray(), h2)
    e, g, h = rod.energy_gradient_hessian(x1)
    assert e == e1
    np.testing.assert_array_equal(g, g1)
    np.testing.assert_array_equal(h.toarray(), h1)


def _transport(t0, t1, v):
    axis, c = np.cross(t0, t1), t0 @ t1
    return v * c + np.cross(axis, v) + (axis @ v) / (1 + c) * axis


def test_reference_twist_is_the_parallel_transport_angle():
    """Closed-form solid angle against the angle between a(t1) and a(t0) transported."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        t0 = rng.standard_normal(3)
        t0[2] = abs(t0[2])
        t0 /= np.linalg.norm(t0)
        t1 = t0 + 0.4 * rng.standard_normal(3)
        t1 /= np.linalg.norm(t1)
        a0 = np.array(_gauge_frame(tuple(t0))[0])
        a1 = np.array(_gauge_frame(tuple(t1))[0])
        pa = _transport(t0, t1, a0)
        direct = math.atan2(np.cross(pa, a1) @ t1, pa @ a1)
        assert float(_reference_twist(tuple(t0), tuple(t1))) == pytest.approx(direct, abs=1e-12)


def _turned(rod, x, phi):
    """x turned about the axis by phi: positions rotated, twist angles + phi."""
    c, s = math.cos(phi), math.sin(phi)
    y = x.copy()
    p = x[rod._pos]
    y[rod._pos] = np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1],
                                   p[:, 2]])
    y[rod._theta] += phi
    return y


def test_energy_is_invariant_under_turns_about_the_axis():
    """E(Rz(φ)x, θ + φ) = E(x, θ), also for many turns: why the top clamp's twist angle
    is its natural value plus 2π(n − n0), with no modulo."""
    rod = _short_helix()
    rng = np.random.default_rng(3)
    x = rod.natural_state() + 0.03 * rng.standard_normal(rod.n_dofs)
    e = rod.energy(x)
    for phi in (0.7, 2 * math.pi, -9.5 * 2 * math.pi):
        assert rod.energy(_turned(rod, x, phi)) == pytest.approx(e, rel=1e-10)


def test_retract_keeps_the_linearised_edge_lengths_and_is_first_order_exact():
    """KirchhoffRod.retract(x, dx): every edge with a free node gets the length
    |e| + t·de (the linearisation of x + dx), to the Gauss–Newton steps' accuracy — the
    error after x + dx is O(|de|²) ~ 1e-4 mm here and each step squares it, so 1e-12 mm
    after two; the clamped dofs and the twist angles move by exactly dx; and it agrees
    with x + dx to first order: halving dx divides the difference by ~4 (3.5–4.5)."""
    rod = _short_helix(epc=12, coils=2.0)
    rng = np.random.default_rng(8)
    x = rod.natural_state() + 0.02 * rng.standard_normal(rod.n_dofs)
    x[rod.clamped] = rod.clamp_values(1.9, 0.9 * rod.length)
    dx = 0.01 * rng.standard_normal(rod.n_dofs)
    dx[rod.clamped] = 0.0

    def lengths(v):
        return np.linalg.norm(np.diff(v[rod._pos], axis=0), axis=1)

    e = np.diff(x[rod._pos], axis=0)
    linear = lengths(x) + np.einsum("ij,ij->i", e / lengths(x)[:, None],
                                    np.diff(dx[rod._pos], axis=0))
    y = rod.retract(x, dx)
    assert np.abs(lengths(y) - linear)[1:-1].max() <= 1e-12
    assert np.abs(lengths(x + dx) - linear)[1:-1].max() > 1e-6  # what it removes
    assert np.array_equal(y[rod.clamped], x[rod.clamped])
    assert np.array_equal(y[rod._theta], (x + dx)[rod._theta])
    gaps = [np.abs(rod.retract(x, dx / 2**k) - (x + dx / 2**k)).max() for k in range(3)]
    assert all(3.5 < a / b < 4.5 for a, b in zip(gaps[:-1], gaps[1:], strict=True))


def test_newton_with_the_retract_reaches_the_same_equilibrium_in_fewer_iterations():
    """One unwinding step of 0.05 turn on a stretched 3-coil rod, from the linear
    predictor, with and without KirchhoffRod.retract (NewtonControls.retract): the same
    equilibrium (1e-8 mm: both converge to a relative residual of 1e-10) in fewer
    iterations with it (measured 4 against 7 on this step)."""
    import dataclasses

    from solver.linear import DirectSolver
    from solver.newton import FreeBlocks, NewtonControls, newton_solve, set_clamps

    rod = _short_helix(epc=24, coils=3.0)
    z = 0.8 * rod.length
    x = _walk(rod, rod.natural_state(), (3.0, rod.geometry.z0), (3.0, z), 6)
    blocks = FreeBlocks(rod.n_dofs, rod.clamped)
    f, c = blocks.free, blocks.clamped
    y = set_clamps(rod, x, 2.95, z)
    h = rod.hessian(x)
    dc = y[c] - x[c]
    y[f] = x[f] + spla.spsolve(h[f][:, f].tocsc(), -(rod.gradient(x)[f] + h[f][:, c] @ dc))
    runs = {}
    for retract in (True, False):
        controls = dataclasses.replace(NewtonControls(tolerance=1e-10), retract=retract)
        runs[retract] = newton_solve(rod, y, controls, DirectSolver("auto"), blocks)
        assert runs[retract].converged
    assert np.abs(runs[True].x - runs[False].x).max() < 1e-8
    assert runs[True].iterations < runs[False].iterations


def test_straight_rod_uniform_twist_is_exact():
    """Straight rod (radius 0) turned by φ at fixed length: M = Cφ/L, T = 0 exactly,
    bottom loads opposite (the discrete twist is uniform, so no discretisation error)."""
    rod = _rod(geometry={"radius": 0.0, "coils": 4.0}, rod={"elements_per_coil": 5})
    n0, length = 4.0, rod.length
    x = _newton(rod, rod.natural_state(), n0 + 0.2, length)
    loads = rod.loads(x, rod.gradient(x))
    expected = rod.stiffness.twisting * 2 * math.pi * 0.2 / length
    assert loads.torque == pytest.approx(expected, rel=1e-9)
    assert abs(loads.tension) < 1e-9 * expected
    assert loads.torque_bottom == pytest.approx(-expected, rel=1e-9)


def _greenhill_torque(elements_per_coil):
    rod = _rod(geometry={"radius": 0.0, "coils": 4.0},
               rod={"elements_per_coil": elements_per_coil})
    length, n0 = rod.length, 4.0
    frac = np.clip((rod.s_nodes[:-1] + rod.h / 2) / length, 0.0, 1.0)  # edge midpoints

    def lowest(phi):
        x = rod.natural_state()
        x[rod._theta] += phi * frac  # the exact uniformly twisted equilibrium
        x[rod.clamped] = rod.clamp_values(n0 + phi / (2 * math.pi), length)
        h = rod.hessian(x)[rod.free][:, rod.free].toarray()
        return scipy.linalg.eigh(h, eigvals_only=True, subset_by_index=[0, 0])[0]

    phi_c = brentq(lowest, 10.0, 16.0, xtol=1e-8)
    return rod.stiffness.twisting * phi_c / length * length / rod.stiffness.bending


def test_greenhill_buckling_torque_converges_at_second_order():
    """A clamped straight rod under twist at T = 0 loses stability at M L/B = 2·4.4934
    (4.4934 the first positive root of tan x = x; Greenhill). Measured with 40 and 80
    elements: 8.784 and 8.934 (errors 2.3% and 0.59%, ratio 3.8): second order."""
    exact = 2 * 4.493409457909064
    m10, m20 = _greenhill_torque(10), _greenhill_torque(20)
    e10, e20 = exact - m10, exact - m20
    assert abs(e20) / exact < 0.01  # 80 elements: within 1%
    assert 3.3 < e10 / e20 < 4.7  # second order (measured 3.8)


def test_loads_are_the_derivatives_of_the_energy():
    """dE = 2π M dn + T dz (docs/outputs.md) by central differences of equilibrium
    energies; 1e-5 relative covers the Newton tolerance and the O(δ²) truncation."""
    rod = _short_helix(epc=10)
    geo = case_from_dict({"geometry": {"coils": 2.0}}).geometry
    n1, z1 = geo.coils - 0.4, 0.6 * rod.length
    x = _walk(rod, rod.natural_state(), (geo.coils, geo.z0), (n1, z1), 24)
    loads = rod.loads(x, rod.gradient(x))
    dn, dz = 1e-4, 1e-3
    m_fd = (rod.energy(_newton(rod, x, n1 + dn, z1))
            - rod.energy(_newton(rod, x, n1 - dn, z1))) / (2 * dn) / (2 * math.pi)
    t_fd = (rod.energy(_newton(rod, x, n1, z1 + dz))
            - rod.energy(_newton(rod, x, n1, z1 - dz))) / (2 * dz)
    assert loads.torque == pytest.approx(m_fd, rel=1e-5)
    assert loads.tension == pytest.approx(t_fd, rel=1e-5)
    assert loads.tension > 0  # stretched beyond z0: the mandrel pulls
    # the bottom mandrel balances the top one (global equilibrium)
    assert loads.torque_bottom == pytest.approx(-loads.torque, rel=1e-6)
    assert loads.tension_bottom == pytest.approx(-loads.tension, rel=1e-6)


def test_inextensible_limit():
    """The loads converge as 1/K when the stretching stiffness K grows: the change from
    K to 10K falls ≈10× per decade; from the default 100·EA to 1000·EA it was measured
    1.4e-3 of M and 2.9e-4 of T on this state, so 2e-3 bounds the default's error."""
    geo = case_from_dict({"geometry": {"coils": 2.0}}).geometry
    out = []
    for factor in (10.0, 100.0, 1000.0):
        rod = _short_helix(epc=8, stretch_factor=factor)
        x = _walk(rod, rod.natural_state(), (geo.coils, geo.z0),
                  (geo.coils - 0.3, 0.7 * rod.length), 20)
        ld = rod.loads(x, rod.gradient(x))
        out.append((ld.torque, ld.tension))
    out = np.array(out)
    d1, d2 = np.abs(out[1] - out[0]), np.abs(out[2] - out[1])
    assert np.all(d1 / d2 > 5) and np.all(d1 / d2 < 20)
    assert np.all(d2 / np.abs(out[2]) < 2e-3)


def test_the_jump_tests_work_is_the_clamps_in_n_and_z():
    """The path follower's energy-balance test (solver.step_control._jumped) takes the
    clamps' work as the trapezoidal rule in (n, z) over the loads M and T. On a
    genuine unwinding step of 0.05 turn (3 coils at 12 elements per coil, z = 0.82 L,
    both ends Newton-converged) that matches the energy change to 0.7 % (the rule's
    O(h³) error; bound 2 %), and the step is not a jump. The rule along the clamped
    dofs' chords, which the test used before, missed it by 29 %, beyond the 20 % of
    jump_tolerance: the clamp's torque is a couple of large forces on nodes one edge
    apart, each moving on an arc, so the step was rejected."""
    from solver.nonlinear import NewtonResult
    from solver.path_controls import PathControls
    from solver.step_control import _clamp_work, _jumped, _State

    rod = _short_helix(epc=12, coils=3.0)
    geometry = case_from_dict({"geometry": {"coils": 3.0}}).geometry
    z = 0.82 * rod.length
    x = _walk(rod, rod.natural_state(), (3.0, geometry.z0), (3.0, z), 8)
    xa = _walk(rod, x, (3.0, z), (2.5, z), 10)
    xb = _walk(rod, xa, (2.5, z), (2.45, z), 4)
    ga, gb = rod.gradient(xa), rod.gradient(xb)
    ea, eb = rod.energy(xa), rod.energy(xb)
    work = _clamp_work(rod.loads(xa, ga), rod.loads(xb, gb), 2.45 - 2.5, 0.0)
    assert abs((eb - ea) - work) < 0.02 * abs(eb - ea)
    c = rod.clamped
    chord = 0.5 * float((ga[c] + gb[c]) @ (xb[c] - xa[c]))
    assert abs((eb - ea) - chord) > PathControls().jump_tolerance * abs(eb - ea)
    state = _State(xa, ga, ea, None, 0, 0.0, 2.5, z, 0.01, 0)
    res = NewtonResult(xb, True, 4, "converged", [], 1.0, eb, gb, 0)
    assert not _jumped(rod, state, res, 2.45, z, PathControls())


def test_write_rod_results_with_the_shared_follower(tmp_path):
    """A short protocol through solver.path: files, columns, shapes, and the energy
    balance ΔE = ∫ 2π M dn + T dz along the (snap-free) path, trapezoidal rule; its
    error is O(step²) of the path — 1% of the work covers it."""
    from kirchhoff.rod import write_rod_results
    from kirchhoff.rod_output import ROD_COLUMNS

    case = case_from_dict({
        "geometry": {"coils": 2.0},
        "rod": {"elements_per_coil": 8},
        "protocol": {"path": [[2.0, 0.5], [1.7, 0.5]], "max_step": 0.02},
        "output": {"vtu_every": 5},
    })
    paths = write_rod_results(case, tmp_path)
    assert [p.name for p in paths] == ["rod.csv", "rod.pvd"]
    lines = (tmp_path / "rod.csv").read_text().strip().split("\n")
    assert tuple(lines[0].split(",")) == ROD_COLUMNS
    rows = [dict(zip(ROD_COLUMNS, line.split(","), strict=True)) for line in lines[1:]]
    n = np.array([float(r["n"]) for r in rows])
    z = np.array([float(r["z"]) for r in rows])
    m = np.array([float(r["torque"]) for r in rows])
    t = np.array([float(r["tension"]) for r in rows])
    e = np.array([float(r["energy"]) for r in rows])
    assert {r["state"] for r in rows} == {"+"} and all(r["event"] == "" for r in rows)
    # 2 coils stretched to z/L = 0.5 and unwound a little: far from contact (mesh.contact)
    assert all(0.5 < float(r["contact_gap"]) < 10.0 for r in rows)
    work = np.sum(0.5 * (2 * np.pi * (m[1:] + m[:-1]) * np.diff(n) + (t[1:] + t[:-1])
                         * np.diff(z)))
    assert e[-1] - e[0] == pytest.approx(work, rel=1e-2)
    assert n[-1] == pytest.approx(1.7) and z[-1] == pytest.approx(0.5 * case.geometry.length)
    frames = ET.parse(tmp_path / "rod.pvd").getroot().findall(".//DataSet")
    assert frames and (tmp_path / frames[-1].get("file")).exists()
    piece = ET.parse(tmp_path / frames[-1].get("file")).getroot().find(".//Piece")
    names = {a.get("Name") for a in piece.find("PointData")}
    assert {"radius", "handedness", "arclength"} <= names
    # 16 elements: the two clamped sections and the 16 nodes between them (h/2 inside)
    assert int(piece.get("NumberOfPoints")) == 2 * 8 + 2
    # the state as field data, read back with VTK's XML reader (the one ParaView uses)
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(tmp_path / frames[-1].get("file")))
    reader.Update()
    fd = reader.GetOutput().GetFieldData()
    fields = {fd.GetArrayName(i): float(vtk_to_numpy(fd.GetArray(i))[0])
              for i in range(fd.GetNumberOfArrays())}
    step = int(float(frames[-1].get("timestep")))
    row = next(r for r in rows if int(r["step"]) == step)
    for key in ("n", "z", "torque", "tension", "energy", "alpha"):
        assert fields[key] == pytest.approx(float(row[key]), rel=1e-12, abs=1e-15)
    assert fields["step"] == step
    # the binary arrays read back exactly: the arclength stations, the polyline through
    # all points, a radius of d/2, handedness in {−1, 0, 1}
    rod = KirchhoffRod.from_case(case)
    polydata = reader.GetOutput()
    arrays = polydata.GetPointData()
    assert np.array_equal(vtk_to_numpy(arrays.GetArray("arclength")), rod.s)
    assert np.all(vtk_to_numpy(arrays.GetArray("radius")) == 0.5 * case.geometry.thickness)
    assert set(vtk_to_numpy(arrays.GetArray("handedness")).tolist()) <= {-1, 0, 1}
    assert np.array_equal(vtk_to_numpy(polydata.GetLines().GetConnectivityArray()),
                          np.arange(rod.s.size))
    points = vtk_to_numpy(polydata.GetPoints().GetData())
    assert points.shape == (rod.s.size, 3) and np.all(np.isfinite(points))
    # the centerline's clamped ends: the bottom one where the natural helix has it
    np.testing.assert_allclose(points[0], rod.centerline(rod.natural_state())[0], atol=1e-12)


def test_clamped_rod_unwinds_through_one_injection_and_one_absorption(tmp_path):
    """The paper's protocol on a 6-coil rod (the paper's section, pitch and z/L = 0.82;
    16 elements per coil): the whole sequence the FE run must show, on the rod model.

    Measured (2026-12-12): injection at n = 2.788 with a jump of M of +0.0914 N·mm,
    absorption at n = −2.039 with +0.0007 N·mm (located since 2026-12-20: −1.995, the
    state before 4e-4 turn earlier; −2.039 was the first state past it, 0.05 turn on);
    the perversion from s/L = 0.73 to 0.17, never back; plateau mean −0.05455 N·mm
    against the biphasic −0.05326 at n = 0 (2.4 %: 6 coils leave boundary layers of
    ~0.4 coil at each clamp); the M(n) oscillation's fitted period 1.005 turns; energy
    balance per snap-free segment ≤ 1.1e-4.
    """
    from kirchhoff.biphasic import BiphasicRod, equilibrium
    from kirchhoff.rod import write_rod_results
    from postprocess.summary import model_summary
    from postprocess.tables import read_table

    case = case_from_dict({
        "geometry": {"coils": 6.0}, "rod": {"elements_per_coil": 16},
        "protocol": {"z_over_L": 0.82, "max_step": 0.02}, "output": {"vtu_every": 1000},
    })
    write_rod_results(case, tmp_path)
    t = read_table(tmp_path / "rod.csv")
    z = 0.82 * case.geometry.length
    rows = np.flatnonzero(np.abs(t["z"] - z) <= 1e-9 * z)
    s = model_summary(t, z, case.geometry.coils)

    # (+) → (+/−) → (−), each once, with one injection and one absorption between them
    states = [str(v) for v in t["state"][rows]]
    runs = [v for i, v in enumerate(states) if i == 0 or v != states[i - 1]]
    assert runs == ["+", "mixed", "-"]
    assert s["events"] == {"absorption": 1, "injection": 1}
    assert t["n"][rows][-1] == pytest.approx(-case.geometry.coils)

    # α in the inverted state changes smoothly from one state to the next: the inverted
    # helix's axis leaves z, and about z (0.106) or about the untapered one-coil mean
    # (0.077) its clamp layers came and went; about mesh.rodgeometry.clamped_rod_axis
    # the largest change is 0.008 (measured), asserted 0.02
    inverted = rows[np.array(states) == "-"]
    assert np.max(np.abs(np.diff(t["alpha"][inverted]))) < 0.02

    # the perversion enters at the turned (top) clamp and travels down, monotonically
    travel = s["perversion_travel"]
    assert travel["start"] > 0.6 and travel["end"] < 0.3
    assert travel["backtrack"] <= 5e-3  # a fraction of one element (1/96 of L)

    # the continuous absorption located as the snaps are (PathControls.
    # locate_phase_changes): the state before it lies within the located bracket,
    # locate_tolerance·n0 = 1e-4·6 turn, not a whole step (0.02·6 = 0.12 turn) before
    k = int(np.flatnonzero(t["event"] == "absorption")[0])
    assert t["event_kind"][k] == "continuous"
    assert 0 < t["n"][k - 1] - t["n"][k] <= 1e-4 * case.geometry.coils * (1 + 1e-6)

    # the snaps: a jump of M at injection, a much smaller one at absorption (τ0)
    jump_in, jump_out = s["injection"]["torque_jump"], s["absorption"]["torque_jump"]
    assert jump_in > 0.05 and abs(jump_out) < 0.2 * jump_in
    i = int(np.flatnonzero(t["event"] == "injection")[0])
    work = np.pi * (t["torque"][i] + t["torque"][i - 1]) * (t["n"][i] - t["n"][i - 1])
    released = t["energy"][i - 1] + work - t["energy"][i]
    assert released > 0.01  # N·mm; a snap releases energy, the follower records it
    # ... in rod.csv and the summary: from the critical state at the bracket's end
    # instead of the last stable one, which the located bracket (≤ 1e-4 n0) makes the
    # same to ~the work over it
    assert s["injection"]["energy_released"] == pytest.approx(released, rel=1e-3)
    assert s["injection"]["kind"] in ("fold", "bifurcation")
    assert t["event_kind"][i] == s["injection"]["kind"]
    # the state before: the critical one at the snap's n (a bifurcation) or the last
    # stable one (a fold)
    before = t["n"][i] if s["injection"]["kind"] == "bifurcation" else t["n"][i - 1]
    assert t["n_before"][i] == pytest.approx(before, abs=1e-12)

    # the plateau: near the biphasic model's torque (5 %: the short rod's clamp layers
    # move it by 2.4 %), and oscillating once per turn (the fit resolves the period
    # to ~1 % over the ~5 turns of the plateau; 5 % leaves room for the rod's finite length)
    biphasic = equilibrium(BiphasicRod.from_case(case), 0.0, z).torque
    assert s["plateau_torque_mean"] == pytest.approx(biphasic, rel=5e-2)
    assert s["oscillation"]["period"] == pytest.approx(1.0, rel=5e-2)
    assert s["oscillation"]["explained"] > 0.8

    # energy balance between the snaps: ΔE = ∫ 2πM dn at fixed z, trapezoidal, whose
    # O(step²) error is ~1e-4 of the work here (steps of 0.12 turn); 1e-3 covers it
    n, m, e = t["n"][rows], t["torque"][rows], t["energy"][rows]
    cuts = [0] + [k for k in range(rows.size) if t["event"][rows[k]]] + [rows.size]
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        seg = slice(a, b)
        w = np.sum(np.pi * (m[seg][1:] + m[seg][:-1]) * np.diff(n[seg]))
        assert e[seg][-1] - e[seg][0] == pytest.approx(w, rel=1e-3)
    # the summary's measure of the same, over the whole path (the stretch too)
    balance = s["energy_balance"]
    snaps = sum(1 for k, ev in zip(t["event_kind"], t["event"], strict=True)
                if ev and k != "continuous")
    assert balance["stretches"] == snaps + 1 and balance["relative"] <= 1e-3
    assert s["energy_balance_unwinding"]["relative"] <= balance["relative"]


def test_diagnose_names_the_frame_singularity_and_self_contact():
    """KirchhoffRod.diagnose (solver/model.py's optional hook): nothing on the natural
    helix; an edge turned straight down, at the frame's gauge singularity t = −e_z; a
    helix squashed flat, whose coils pass through each other."""
    rod = _short_helix()
    x = rod.natural_state()
    assert rod.diagnose(x) == ""
    down = x.copy()
    p = down[rod._pos]
    p[5] = p[4] - np.array([0.0, 0.0, np.linalg.norm(p[5] - p[4])])
    down[rod._pos] = p
    assert "edge 4 of" in rod.diagnose(down) and "t_z = -1.000000" in rod.diagnose(down)
    flat = x.copy()
    p = flat[rod._pos]
    p[:, 2] *= 0.01
    flat[rod._pos] = p
    assert "passes through itself" in rod.diagnose(flat)


def test_a_snap_into_the_frame_singularity_stops_with_its_reason(tmp_path):
    """The ci rod (3 coils, 12 elements per coil) unwound at z/L = 0.45: its injection
    snap's descent turns an edge near the turned clamp straight down, where the energy
    is inf just beyond (the frame's singularity), and stalls there. The follower stops
    with a message that says so, not only that the step fell below min_step (measured:
    at n = 1.5919, edge 77 of 217 at t_z = −0.999999, after 175 descent iterations;
    before the descent's stall test it spent 20 000 there)."""
    from kirchhoff.rod import write_rod_results
    from solver.path import PathError

    case = case_from_dict({
        "geometry": {"coils": 3.0},
        "rod": {"elements_per_coil": 72},
        "protocol": {"z_over_L": 0.45, "max_step": 0.04},
        "output": {"vtu_every": 1000},
    })
    with pytest.raises(PathError, match="found no stable state") as stop:
        write_rod_results(case, tmp_path)
    assert "stalled" in str(stop.value) and "points straight down" in str(stop.value)
    assert (tmp_path / "rod.csv").exists()  # the states reached are kept


def test_a_constrained_minimum_on_the_rod_uses_the_bordered_banded_solve():
    """The constrained minima of a snap's relaxation solve the rod's banded tangent
    bordered by the constraint's direction: the direct solver does it on the banded
    factor ('bordered-banded'; PARDISO took 3–40 ms a factorisation and solve of the
    paper's rod against 1–5 ms, SuperLU ~250 ms), to the minimum SuperLU's factors find.
    Both converge to the constrained minimum at tolerance 1e-10 of the clamp forces, so
    they agree to 1e-8 mm."""
    from solver.constrained import constrained_minimum
    from solver.linear import DirectSolver
    from solver.newton import FreeBlocks, NewtonControls

    rod = _short_helix(epc=24, coils=3.0)
    z = 0.8 * rod.length
    x = _walk(rod, rod.natural_state(), (3.0, rod.geometry.z0), (3.0, z), 6)
    blocks = FreeBlocks(rod.n_dofs, rod.clamped)
    h_ff, _ = blocks.split(rod.hessian(x))
    _, modes = spla.eigsh(h_ff.tocsc(), k=1, sigma=0.0)
    direction = modes[:, 0]
    controls = NewtonControls(tolerance=1e-10)
    found = {}
    for method in ("auto", "superlu"):
        solver = DirectSolver(method)
        methods = []
        factorize = solver.factorize

        def recording(matrix, factorize=factorize, methods=methods):
            factor = factorize(matrix)
            methods.append(factor.method)
            return factor

        solver.factorize = recording
        found[method] = constrained_minimum(rod, x, x, direction, 0.5, controls, solver,
                                            blocks)
        assert found[method].converged and found[method].iterations >= 2
        found[method, "methods"] = set(methods)
    assert found["auto", "methods"] == {"bordered-banded"}
    assert found["superlu", "methods"] == {"superlu"}
    assert np.abs(found["auto"].x - found["superlu"].x).max() < 1e-8


def test_chirality_answer_follows_the_state_changed_in_place():
    """chirality(x) keeps its last answer (the follower asks it of each state up to three
    times): a state mirrored in place, the same array object, must get the mirrored
    handedness, and asking again of the same values the same answer."""
    rod = _short_helix()
    x = np.array(rod.natural_state(), dtype=float)
    first = rod.chirality(x)
    assert first.alpha == pytest.approx(1.0)
    assert rod.chirality(x.copy()) is first  # the same values: the kept answer
    x[rod._pos[:, 1]] *= -1.0  # the helix mirrored in y: the other handedness
    mirrored = rod.chirality(x)
    assert mirrored.alpha == pytest.approx(0.0)
    assert rod.chirality(np.array(rod.natural_state(), dtype=float)).alpha == pytest.approx(1.0)

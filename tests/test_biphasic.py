"""The biphasic model (kirchhoff/biphasic.py) against what it must satisfy independently:
the natural state, thermodynamics (loads = derivatives of the least energy), the convex
envelope of the helix energy computed by brute force, the paper's own equations (3)–(5)
written out again here, its closed-form approximations (6), the mirror symmetry of the
two chiralities, and the continuity of the loads across the phase boundaries."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from casemodel.case import case_from_dict, default_case
from kirchhoff import biphasic as bp
from kirchhoff import helix_energy as he
from kirchhoff import tie_lines as tl


def _rod(coils=9.5, nu=0.5, radius=3.9, pitch=4.7) -> bp.BiphasicRod:
    return bp.BiphasicRod.from_case(case_from_dict({
        "geometry": {"radius": radius, "pitch": pitch, "thickness": 1.7, "coils": coils},
        "material": {"youngs_modulus": 5.0, "poisson_ratio": nu},
    }))


RIGHT = _rod(9.5)
LEFT = _rod(-9.5)
STEEP = _rod(4.0, nu=0.25, radius=3.0, pitch=12.0)  # z0/L = 0.54, Γ = 0.8: another rod
RODS = pytest.mark.parametrize("rod", [RIGHT, LEFT, STEEP], ids=["right", "left", "steep"])


def _boundaries(rod, z_over_L):
    pd = bp.phase_diagram(rod, [z_over_L])
    return pd["n_over_n0_upper"][0], pd["n_over_n0_lower"][0]


def _state_at(rod, w, z_over_L):
    return bp.equilibrium(rod, w * rod.n0, z_over_L * rod.length)


# ---------------------------------------------------------------- natural state


@RODS
def test_natural_state_is_unloaded_with_zero_energy(rod):
    st = bp.equilibrium(rod, rod.n0, rod.z0)
    # Exact zeros up to rounding of O(1) dimensionless quantities.
    assert abs(st.torque) < 1e-12 * rod.torque_scale
    assert abs(st.tension) < 1e-12 * rod.tension_scale
    assert abs(st.energy) < 1e-12 * rod.energy_scale
    assert st.state == "+" and st.alpha == 1.0
    assert st.kappa_plus == pytest.approx(rod.kappa0, rel=1e-12)
    assert st.tau_plus == pytest.approx(rod.tau0, rel=1e-12)
    # The natural state lies on the α → 1⁻ boundary (any unwinding at z0 injects, as the
    # paper says for the biphasic model).
    assert _boundaries(rod, rod.u0)[0] == pytest.approx(1.0, abs=1e-12)


# ---------------------------------------------------------------- thermodynamics


def _points(rod):
    """(w, z/L, expected state) well inside each of the three states, and one mixed state
    below the self-contact line (τ− < 0)."""
    out = []
    top = tl.family(rod.gamma, rod.u0).points[-1, tl.U_MINUS]  # where the (−) end stops
    for zl in (rod.u0 + 0.4 * (1 - rod.u0), min(0.82, top - 0.03)):  # above z0
        up, lo = _boundaries(rod, zl)
        out += [(0.5 * (up + 1), zl, "+"), (0.5 * (up + lo), zl, "mixed"),
                (0.5 * (lo - 1), zl, "-")]
    (w0, z0), (w1, z1) = bp.contact_line(rod)
    out.append((0.5 * (w0 + w1), 0.5 * (z0 + z1) - 0.3 * z1, "mixed"))  # below τ− = 0
    return out


@RODS
def test_loads_are_the_derivatives_of_the_least_energy(rod):
    """M = (1/2π) ∂E/∂n and T = ∂E/∂z by central differences, relative 1e-5.

    Steps of 1e-4 of n0 and of L: the truncation error is ~1e-8 relative and the rounding
    ~1e-11 (the states are converged to machine precision), so 1e-5 is loose for a
    correct model yet tight for any error of the equilibrium: a non-stationary α or a
    wrong sign gives an O(1) mismatch.
    """
    hn, hz = 1e-4 * abs(rod.n0), 1e-4 * rod.length
    for w, zl, label in _points(rod):
        n, z = w * rod.n0, zl * rod.length
        st = bp.equilibrium(rod, n, z)
        assert st.state == label
        dn = (bp.equilibrium(rod, n + hn, z).energy - bp.equilibrium(rod, n - hn, z).energy)
        dz = (bp.equilibrium(rod, n, z + hz).energy - bp.equilibrium(rod, n, z - hz).energy)
        assert dn / (2 * hn) / (2 * math.pi) == pytest.approx(st.torque, rel=1e-5), (w, zl)
        assert dz / (2 * hz) == pytest.approx(st.tension, rel=1e-5), (w, zl)
    w, zl, _ = _points(rod)[-1]
    assert bp.equilibrium(rod, w * rod.n0, zl * rod.length).tau_minus < 0  # below τ− = 0


# ---------------------------------------------------------------- least energy


def test_mixed_state_is_below_both_pure_states_wherever_it_exists():
    for zl in np.linspace(0.05, 0.98, 12):
        up, lo = _boundaries(RIGHT, zl)
        for w in np.linspace(lo, up, 17)[1:-1]:
            st = _state_at(RIGHT, w, zl)
            assert st.state == "mixed" and 0 < st.alpha < 1
            assert st.energy == st.energy_mixed
            for pure in (st.energy_plus, st.energy_minus):
                if not math.isnan(pure):
                    # Strictly below: the gap is O(E) away from the boundaries.
                    assert st.energy < pure - 1e-9 * RIGHT.energy_scale, (w, zl)


def test_least_energy_equals_the_brute_force_convex_envelope():
    """The physical state is the lower convex envelope of the helix energy over all
    uniform helices (a mixture of any helices, not only one (+) and one (−)): computed
    here by a convex hull of sampled energies, independent of the tie-line machinery.

    Grid spacing 0.004 in ω/k0 and u: the sampled envelope lies above the true one by at
    most ~h² max|f''| / 8 ≈ 1e-5 (dimensionless, f'' = O(1) for |u| ≤ 0.995); energies
    are ~0.1, so agreement to 5e-5 tests the state selection, not the sampling.
    """
    g, u0 = RIGHT.gamma, RIGHT.u0
    w, u = np.meshgrid(np.linspace(-1.4, 1.4, 701), np.linspace(-0.6, 0.995, 400))
    f = np.where(w >= 0, he.energy(w, u, 1.0, g, u0), he.energy(w, u, -1.0, g, u0))
    hull = ConvexHull(np.column_stack([w.ravel(), u.ravel(), f.ravel()]))
    eq = hull.equations[hull.equations[:, 2] < -1e-12]  # facets seen from below

    def envelope(wq, uq):
        return np.max(-(eq[:, 0] * wq + eq[:, 1] * uq + eq[:, 3]) / eq[:, 2])

    labels = set()
    for zl in (0.3, 0.6, 0.82, 0.93):
        for wq in np.linspace(-1.0, 1.0, 9):
            st = _state_at(RIGHT, wq, zl)
            labels.add(st.state)
            assert st.energy / RIGHT.energy_scale == pytest.approx(envelope(wq, zl), abs=5e-5)
    assert labels == {"+", "-", "mixed"}


def test_every_traced_tie_line_supports_the_energy():
    """Each tie line's plane lies below f± everywhere (checked on a grid): the mixed
    states are global minima among all mixtures, and the family has no spurious pieces."""
    fam = tl.family(RIGHT.gamma, RIGHT.u0)
    g, u0 = RIGHT.gamma, RIGHT.u0
    w, u = np.meshgrid(np.linspace(-2.0, 2.0, 401), np.linspace(-0.999, 0.999, 301))
    f = np.where(w >= 0, he.energy(w, u, 1.0, g, u0), he.energy(w, u, -1.0, g, u0))
    for x, (m, t) in zip(fam.points[::25], fam.loads[::25], strict=True):
        plane = he.energy(x[0], x[1], 1.0, g, u0) + m * (w - x[0]) + t * (u - x[1])
        assert np.min(f - plane) > -1e-12
        # 1e-10, not 1e-12: at the family's ends (|u| = 1 − 1e-6) f_uu ∝ 1/s³ ~ 1e9
        # amplifies the rounding of the converged Newton iterate.
        assert tl.check_tie(x, g, u0) < 1e-10


# ---------------------------------------------------------------- the paper's equations


def _paper_residuals(rod, st):
    """Eqs. (3a), (3b), (4a), (4b), (4c), (5) of the paper, written from the paper."""
    B, G, k0_, t0, L = rod.bending, rod.gamma, rod.kappa0, rod.tau0, rod.length
    a = st.alpha
    kp, tp, km, tm = st.kappa_plus, st.tau_plus, st.kappa_minus, st.tau_minus
    T, M = st.tension, rod.chirality * st.torque  # the paper's frame is right-handed
    n, z = rod.chirality * st.n, st.z
    res = []
    hp = math.hypot(kp, tp) if a > 0 else 0.0
    hm = math.hypot(km, tm) if a < 1 else 0.0
    zeta = (a * L * tp / hp if a > 0 else 0) + ((1 - a) * L * tm / hm if a < 1 else 0)
    mu = (a * L / (2 * math.pi) * hp) - ((1 - a) * L / (2 * math.pi) * hm)
    res += [(zeta - z) / L, (mu - n) / abs(rod.n0)]
    if a > 0:
        gp = k0_ / kp - 1 + G * (1 - t0 / tp)
        res += [(T / B - gp * tp * hp) / rod.k0**2,
                (M / B - (kp * (kp - k0_) + G * tp * (tp - t0)) / hp) / rod.k0]
    if a < 1:
        gm = k0_ / km - 1 + G * (1 + t0 / tm)
        res += [(T / B - gm * tm * hm) / rod.k0**2,
                (M / B + (km * (km - k0_) + G * tm * (tm + t0)) / hm) / rod.k0]
    if 0 < a < 1:
        res.append((kp**2 + (G + 2 * gp) * tp**2 - km**2 - (G + 2 * gm) * tm**2) / rod.k0**2)
    return np.array(res)


@RODS
def test_states_solve_the_papers_seven_equations(rod):
    """The reformulation (tie lines in the (ω, u) plane) reproduces eqs. (3)–(5) as the
    paper writes them, to rounding (dimensionless residuals, 1e-10)."""
    for w, zl, label in _points(rod)[:-1]:  # τ− ≠ 0 there: γ− is finite
        st = _state_at(rod, w, zl)
        assert st.state == label
        assert np.max(np.abs(_paper_residuals(rod, st))) < 1e-10, (w, zl)


# ---------------------------------------------------------------- the paper's formulas


def test_plateau_torque_matches_eq6_for_the_papers_rod():
    """Eq. (6) at n = 0, z/L ≥ 0.8, ν = 0.5: within 1% as the paper states. Measured: the
    largest deviation on [0.8, 0.99] is 0.23% (at z/L = 0.8); it grows below (0.93% at
    0.6, 4.0% at 0.2), so 1% is the paper's claim, not a loosened figure."""
    rod = bp.paper_rod()
    for zl in np.linspace(0.8, 0.99, 12):
        m = bp.equilibrium(rod, 0.0, zl * rod.length).torque
        assert m == pytest.approx(bp.plateau_torque_eq6(rod, zl * rod.length), rel=0.01)
    m = bp.equilibrium(rod, 0.0, 0.8 * rod.length).torque
    assert abs(m / bp.plateau_torque_eq6(rod, 0.8 * rod.length) - 1) == pytest.approx(
        2.34e-3, rel=0.01)


def test_eq6_is_exact_when_twisting_and_bending_stiffness_are_equal():
    """With Γ = 1 (ν = 0) the energy is a squared distance in the (κ, τ) plane and the
    plateau at n = 0 is eq. (6) exactly: an analytic check of the mixed-state solver."""
    rod = _rod(9.5, nu=0.0)
    for zl in (0.3, 0.6, 0.9):
        m = bp.equilibrium(rod, 0.0, zl * rod.length).torque
        assert m == pytest.approx(bp.plateau_torque_eq6(rod, zl * rod.length), rel=1e-12)


def test_plateau_slope_delta_m_against_its_approximate_formula():
    """ΔM = M(α=1⁻) − M(α=0⁺) against 2.5 B Γ (1 − z/L) z0² / (R0 L²).

    Within 15% at the paper's heights z/L = 0.82, 0.88, 0.93 (−7.5%, −1.1%, +14.6%) and
    on [0.5, 0.93] (from −9.3% to +14.6%). The formula is only approximate: the error
    reaches 15% at z/L = 0.9308 and grows quickly above (+29% at 0.95, +58% at 0.97),
    which the last assertion records rather than hiding it behind a wider tolerance.
    """
    rod = bp.paper_rod()

    def rel_error(zl):
        pd = bp.phase_diagram(rod, [zl])
        dm = pd["torque_upper"][0] - pd["torque_lower"][0]
        return dm / bp.delta_torque_formula(rod, zl * rod.length) - 1

    for zl in np.linspace(0.5, 0.93, 10):
        assert abs(rel_error(zl)) < 0.15, zl
    assert rel_error(0.82) == pytest.approx(-0.0748, abs=1e-3)
    assert rel_error(0.97) == pytest.approx(0.577, abs=0.01)


def test_transition_torque_tends_to_the_writhing_limit():
    """As z → L the torque at injection tends to −B Γ z0 sqrt(1 − (z0/L)²) / (R0 L) (the
    paper's writhing-transition torque); at z/L = 0.999 within 0.5% (measured 0.29%, the
    approach is ∝ (1 − z/L)^(1/2))."""
    rod = bp.paper_rod()
    limit = -rod.twisting * rod.z0 * math.sqrt(1 - rod.u0**2) / (rod.radius * rod.length)
    pd = bp.phase_diagram(rod, [0.999])
    assert pd["torque_upper"][0] == pytest.approx(limit, rel=5e-3)


# ---------------------------------------------------------------- boundaries


@pytest.mark.parametrize("zl", [0.3, 0.82, 0.93])
def test_loads_are_continuous_across_the_phase_boundaries(zl):
    up, lo = _boundaries(RIGHT, zl)
    eps = 1e-7
    for wb, outside, inside in ((up, "+", "mixed"), (lo, "-", "mixed")):
        sign = 1.0 if outside == "+" else -1.0
        a = _state_at(RIGHT, wb + sign * eps, zl)
        b = _state_at(RIGHT, wb - sign * eps, zl)
        assert (a.state, b.state) == (outside, inside)
        # |dM/dn| 2ε n0 is ~1e-7 of M: a jump would be O(ΔM) ≈ 10% of M.
        assert b.torque == pytest.approx(a.torque, rel=1e-5)
        assert b.tension == pytest.approx(a.tension, rel=1e-5)
        # E changes by 2π M Δn over the 2ε-wide step, and by nothing more.
        assert abs(b.energy - a.energy) <= 1.01 * 2 * math.pi * abs(a.torque * 2 * eps
                                                                    * RIGHT.n0)
        # ...but the slope is discontinuous: the mixed state is the softer spring.
        h = 1e-3
        slope_out = (_state_at(RIGHT, wb + sign * 2 * h, zl).torque - a.torque) / (2 * h - eps)
        slope_in = (b.torque - _state_at(RIGHT, wb - sign * 2 * h, zl).torque) / (2 * h - eps)
        assert abs(slope_out) > 3 * abs(slope_in)


def test_profile_inserts_the_bracketed_boundaries():
    case = default_case()
    rod = bp.BiphasicRod.from_case(case)
    wp = [(n, zl * rod.length) for n, zl in case.protocol.waypoints(case.geometry)]
    pr = bp.profile(rod, wp, step=0.02)
    up, lo = _boundaries(rod, case.protocol.z_over_L)
    inj = np.flatnonzero(pr["event"] == "injection")
    ab = np.flatnonzero(pr["event"] == "absorption")
    assert len(inj) == 1 and len(ab) == 1 and inj[0] < ab[0]
    assert pr["n_over_n0"][inj[0]] == pytest.approx(up, abs=1e-12)
    assert pr["n_over_n0"][ab[0]] == pytest.approx(lo, abs=1e-12)
    assert pr["alpha"][inj[0]] == 1.0 and pr["alpha"][ab[0]] == 0.0
    # + along the stretch and down to injection, mixed in between, − after absorption.
    assert set(pr["state"][: inj[0] + 1]) == {"+"}
    assert set(pr["state"][inj[0] + 1: ab[0]]) == {"mixed"}
    assert set(pr["state"][ab[0]:]) == {"-"}
    # In the mixed state unwinding converts (+) into (−) monotonically.
    assert np.all(np.diff(pr["alpha"][inj[0]: ab[0] + 1]) < 0)
    assert pr["stage"][0] == 0 and pr["stage"][-1] == 1


def test_contact_line_is_where_tau_minus_changes_sign():
    (w0, z0), (w1, z1) = bp.contact_line(RIGHT)
    assert z0 == 0.0 and 0.0 < z1 < 1.0
    assert w1 == pytest.approx(_boundaries(RIGHT, z1)[0], abs=1e-10)  # ends on α = 1
    mid_w, mid_z = 0.5 * (w0 + w1), 0.5 * (z0 + z1)
    on = _state_at(RIGHT, mid_w, mid_z)
    assert abs(on.tau_minus) < 1e-9 * RIGHT.k0
    assert _state_at(RIGHT, mid_w, mid_z + 0.01).tau_minus > 0
    assert _state_at(RIGHT, mid_w, mid_z - 0.01).tau_minus < 0
    pd = bp.phase_diagram(RIGHT, [0.1, 0.2, 0.5])
    assert np.isnan(pd["n_over_n0_contact"][2])
    for zl, wc in zip(pd["z_over_L"][:2], pd["n_over_n0_contact"][:2], strict=True):
        assert abs(_state_at(RIGHT, wc, zl).tau_minus) < 1e-9 * RIGHT.k0


# ---------------------------------------------------------------- chirality


def test_left_handed_rod_mirrors_the_right_handed_one():
    """M(n; −n0) = −M(−n; n0); T, α, E, the state and the helices unchanged."""
    for w, zl, _ in _points(RIGHT):
        r = bp.equilibrium(RIGHT, w * RIGHT.n0, zl * RIGHT.length)
        left = bp.equilibrium(LEFT, -w * RIGHT.n0, zl * LEFT.length)
        assert left.torque == pytest.approx(-r.torque, rel=1e-12)
        for key in ("tension", "energy", "alpha", "kappa_plus", "tau_minus"):
            a, b = getattr(left, key), getattr(r, key)
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12)
        assert left.state == r.state
    zl = np.linspace(0.05, 0.95, 7)
    pl, pr = bp.phase_diagram(LEFT, zl), bp.phase_diagram(RIGHT, zl)
    np.testing.assert_allclose(pl["n_over_n0_upper"], pr["n_over_n0_upper"], rtol=1e-12)
    np.testing.assert_allclose(pl["torque_upper"], -pr["torque_upper"], rtol=1e-12)
    # On the plateau the torque opposes the natural chirality (docs/outputs.md).
    assert bp.equilibrium(RIGHT, 0, 0.82 * RIGHT.length).torque < 0
    assert bp.equilibrium(LEFT, 0, 0.82 * LEFT.length).torque > 0


# ---------------------------------------------------------------- solver pieces, range


def test_brent_fallback_agrees_with_newton():
    fam = tl.family(RIGHT.gamma, RIGHT.u0)
    q = (0.2, 0.7)
    (x, a), = tl.tie_through(fam, q)
    i = np.searchsorted(fam.points[:, tl.U_PLUS], x[tl.U_PLUS]) - 1
    xb, ab = tl._brent_through(fam, q, fam.points[i, 1], fam.points[i + 1, 1])
    np.testing.assert_allclose(xb, x, atol=1e-12)
    assert ab == pytest.approx(a, abs=1e-12)


def test_states_out_of_the_models_range_are_refused():
    with pytest.raises(bp.BiphasicRangeError):
        bp.equilibrium(RIGHT, 0.0, 1.0 * RIGHT.length)
    soft = _rod(9.5, nu=0.0)  # its two-helix family ends at z/L = 0.927 on the (−) side
    top = tl.family(soft.gamma, soft.u0).points[-1, tl.U_MINUS]
    assert 0.92 < top < 0.935
    with pytest.raises(bp.BiphasicRangeError):
        _state_at(soft, -0.3, 0.97)
    assert _state_at(soft, 0.9, 0.97).state == "+"
    with pytest.raises(ValueError):
        bp.BiphasicRod.from_case(case_from_dict({"geometry": {"radius": 0.0}}))


# ---------------------------------------------------------------- files and figures


def test_results_files_and_plots(tmp_path):
    from postprocess.biphasic_plots import plot_biphasic
    from postprocess.tables import read_table

    case = default_case()
    paths = bp.write_biphasic_results(case, tmp_path / "results", step=0.02)
    assert [p.name for p in paths] == ["biphasic.csv", "phase_diagram.csv",
                                       "biphasic_paper_profiles.csv"]
    t = read_table(paths[0])
    for col in ("n", "z", "torque", "tension", "energy", "alpha", "state"):
        assert col in t
    assert set(t["state"]) == {"+", "-", "mixed"}
    pd = read_table(paths[1])
    assert list(pd)[:4] == ["z_over_L", "n_over_n0_upper", "n_over_n0_lower",
                            "n_over_n0_contact"]
    # the 100 heights of the grid and the protocol's own (n0, z0/L) -> (n0, 0.82) -> (-n0, 0.82)
    grid = bp.default_z_over_L_grid(bp.BiphasicRod.from_case(case))
    assert len(grid) == 100 and 0.82 not in grid
    assert len(pd["z_over_L"]) == 102 and 0.82 in pd["z_over_L"]
    paper = read_table(paths[2])
    assert sorted(set(np.round(paper["z_over_L"], 12))) == [0.82, 0.88, 0.93]
    pngs = plot_biphasic(case, tmp_path / "results", tmp_path / "plots")
    assert [p.name for p in pngs] == ["phase_diagram.png", "biphasic_profiles.png"]
    assert all(p.stat().st_size > 20_000 for p in pngs)

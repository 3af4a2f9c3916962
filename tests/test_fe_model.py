"""The 3D hyperelastic FE rod (solver.hyperelastic.FERod) against independent checks:
finite differences, objectivity, exact finite-strain solutions of the straight
cylinder (Rivlin's torsion, uniaxial extension), equilibrium of the two mandrels.

Meshes are coarse on purpose (the whole file runs in well under a minute). The
incremental Newton here is test-local and minimal: it is not the production path
follower (solver/path.py) and must not become one.
"""

import copy
import math

import numpy as np
import pytest
import scipy.optimize as so

from casemodel.case import Geometry, Material, MeshSpec
from mesh.helix import build_rod_mesh
from solver import assembly as asm
from solver import material as mat
from solver.hyperelastic import FERod
from solver.linear import factorize
from solver.model import ClampedModel
from solver.tractions import clamp_traction_loads

MATERIAL = Material()  # E = 5 MPa, ν = 0.5, K = 2000 μ
MU = MATERIAL.shear_modulus
A_RADIUS = 0.5  # cylinder radius a, mm


def _cylinder(length=0.5, order=2, core=2, ring=1, layers=2):
    """Straight cylinder of radius a along z (radius = 0 in the case model)."""
    geometry = Geometry(radius=0.0, pitch=length, thickness=2 * A_RADIUS, coils=1.0)
    spec = MeshSpec(order=order, core_divisions=core, ring_divisions=ring,
                    elements_per_coil=layers)
    return FERod(build_rod_mesh(geometry, spec), geometry, MATERIAL)


@pytest.fixture(scope="module")
def cylinder():
    return _cylinder()


@pytest.fixture(scope="module")
def helix():
    """One coil of a small helix, hex27, at a coarse resolution (5 elements per section,
    6 per coil: 975 dofs)."""
    geometry = Geometry(radius=2.0, pitch=3.0, thickness=1.0, coils=1.0)
    spec = MeshSpec(core_divisions=1, ring_divisions=1, elements_per_coil=6)
    return FERod(build_rod_mesh(geometry, spec), geometry, MATERIAL)


def _newton(model, x, fixed, tol=1e-8, max_iterations=30, history=None):
    """Test-local Newton on the dofs not in ``fixed``, with a backtracking line search.
    Convergence: |g_free|_inf ≤ tol · |g_fixed|_inf (relative to the reactions: the
    round-off floor of the residual is ~1e-13 N on these meshes at K = 2000 μ, against
    reactions ≥ 1e-4 N; on the paper's rod it is larger, docs/design-notes.md). ``history``, a
    list, receives that ratio at every iterate (the last one converged).

    The line search backtracks on the energy (Armijo) while the step's predicted decrease
    −r·dx is above the energy's round-off, and otherwise on the residual (‖r‖₂² must fall
    by the same Armijo factor). The energy sums terms of size μ over the volume V, so it
    is known to a fraction of eps·μ·V, not to eps·Π: on the helix below (μV = 17 N·mm,
    Π = 1e-4 N·mm) the SkylakeX and Haswell kernels give energies 1.2e-16 N·mm apart at
    one state, and a change of x by one ulp moves it by up to 2e-16; 100·eps·μ·V
    (3.7e-13) is > 1000 times that. Near convergence the predicted decrease is far below
    it (4e-19 N·mm at |r| = 1e-7·|g_c|), where comparing energies is a coin toss that the
    BLAS kernel decides: it cut a converging step to 2⁻¹⁰ under the Haswell and
    Sandybridge kernels and not under SkylakeX (issue 31)."""
    free = np.setdiff1d(np.arange(model.n_dofs), fixed)
    resolution = 100 * np.finfo(float).eps * model.law.shear_modulus * model.assembly.volume
    e, g, H = model.energy_gradient_hessian(x)
    for iteration in range(max_iterations + 1):
        r = g[free]
        ratio = np.abs(r).max() / np.abs(g[fixed]).max()
        if history is not None:
            history.append(ratio)
        if ratio <= tol:
            return x
        if iteration == max_iterations:
            break
        dx = factorize(H[free][:, free], "superlu").solve(-r)
        slope = r @ dx
        on_energy = -slope > resolution
        t = 1.0
        while True:
            trial = x.copy()
            trial[free] += t * dx
            if on_energy:
                accepted = model.energy(trial) <= e + 1e-4 * t * slope
            else:
                rt = model.gradient(trial)[free]
                accepted = rt @ rt <= (1 - 2e-4 * t) * (r @ r)
            if accepted or t < 1e-3:
                break
            t *= 0.5
        x = trial
        e, g, H = model.energy_gradient_hessian(x)
    raise AssertionError(f"test Newton did not converge in {max_iterations} iterations: "
                         f"|r| = {np.abs(g[free]).max():.3g} N, {ratio:.3g} of the reactions")


def _rotate_sections(model, x, dphi):
    """Turn every section of the straight rod by dphi·Z/L about the axis: the exact
    (isochoric) torsion kinematics, used as the predictor of the next twist."""
    X = model.reference
    pos = model.positions(x)
    ang = dphi * X[:, 2] / model.geometry.length
    c, s = np.cos(ang), np.sin(ang)
    turned = np.column_stack([c * pos[:, 0] - s * pos[:, 1], s * pos[:, 0] + c * pos[:, 1],
                              pos[:, 2]])
    return (turned - X).ravel()


# ------------------------------------------------------------------ consistency


def test_is_a_clamped_model(cylinder):
    assert isinstance(cylinder, ClampedModel)
    assert cylinder.n_dofs == 3 * cylinder.rod_mesh.n_nodes
    nodes = np.concatenate([cylinder.rod_mesh.groups["bottom"], cylinder.rod_mesh.groups["top"]])
    assert np.array_equal(np.sort(cylinder.clamped), np.sort(
        (3 * nodes[:, None] + np.arange(3)).ravel()))
    # the mesh integrates the right volume (the O-grid's quadratic arcs: 8e-4 short)
    assert cylinder.assembly.volume == pytest.approx(math.pi * A_RADIUS**2 * 0.5, rel=2e-3)


@pytest.mark.parametrize("order", [1, 2])
def test_gradient_and_hessian_match_finite_differences(order, helix):
    spec = MeshSpec(order=order, core_divisions=1, elements_per_coil=6)
    rod = FERod(build_rod_mesh(helix.geometry, spec), helix.geometry, MATERIAL,
                tangent="exact")
    rng = np.random.default_rng(order)
    # a moderate random state (|u| ~ 0.01 mm against elements ~0.3 mm) keeps J > 0
    u = 0.01 * rng.standard_normal(rod.n_dofs)
    e, g, H = rod.energy_gradient_hessian(u)
    assert np.isfinite(e) and e > 0
    d = rng.standard_normal(rod.n_dofs)
    h = 1e-6
    # central differences: truncation O(h²) ~ 1e-12, round-off ~ 1e-16·E/h; 1e-6 relative
    # is far below any real inconsistency (a wrong term is O(1) relative)
    fd_e = (rod.energy(u + h * d) - rod.energy(u - h * d)) / (2 * h)
    assert fd_e == pytest.approx(g @ d, rel=1e-6)
    fd_g = (rod.gradient(u + h * d) - rod.gradient(u - h * d)) / (2 * h)
    assert np.linalg.norm(fd_g - H @ d) <= 1e-6 * np.linalg.norm(H @ d)
    assert abs(H - H.T).max() <= 1e-12 * abs(H).max()
    # one pass gives the same as the separate calls (and the cache is keyed on x)
    assert rod.energy(u) == e and np.array_equal(rod.gradient(u), g)


def test_softer_stages_share_the_rod_and_change_only_the_bulk_term(helix):
    """FERod.with_bulk_modulus and the snap's volumetric_continuation: Π is linear in K
    (Π = Π_iso + K·V with V the projected volume term), so at any state the energy of
    the rod with K' is Π_0 + (K'/K)(Π_K − Π_0), to round-off (1e-12 relative: the same
    element sums in another order of operations); the stages are K/μ = 20 and 200 below
    the case's 2000 from softest_bulk_ratio = 20 (200 alone by default, none from 1000);
    a stage's evaluations leave the rod's own cached ones alone."""
    rng = np.random.default_rng(3)
    u = 0.01 * rng.standard_normal(helix.n_dofs)
    e = helix.energy(u)
    g = helix.gradient(u).copy()
    k = helix.law.bulk_modulus
    iso = helix.with_bulk_modulus(0.0)
    def ratios_from(softest):
        rod = copy.copy(helix)
        rod.softest_bulk_ratio = softest
        return [st.law.bulk_modulus / st.law.shear_modulus
                for st in rod.volumetric_continuation()]

    assert [st.law.bulk_modulus / st.law.shear_modulus
            for st in helix.volumetric_continuation()] == pytest.approx([200.0])
    assert ratios_from(20.0) == pytest.approx([20.0, 200.0])
    assert ratios_from(1000.0) == []
    rod20 = copy.copy(helix)
    rod20.softest_bulk_ratio = 20.0
    stages = rod20.volumetric_continuation()
    assert helix.law.bulk_modulus / helix.law.shear_modulus == pytest.approx(2000.0)
    e0 = iso.energy(u)
    assert 0 < e0 < e
    for st in stages:
        expected = e0 + st.law.bulk_modulus / k * (e - e0)
        assert st.energy(u) == pytest.approx(expected, rel=1e-12)
        assert st.n_dofs == helix.n_dofs and st.assembly is helix.assembly
    assert helix.energy(u) == e and np.array_equal(helix.gradient(u), g)


def test_structured_stiffness_equals_the_generic_tangent_contraction(helix):
    """The element stiffness contracted from the structure of the neo-Hookean tangent
    equals the generic Σ G·(∂P/∂F)·G built from solver.material's fourth-order tangent
    (itself checked against finite differences in test_material.py)."""
    a = helix.assembly
    sl = slice(0, 3)
    rng = np.random.default_rng(7)
    ue = 0.02 * rng.standard_normal((3, a.n_local_nodes, 3))
    r = asm.mixed_neo_hookean(helix.law, a.grad[sl], a.dV[sl], helix.modes,
                              helix.mass_inv[sl], ue, want_stiffness=True)
    H = asm.deformation_gradient(a.grad[sl], ue)
    F = H + np.eye(3)
    J = 1 + mat.det_minus_one(H)
    Finv = np.linalg.inv(F)
    gp = np.einsum("qp,eq->ep", helix.modes, (J - 1) * a.dV[sl])
    pe = helix.law.bulk_modulus * np.einsum("epr,er->ep", helix.mass_inv[sl], gp)
    ph = pe @ helix.modes.T
    D = mat.isochoric_tangent(F, J, Finv, MU) + ph[..., None, None, None, None] * \
        mat.jacobian_hessian(J, Finv)
    K = asm.contract_tangent(a.grad[sl], D * a.dV[sl][..., None, None, None, None])
    b = np.einsum("qp,eq,eqJi,eqaJ->epai", helix.modes, J * a.dV[sl], Finv, a.grad[sl])
    b = b.reshape(3, helix.modes.shape[1], -1)
    K += helix.law.bulk_modulus * np.einsum("epm,epr,ern->emn", b, helix.mass_inv[sl], b)
    assert np.allclose(r.stiffness, K, rtol=0, atol=1e-10 * np.abs(K).max())


def test_stiffness_written_into_the_callers_array_is_the_one_returned(helix):
    """stiffness_out (FERod's slice of all elements' matrices) receives exactly the
    matrices the kernel returns without it, in place (the same arithmetic into another
    buffer, hence the same bits); a strided array is refused, since the kernel reshapes
    it in place and would otherwise fill a copy."""
    a = helix.assembly
    sl = slice(0, 5)
    ue = 0.02 * np.random.default_rng(3).standard_normal((5, a.n_local_nodes, 3))
    args = (helix.law, a.grad[sl], a.dV[sl], helix.modes, helix.mass_inv[sl], ue)
    alone = asm.mixed_neo_hookean(*args, want_stiffness=True).stiffness
    out = np.full((7, 3 * a.n_local_nodes, 3 * a.n_local_nodes), np.nan)
    r = asm.mixed_neo_hookean(*args, want_stiffness=True, stiffness_out=out[1:6])
    assert np.shares_memory(r.stiffness, out)
    assert np.array_equal(out[1:6], alone)
    assert np.isnan(out[0]).all() and np.isnan(out[6]).all()
    with pytest.raises(ValueError, match="C-contiguous"):
        asm.mixed_neo_hookean(*args, want_stiffness=True,
                              stiffness_out=np.empty((10,) + out.shape[1:])[::2])


def test_auto_tangent_drops_only_the_pressure_geometric_term_far_from_equilibrium(helix):
    """tangent='auto': the exact Hessian near equilibrium; far from it, the exact one
    minus Σ G·(p_h ∂²J/∂F²)·G (checked element by element against the generic
    contraction of solver.material.jacobian_hessian)."""
    exact = FERod(helix.rod_mesh, helix.geometry, MATERIAL, tangent="exact")
    x0 = helix.natural_state()
    assert (helix.hessian(x0) != exact.hessian(x0)).nnz == 0
    rng = np.random.default_rng(9)
    u = 0.01 * rng.standard_normal(helix.n_dofs)
    assert not helix.near_equilibrium(u, helix.gradient(u))
    a = helix.assembly
    sl = slice(0, 4)
    ue = a.gather(u)[sl]
    args = (helix.law, a.grad[sl], a.dV[sl], helix.modes, helix.mass_inv[sl], ue)
    k_full = asm.mixed_neo_hookean(*args, want_stiffness=True).stiffness
    k_mod = asm.mixed_neo_hookean(*args, want_stiffness=True,
                                  pressure_geometric=False).stiffness
    H = asm.deformation_gradient(a.grad[sl], ue)
    J = 1 + mat.det_minus_one(H)
    gp = np.einsum("qp,eq->ep", helix.modes, (J - 1) * a.dV[sl])
    ph = helix.law.bulk_modulus * np.einsum("epr,er->ep", helix.mass_inv[sl], gp) @ \
        helix.modes.T
    D = (ph * a.dV[sl])[..., None, None, None, None] * mat.jacobian_hessian(
        J, np.linalg.inv(H + np.eye(3)))
    k_geo = asm.contract_tangent(a.grad[sl], D)
    assert np.allclose(k_full - k_mod, k_geo, rtol=0, atol=1e-10 * np.abs(k_full).max())
    h_auto, h_exact = helix.hessian(u), exact.hessian(u)
    assert abs(h_auto - h_exact).max() > 1e-3 * abs(h_exact).max()


def _turn_predictor(model, turns):
    """The linearised response of the natural state to the top clamp turned back by
    ``turns``: the clamps at their new values, the free dofs from one tangent solve."""
    g = model.geometry
    free = np.setdiff1d(np.arange(model.n_dofs), model.clamped)
    cl = model.clamped
    x = model.natural_state()
    dc = model.clamp_values(g.coils - turns, g.z0)
    _, grad, H = model.energy_gradient_hessian(x)
    x[free] = factorize(H[free][:, free], "superlu").solve(-(grad[free] + H[free][:, cl] @ dc))
    x[cl] = dc
    return x


def test_newton_converges_from_the_linearised_predictor_of_a_clamp_rotation(helix):
    """1/64 turn from the natural state: the predictor's pressures are ~10⁴ times the
    equilibrium ones. tangent='auto' (the pressure's geometric stiffness left out far
    from equilibrium) converges from there in far fewer iterations than the exact
    tangent (measured 5 against 9; on a 3-coil rod at K = 5000 μ the exact one never
    converges), and quadratically at the end, where it is the exact tangent.

    No rounding can change these verdicts (issue 31). Each run crosses the tolerance
    1e-8 from ≥ 10 times above it to ≥ 20 times below it, at the round-off floor
    (residual/reactions of 1e-10 to 5e-10 in the iterations after convergence).
    Measured with the SkylakeX, Haswell and Sandybridge OpenBLAS kernels, 'auto':
    2.6, 2.5, 8.7e-3, 6.7e-2, 1.1e-7, (1.3 to 3.2)e-10; 'exact': ..., 5.9e-3, 5.7e-6,
    (1.4 to 2.8)e-10. Asserted: 'auto' within 6 iterations, at least 3 fewer than the
    exact tangent, and quadratic convergence on the step before the last (the last one
    ends at the floor): it squares the residual or better, 6.7e-2 → 1.1e-7 against
    (6.7e-2)² = 4.5e-3."""
    exact = FERod(helix.rod_mesh, helix.geometry, MATERIAL, tangent="exact")
    # at the natural state 'auto' is the exact tangent: one predictor for both
    x0 = _turn_predictor(helix, 1 / 64)
    auto_ratios, exact_ratios = [], []
    x = _newton(helix, x0, helix.clamped, max_iterations=12, history=auto_ratios)
    _newton(exact, x0, exact.clamped, max_iterations=30, history=exact_ratios)
    assert helix.near_equilibrium(x, helix.gradient(x))
    auto_iterations, exact_iterations = len(auto_ratios) - 1, len(exact_ratios) - 1
    assert auto_iterations <= 6
    assert auto_iterations <= exact_iterations - 3
    assert auto_ratios[-2] <= auto_ratios[-3] ** 2


def test_section_rotation_update_changes_the_iterates_not_the_equilibrium(helix):
    """FERod.retract (the solvers' update with exact section rotations) keeps the clamps
    where the step puts them, and Newton reaches the same equilibrium with it as with
    x + dx (1/64 turn from the linearised predictor; measured: 5 and 4 iterations,
    states equal to 1.2e-12 mm, 3.9e-10 mm before the centre line's chords were turned
    too; 1e-8 mm allows for the tolerance's residual 1e-8·|g_c| over a stiffness
    ≥ ~1e-2 N/mm, 20 times the larger difference measured). The retracted
    run ends next to the tolerance, at 7e-9 to 9e-9 of the reactions as the BLAS kernel
    rounds; were it above, newton_solve would take it for round-off (its round-off
    level is 8.8e-8 of the reactions here), so either way it converges."""
    from solver.newton import NewtonControls, newton_solve

    x = helix.natural_state()
    y = _turn_predictor(helix, 1 / 64)
    moved = helix.retract(x, y - x)
    assert np.array_equal(moved[helix.clamped], y[helix.clamped])
    # the second-order part: 8.6e-3 mm for a step of 0.245 mm (rotations ~0.1 rad)
    assert 1e-3 * np.abs(y - x).max() < np.abs(moved - y).max() < 0.1 * np.abs(y - x).max()
    runs = [newton_solve(helix, y, NewtonControls(retract=r, max_iterations=12))
            for r in (False, True)]
    assert all(r.converged for r in runs)
    assert np.abs(runs[0].x - runs[1].x).max() < 1e-8


def test_inverse_3x3():
    rng = np.random.default_rng(8)
    F = np.eye(3) + 0.5 * rng.uniform(-1, 1, size=(40, 3, 3))
    assert np.allclose(asm.inverse_3x3(F, np.linalg.det(F)), np.linalg.inv(F), atol=1e-12)


def test_rigid_motion_has_zero_energy_and_zero_residual(helix):
    """Objectivity: a finite rotation (1 rad about a skew axis) plus a translation."""
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + math.sin(1.0) * k + (1 - math.cos(1.0)) * k @ k
    X = helix.reference
    u = (X @ R.T + [0.3, -0.1, 2.0] - X).ravel()
    e, g, H = helix.energy_gradient_hessian(u)
    # round-off scale: μ·V·1e-13 for the energy; for the forces the pressure K(J − 1)
    # (K = 2000 μ) from a J − 1 of round-off times an element face, K·h²·1e-12
    assert abs(e) <= 1e-13 * MU * helix.assembly.volume
    h2 = (helix.assembly.volume / helix.assembly.n_elements) ** (2 / 3)
    assert np.abs(g).max() <= 1e-12 * helix.law.bulk_modulus * h2
    # and the tangent has the 6 rigid modes of the free body as zero modes: H·(δR X) = 0
    w = np.cross(np.array([0.0, 0.0, 1.0]), helix.positions(u)).ravel()
    assert np.abs(H @ w).max() <= 1e-9 * abs(H).max()


def test_inverted_element_gives_infinite_energy(cylinder):
    u = cylinder.natural_state()
    node = cylinder.rod_mesh.cells[0, 26]  # the interior node of an element
    u[3 * node:3 * node + 3] = [5.0, 0.0, 0.0]  # pushed through the element's faces
    assert cylinder.energy(u) == math.inf
    assert cylinder.energy(np.full(cylinder.n_dofs, np.nan)) == math.inf


def test_clamp_values_are_the_exact_rigid_motions(helix):
    g = helix.geometry
    assert np.array_equal(helix.clamp_values(g.coils, g.z0), np.zeros(helix.clamped.size))
    n, z = g.coils - 0.3, g.z0 + 0.7
    x = helix.natural_state()
    x[helix.clamped] = helix.clamp_values(n, z)
    top, bottom = helix.top_nodes, helix.bottom_nodes
    pos = helix.positions(x)
    assert np.array_equal(pos[bottom], helix.reference[bottom])
    phi = 2 * math.pi * (n - g.coils)
    R = np.array([[math.cos(phi), -math.sin(phi), 0], [math.sin(phi), math.cos(phi), 0],
                  [0, 0, 1]])
    assert np.allclose(pos[top], helix.reference[top] @ R.T + [0, 0, z - g.z0], atol=1e-14)
    # a finite rotation, not its linearisation: distances on the top face are kept
    d0 = np.linalg.norm(helix.reference[top][1:] - helix.reference[top][0], axis=1)
    assert np.allclose(np.linalg.norm(pos[top][1:] - pos[top][0], axis=1), d0, atol=1e-13)


# ------------------------------------------------------------------ exact solutions


def test_torsion_of_the_cylinder_matches_rivlin():
    """Clamped cylinder twisted at fixed length. Rivlin's solution for the incompressible
    neo-Hookean cylinder (sections turn rigidly, so the clamps are exactly satisfied):
    M = π μ ψ a⁴ / 2 and N = −π μ ψ² a⁴ / 4 (Poynting: compressive).

    Tolerance 1 %: measured errors on this mesh are ≤ 0.2 % in M (the O-grid section is
    8e-4 short in area, 1.6e-3 in polar moment) and ≤ 0.4 % in N; K = 2000 μ instead of
    ∞ contributes O(μ/K) = 5e-4."""
    rod = _cylinder()
    L = rod.geometry.length
    x = rod.natural_state()
    psi_prev = 0.0
    for psi_a in (0.25, 0.5, 1.0):
        psi = psi_a / A_RADIUS
        x = _rotate_sections(rod, x, (psi - psi_prev) * L)
        psi_prev = psi
        x = _newton(rod, x, rod.clamped)
        assert np.allclose(x[rod.clamped],
                           rod.clamp_values(rod.geometry.coils + psi * L / (2 * math.pi),
                                            rod.geometry.z0), atol=1e-14)
        loads = rod.loads(x, rod.gradient(x))
        M = math.pi * MU * psi * A_RADIUS**4 / 2
        N = -math.pi * MU * psi**2 * A_RADIUS**4 / 4
        assert loads.torque == pytest.approx(M, rel=0.01)
        assert loads.tension == pytest.approx(N, rel=0.01)
        # mandrels in equilibrium: the free dofs carry no force, so the reactions balance
        # to the Newton tolerance (1e-10 relative)
        assert abs(loads.torque + loads.torque_bottom) <= 1e-8 * abs(M)
        assert abs(loads.tension + loads.tension_bottom) <= 1e-8 * abs(N)
        # the loads from the stress (solver.tractions) are an independent measurement;
        # measured at ψa = 1 with this mesh: band −0.9 % / −1.0 % (reactions −0.18 % /
        # −0.07 %), pointwise face integral +1.8 % / +2.7 %
        tr = clamp_traction_loads(rod, x)
        assert tr["torque_traction"] == pytest.approx(M, rel=0.02)
        assert tr["tension_traction"] == pytest.approx(N, rel=0.02)
        assert tr["torque_traction_bottom"] == pytest.approx(-M, rel=0.02)
        assert tr["torque_face"] == pytest.approx(M, rel=0.04)
        assert tr["tension_face"] == pytest.approx(N, rel=0.04)


def _uniaxial_exact(lam, law):
    """Homogeneous uniaxial stretch of the compressible model W_iso + K/2 (J − 1)²:
    lateral stretch l from ∂W/∂l = 0, then the nominal stress P_zz = ∂W/∂λ, MPa."""
    mu, K = law.shear_modulus, law.bulk_modulus

    def dw(l, lam):
        J, i1 = l * l * lam, 2 * l * l + lam * lam
        dwdl = mu / 2 * (-2 / 3 * J ** (-5 / 3) * 2 * l * lam * i1 + J ** (-2 / 3) * 4 * l) \
            + K * (J - 1) * 2 * l * lam
        dwdlam = mu / 2 * (-2 / 3 * J ** (-5 / 3) * l * l * i1 + J ** (-2 / 3) * 2 * lam) \
            + K * (J - 1) * l * l
        return dwdl, dwdlam

    l = so.brentq(lambda l: dw(l, lam)[0], 0.5 / math.sqrt(lam), 2 / math.sqrt(lam), xtol=1e-15)
    return l, dw(l, lam)[1]


@pytest.mark.parametrize("order", [1, 2])
def test_uniaxial_extension_matches_the_exact_force(order):
    """Both end faces slide freely in their planes (only u_z is prescribed there, plus
    three dofs against rigid motion), so the exact solution is homogeneous and lies in
    the FE space: the FE force equals the exact one of the same compressible model to
    round-off, and the incompressible F = μ A (λ − λ⁻²) to O(μ/K) and the area error."""
    rod = _cylinder(length=1.0, order=order)
    X = rod.reference
    bottom, top = rod.bottom_nodes, rod.top_nodes
    centre = bottom[np.argmin(np.hypot(X[bottom, 0], X[bottom, 1]))]
    on_x = bottom[(np.abs(X[bottom, 1]) < 1e-12) & (X[bottom, 0] > 0.1)][0]
    fixed = np.concatenate([3 * bottom + 2, 3 * top + 2, [3 * centre, 3 * centre + 1],
                            [3 * on_x + 1]])
    area = rod.assembly.volume / rod.geometry.length  # the mesh's own section area
    for lam in (0.8, 1.3, 1.6):
        # predictor: the isochoric stretch (λ^{-1/2} laterally); Newton finds the rest
        x = np.column_stack([(lam**-0.5 - 1) * X[:, 0], (lam**-0.5 - 1) * X[:, 1],
                             (lam - 1) * X[:, 2]]).ravel()
        x = _newton(rod, x, fixed)
        tension = rod.gradient(x).reshape(-1, 3)[top, 2].sum()
        l, p_zz = _uniaxial_exact(lam, rod.law)
        assert tension == pytest.approx(area * p_zz, rel=1e-8)
        assert np.allclose(rod.positions(x)[:, :2], l * X[:, :2], atol=1e-9)
        # the incompressible formula on the mesh's area (a polygon for hex8, 10 % short):
        # the compressibility J − 1 ≈ σ/(3K) ≤ 3e-4 is the difference; 1e-3 bounds it
        exact = MU * area * (lam - lam**-2)
        assert tension == pytest.approx(exact, rel=1e-3)
        # the output fields of the homogeneous state: uniaxial σ_zz = P_zz λ / J = P_zz / l²
        f = rod.fields(x)
        sigma = p_zz / (l * l)
        assert np.allclose(f["cell"]["von_mises"], abs(sigma), rtol=1e-8)
        assert np.allclose(f["cell"]["pressure"], -sigma / 3, rtol=1e-7)
        assert np.allclose(f["cell"]["J"], l * l * lam, rtol=1e-12)
        assert np.allclose(f["point"]["von_mises"], abs(sigma), rtol=1e-8)


def test_helix_mandrels_balance_and_energy_balance(helix):
    """A stretched, unwound helix at equilibrium: top and bottom loads are opposite,
    and the work of the loads matches the energy change (dE = 2π M dn + T dz), checked
    by a central difference of the equilibrium energy in n and in z."""
    g = helix.geometry

    def equilibrium(n, z, x0):
        x = x0.copy()
        # small increments from x0: the test Newton from the previous equilibrium
        x[helix.clamped] = helix.clamp_values(n, z)
        return _newton(helix, x, helix.clamped)

    x = helix.natural_state()
    # to (n0 − 0.005, z0 + 0.05) in 2 steps: the linearised predictor of a finite clamp
    # rotation changes volumes to second order (K(J − 1) ~ 10 MPa at 1/100 turn), so the
    # steps are kept at 1/400 turn
    for k in range(1, 3):
        n, z = g.coils - 0.0025 * k, g.z0 + 0.025 * k
        x = _solve_step(helix, x, n, z)
    loads = helix.loads(x, helix.gradient(x))
    assert abs(loads.torque + loads.torque_bottom) <= 1e-7 * abs(loads.torque)
    assert abs(loads.tension + loads.tension_bottom) <= 1e-7 * abs(loads.tension)
    assert loads.tension > 0  # stretched: the top mandrel pulls
    dn, dz = 1e-4, 1e-4
    e_n = [helix.energy(equilibrium(n + s * dn, z, x)) for s in (1, -1)]
    e_z = [helix.energy(equilibrium(n, z + s * dz, x)) for s in (1, -1)]
    # O(h²) truncation of the central difference of a smooth E(n, z): 1e-5 relative
    assert (e_n[0] - e_n[1]) / (2 * dn) == pytest.approx(2 * math.pi * loads.torque, rel=1e-5)
    assert (e_z[0] - e_z[1]) / (2 * dz) == pytest.approx(loads.tension, rel=1e-5)


def _solve_step(model, x, n, z):
    """One increment: the linearised response to the clamp increment at the previous
    equilibrium as predictor (docs/design-notes.md), then the test Newton."""
    free = np.setdiff1d(np.arange(model.n_dofs), model.clamped)
    cl = model.clamped
    dc = model.clamp_values(n, z) - x[cl]
    _, g, H = model.energy_gradient_hessian(x)
    x = x.copy()
    x[free] += factorize(H[free][:, free], "superlu").solve(-(g[free] + H[free][:, cl] @ dc))
    x[cl] += dc
    return _newton(model, x, cl)


def test_threaded_element_kernels_give_the_serial_result_bit_for_bit(helix):
    """[solver] threads runs the compiled kernel on several threads (capped at numba's
    pool), one colour of elements at a time, so every entry gets its element terms in
    the same order: energy, forces and tangent must be identical, not merely close
    (the numpy reference's chunks on threads: the same, in chunk order, both rods
    sending the same chunks through the same BLAS kernel of this process)."""
    for kernel in ("numba", "numpy"):
        serial = FERod(helix.rod_mesh, helix.geometry, MATERIAL, chunk=5, kernel=kernel)
        threaded = FERod(helix.rod_mesh, helix.geometry, MATERIAL, chunk=5, threads=3,
                         kernel=kernel)
        assert serial.assembly.n_elements > 3 * 5  # several chunks per thread
        x = _turn_predictor(serial, 0.05)
        assert serial.energy(x) == threaded.energy(x) > 0
        assert np.array_equal(serial.gradient(x), threaded.gradient(x))
        hs, ht = serial.hessian(x), threaded.hessian(x)
        assert np.array_equal(hs.indptr, ht.indptr) and np.array_equal(hs.data, ht.data)

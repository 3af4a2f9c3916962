"""Newton and the energy descent (solver/newton.py) on analytic models.

The models (Chain, Column) live in tests/test_path.py, which documents them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from test_path import Chain, Column, column_exact

from solver.newton import (
    FreeBlocks,
    NewtonControls,
    bordered_matrix,
    minimize_energy,
    newton_solve,
    set_clamps,
)

TIGHT = NewtonControls(tolerance=1e-14, stagnation_ratio=0.0)


def _chain():
    return Chain(m=6, length=10.0, k=[1, 2, 1.5, 3, 1, 2], c=[0.5, 1, 0.7, 0.3, 1, 0.8])


def test_quadratic_convergence():
    """From the natural state to a stretch of 1.4 and half a turn: the residual falls
    with order ≈ 2 once in the basin (r_{k+1} ≈ C r_k²). Order estimated as
    log(r_{k+1}/r_k)/log(r_k/r_{k−1}) over the iterates above round-off (1e-12·‖g_c‖);
    measured 1.83 and 2.13 on the last two, asserted > 1.7."""
    m = _chain()
    res = newton_solve(m, set_clamps(m, m.natural_state(), 1.5, 14.0), TIGHT, "superlu")
    assert res.converged and res.backtracks == 0
    r = np.array(res.residuals)
    above = r[r > 1e-12 * res.reaction]
    order = np.log(above[2:] / above[1:-1]) / np.log(above[1:-1] / above[:-2])
    print(f"\nresiduals {np.array2string(r, precision=2)}\norders {np.round(order, 2)}")
    assert np.all(order[-2:] > 1.7)
    c = above[1:] / above[:-1] ** 2  # bounded constant of r_{k+1} ≤ C r_k² at the end
    assert c[-1] < 1.0 and c[-2] < 1.0


def test_tolerance_is_relative_to_the_reactions():
    """Energies in other units (×1e6) converge in the same iterations to the same state:
    the test ‖g_f‖ ≤ tol·‖g_c‖ has no absolute force in it. The ×1e6 rounds otherwise,
    but the counts cannot part: the last two residuals are 37 times above and 2e4 times
    below the tolerance (3.7e-9 and 4e-15 of ‖g_c‖ against 1e-10, measured under the
    SkylakeX, Haswell and Sandybridge kernels alike)."""

    class Scaled(Chain):
        def energy(self, x):
            return 1e6 * super().energy(x)

        def gradient(self, x):
            return 1e6 * super().gradient(x)

        def hessian(self, x):
            return 1e6 * super().hessian(x)

    kw = dict(m=6, length=10.0, k=[1, 2, 1.5, 3, 1, 2], c=[0.5, 1, 0.7, 0.3, 1, 0.8])
    a, b = Chain(**kw), Scaled(**kw)
    x0 = set_clamps(a, a.natural_state(), 1.3, 12.0)
    ra = newton_solve(a, x0, NewtonControls(tolerance=1e-10), "superlu")
    rb = newton_solve(b, x0, NewtonControls(tolerance=1e-10), "superlu")
    assert ra.converged and rb.converged and ra.iterations == rb.iterations
    # same state to the tolerance: 1e-10·‖g_c‖ over the stiffness ≈ 1 gives ≈ 1e-10 mm
    assert np.max(np.abs(ra.x - rb.x)) < 1e-9


class Barrier:
    """One free dof u > 0 on a spring to the clamped point w, with a log barrier:
    E = ½k(u − w)² − μ ln u (inf for u ≤ 0). Equilibrium: k u² − k w u − μ = 0."""

    n_dofs = 2
    clamped = np.array([1])

    def __init__(self, k=1.0, mu=0.01):
        self.k, self.mu = k, mu

    def natural_state(self):
        return np.array([1.0, 1.0])

    def clamp_values(self, n, z):
        return np.array([z])

    def energy(self, x):
        u, w = x
        return math.inf if u <= 0 else 0.5 * self.k * (u - w) ** 2 - self.mu * math.log(u)

    def gradient(self, x):
        u, w = x
        return np.array([self.k * (u - w) - self.mu / u, -self.k * (u - w)])

    def hessian(self, x):
        u, _ = x
        return sp.csr_matrix(np.array([[self.k + self.mu / u**2, -self.k], [-self.k, self.k]]))

    def exact(self, w):
        return 0.5 * (w + math.sqrt(w * w + 4 * self.mu / self.k))


def test_line_search_backtracks_over_inadmissible_states():
    """Pulling the barrier model's spring end from w = 1 to w = −10: the full Newton step
    lands at u ≈ −9.9 (E = inf); the line search backtracks and converges to the exact
    root u = (w + sqrt(w² + 4μ/k))/2 ≈ 1e-3."""
    m = Barrier()
    x0 = set_clamps(m, m.natural_state(), 0.0, -10.0)
    g, h = m.gradient(x0), m.hessian(x0).toarray()
    assert x0[0] - g[0] / h[0, 0] < 0  # the premise: the undamped step is inadmissible
    res = newton_solve(m, x0, NewtonControls(tolerance=1e-12, max_iterations=60), "superlu")
    assert res.converged and res.backtracks > 0 and math.isfinite(res.energy)
    # 1e-12 relative: the residual bound 1e-12·‖g_c‖ (≈ 0.01 N) over the stiffness
    # k + μ/u² ≈ 1e4 N/mm is 1e-18 mm, so this is round-off
    assert res.x[0] == pytest.approx(m.exact(-10.0), rel=1e-12)


def test_nan_and_max_iterations_are_reported_not_raised():
    class Poisoned(Chain):
        def gradient(self, x):
            g = super().gradient(x)
            if x[self.m] > 11.0:  # a model that breaks beyond z = 11 mm
                g[1] = math.nan
            return g

    m = Poisoned(m=4, length=10.0)
    res = newton_solve(m, set_clamps(m, m.natural_state(), 1.0, 12.0), linear_solver="superlu")
    assert not res.converged and res.reason == "nan" and res.iterations == 0
    m = _chain()
    res = newton_solve(m, set_clamps(m, m.natural_state(), 1.5, 14.0),
                       NewtonControls(max_iterations=2), "superlu")
    assert not res.converged and res.reason == "max_iterations" and res.iterations == 2


def test_stagnation_at_a_noise_floor():
    """A gradient with deterministic noise of 1e-9 N (an assembly round-off floor, like the
    2.5e-8 N of the incompressible rod) cannot meet 1e-13 of the reactions (≈ 2 N): it is
    accepted as 'stagnated' when within stagnation_ratio·tol·scale, and fails otherwise."""

    class Noisy(Chain):
        def gradient(self, x):
            # sin of a huge argument: a different value for every last bit of x
            return super().gradient(x) + 1e-9 * np.sin(1e16 * x + np.arange(x.size))

    m = Noisy(m=6, length=10.0, k=[1, 2, 1.5, 3, 1, 2], c=[0.5, 1, 0.7, 0.3, 1, 0.8])
    x0 = set_clamps(m, m.natural_state(), 1.5, 14.0)
    ok = newton_solve(m, x0, NewtonControls(tolerance=1e-13, stagnation_ratio=1e5), "superlu")
    assert ok.converged and ok.reason == "stagnated"
    assert ok.residuals[-1] < 1e-8
    strict = newton_solve(m, x0, NewtonControls(tolerance=1e-13, stagnation_ratio=0.0),
                          "superlu")
    assert not strict.converged and strict.reason in ("line_search", "max_iterations")


def test_descent_leaves_a_saddle_that_newton_returns_to():
    """The measurement behind minimize_energy's design: at w = 0.5 > w_c = 0.4 the
    straight column is a saddle. From it, perturbed by 1e-3 rad along the buckling mode,
    Newton with line search goes back to the saddle; the LM descent reaches the
    buckled minimum θ(w) (exact, column_exact) in a handful of iterations."""
    m = Column()
    wc, keff, theta, _ = column_exact(m)
    w = 0.5
    saddle = np.array([0.0, keff * w / m.kc, w])  # straight branch: s = P/k_c
    start = saddle + np.array([1e-3, 0.0, 0.0])
    newton = newton_solve(m, start, NewtonControls(tolerance=1e-12), "superlu")
    descent = minimize_energy(m, start, NewtonControls(tolerance=1e-12), "superlu",
                              shift=2 * abs(4 * m.kr - 2 * m.l * keff * w))
    print(f"\nNewton: θ = {newton.x[0]:.3g} after {newton.iterations} iterations; "
          f"descent: θ = {descent.x[0]:.9f} (exact {theta(w):.9f}) after "
          f"{descent.iterations} iterations")
    assert newton.converged and abs(newton.x[0]) < 1e-9
    assert descent.converged and descent.energy < m.energy(saddle)
    # 1e-9 rad: residual tolerance 1e-12·‖g_c‖ (≈ 2 N) over the stiffness ≈ 1 N/rad
    assert descent.x[0] == pytest.approx(theta(w), abs=1e-9)
    assert descent.iterations <= 15


def test_free_blocks_split_matches_fancy_indexing():
    m = Chain(m=5, length=10.0, k=np.linspace(1, 2, 5), c=np.linspace(1, 2, 5))
    blocks = FreeBlocks(m.n_dofs, m.clamped)
    rng = np.random.default_rng(0)
    for _ in range(2):  # the second call goes through the cached maps
        x = m.natural_state() + 0.1 * rng.standard_normal(m.n_dofs)
        h = m.hessian(x)
        h_ff, h_fc = blocks.split(h)
        f, c = blocks.free, blocks.clamped
        assert np.array_equal(h_ff.toarray(), h.toarray()[np.ix_(f, f)])
        assert np.array_equal(h_fc.toarray(), h.toarray()[np.ix_(f, c)])
    # a different pattern (an explicit zero dropped) is detected and re-mapped
    h2 = sp.csr_matrix(h.toarray() * (np.abs(h.toarray()) > 0.5))
    h_ff, _ = blocks.split(h2)
    assert np.array_equal(h_ff.toarray(), h2.toarray()[np.ix_(blocks.free, blocks.free)])


def test_constrained_minimum_against_the_closed_form():
    """The column with its hinge angle held at θ0 by the constraint e_θ·(x − 0) = θ0:
    the axial spring relaxes to s = k_t(w − 2ℓ(1 − cos θ0))/(k_c + k_t) (series springs),
    and the multiplier is the hinge moment μ = −∂E/∂θ, so that dE/dθ0 = −μ."""
    from solver.newton import constrained_minimum

    m = Column()
    w, theta0 = 0.5, 0.2
    x0 = np.array([0.0, 0.0, w])
    d = np.array([1.0, 0.0])  # over the free dofs (θ, s)
    res = constrained_minimum(m, x0, np.zeros(3), d, theta0,
                              NewtonControls(tolerance=1e-12), "superlu")
    s_exact = m.kt * (w - 2 * m.l * (1 - math.cos(theta0))) / (m.kc + m.kt)
    x_exact = np.array([theta0, s_exact, w])
    assert res.converged
    # 1e-12: the problem is a quadratic in s once θ is fixed; round-off only
    assert np.allclose(res.x, x_exact, atol=1e-12)
    assert res.multiplier == pytest.approx(-m.gradient(x_exact)[0], rel=1e-10)


def test_stall_limit_gives_up_on_slow_newton():
    """The barrier pull converges, but slowly at first (the log barrier halves the step
    several times): with stall_iterations = 3 Newton gives up after 3 iterations that
    did not halve the residual — what a path follower wants, as it can cut the step."""
    m = Barrier()
    x0 = set_clamps(m, m.natural_state(), 0.0, -10.0)
    res = newton_solve(m, x0, NewtonControls(tolerance=1e-12, max_iterations=60,
                                             stall_iterations=3), "superlu")
    assert not res.converged and res.reason == "diverging"
    r = res.residuals
    assert len(r) >= 4 and all(b > 0.5 * a for a, b in zip(r[-4:-1], r[-3:], strict=True))


def test_chord_steps_reach_the_same_minimum_with_fewer_factorisations():
    """The same descent off the column's saddle with one factorisation per step and with
    up to four chord steps per factorisation: the minimum is the same (1e-9 rad, the
    tolerance above), and the chord steps never need more factorisations (measured 9
    and 9; without and with chord steps the last residuals are 200 and 4 times below
    the tolerance, the ones before 60 and 3 700 times above it, and the round-off is
    ~1e-16 of ‖g_c‖)."""
    m = Column()
    _, keff, theta, _ = column_exact(m)
    w = 0.5
    start = np.array([1e-3, keff * w / m.kc, w])
    shift = 2 * abs(4 * m.kr - 2 * m.l * keff * w)
    runs = {k: minimize_energy(m, start, NewtonControls(tolerance=1e-12, chord_steps=k),
                               "superlu", shift=shift) for k in (0, 4)}
    for res in runs.values():
        assert res.converged and res.x[0] == pytest.approx(theta(w), abs=1e-9)
    assert runs[4].iterations <= runs[0].iterations


def test_constrained_minimum_factorises_its_bordered_tangent_with_pardiso():
    """The bordered tangent [[H_ff, d], [dᵀ, 0]] stores its zero corner, which PARDISO's
    symmetric LDLᵀ needs (without it the matrix went to SuperLU, which filled > 20 GB on
    the default-mesh rod); the answer is the closed form's, as with SuperLU."""
    pytest.importorskip("pypardiso")
    from solver.linear import DirectSolver
    from solver.newton import constrained_minimum

    m = Column()
    w, theta0 = 0.5, 0.2
    solver = DirectSolver("pardiso")
    res = constrained_minimum(m, np.array([0.0, 0.0, w]), np.zeros(3), np.array([1.0, 0.0]),
                              theta0, NewtonControls(tolerance=1e-12), solver)
    s_exact = m.kt * (w - 2 * m.l * (1 - math.cos(theta0))) / (m.kc + m.kt)
    assert res.converged
    assert np.allclose(res.x, [theta0, s_exact, w], atol=1e-12)
    counts = solver.counts
    # two patterns: at θ = 0 the column's H_ff has an exact zero off the diagonal
    assert counts["fallbacks"] == 0 and counts["perturbed"] == 0
    assert counts["analyses"] >= 1 and counts["factorisations"] >= 2


class CurvedSoftValley:
    """Free (q, p), clamp w: E = ½εq² + ¼q⁴ − qw + ½K(p − cq²)². The soft direction q
    (λ = ε at q = 0) runs along the curved valley p = cq², stiff across it (K). The
    equilibrium: p = cq² and q³ + εq = w, whatever K and c."""

    n_dofs = 3
    clamped = np.array([2])

    def __init__(self, eps=1e-10, stiff=1e3, c=2.0):
        self.eps, self.k, self.c = eps, stiff, c

    def energy(self, x):
        q, p, w = x
        return float(0.5 * self.eps * q * q + 0.25 * q**4 - q * w
                     + 0.5 * self.k * (p - self.c * q * q) ** 2)

    def gradient(self, x):
        q, p, w = x
        s = p - self.c * q * q
        return np.array([self.eps * q + q**3 - w - 2 * self.c * q * self.k * s,
                         self.k * s, -q])

    def hessian(self, x):
        q, p, _ = x
        s = p - self.c * q * q
        c, k = self.c, self.k
        hqq = self.eps + 3 * q * q + k * (4 * c * c * q * q - 2 * c * s)
        return sp.csr_matrix(np.array([[hqq, -2 * c * q * k, -1.0],
                                       [-2 * c * q * k, k, 0.0], [-1.0, 0.0, 0.0]]))


def test_constrained_minimum_curvature_is_the_second_derivative_of_the_family():
    """F(a) = min E at q = a is ½εa² + ¼a⁴ − aw in the valley (p = ca²), so
    F″(a) = ε + 3a², which the bordered tangent at the minimum returns (1e-9: round-off
    of the solve, relative to the stiff K = 1e3)."""
    from solver.newton import constrained_minimum

    m = CurvedSoftValley()
    for a in (0.0, 0.05, 0.3):
        res = constrained_minimum(m, np.array([0.0, 0.0, 1e-3]), np.zeros(3),
                                  np.array([1.0, 0.0]), a, NewtonControls(tolerance=1e-12),
                                  "superlu", curvature=True)
        assert res.converged
        assert res.x[1] == pytest.approx(m.c * a * a, abs=1e-12)
        assert res.curvature == pytest.approx(m.eps + 3 * a * a, rel=1e-9, abs=1e-12)
    plain = constrained_minimum(m, np.array([0.0, 0.0, 1e-3]), np.zeros(3),
                                np.array([1.0, 0.0]), 0.3, NewtonControls(tolerance=1e-12),
                                "superlu")
    assert math.isnan(plain.curvature) and plain.iterations == res.iterations - 1


def test_constrained_minimum_gives_up_on_a_stall_when_asked():
    """E = ½εq² − qw + √(s² + p²) on the plane q = 0, from p = 1 (s = 0.3): Newton's
    steps in p overshoot (the curvature falls like 1/p³), the line search halves them
    and the residual falls by less than half for a few iterations before it converges
    (9 factorisations). With ``stall`` it stops after stall_iterations = 3 such
    iterations, as newton_solve does; without, it converges."""
    from solver.newton import constrained_minimum

    class Kink(CurvedSoftValley):
        s = 0.3

        def energy(self, x):
            q, p, w = x
            return float(0.5 * self.eps * q * q - q * w + math.hypot(self.s, p))

        def gradient(self, x):
            q, p, w = x
            return np.array([self.eps * q - w, p / math.hypot(self.s, p), -q])

        def hessian(self, x):
            p = x[1]
            return sp.csr_matrix(np.array([[self.eps, 0.0, -1.0],
                                           [0.0, self.s**2 / math.hypot(self.s, p) ** 3, 0.0],
                                           [-1.0, 0.0, 0.0]]))

    m, x0 = Kink(), np.array([0.0, 1.0, 1e-3])
    controls = NewtonControls(tolerance=1e-10, stall_iterations=3)
    args = (m, x0, np.zeros(3), np.array([1.0, 0.0]), 0.0, controls, "superlu")
    patient = constrained_minimum(*args)
    assert patient.converged and patient.x[1] == pytest.approx(0.0, abs=1e-8)
    assert patient.iterations > controls.stall_iterations + 1
    stalled = constrained_minimum(*args, stall=True)
    assert not stalled.converged and stalled.iterations <= controls.stall_iterations + 1


def test_soft_mode_solve_converges_where_newton_does_not():
    """From the clamp moved (q = p = 0, w = 1e-3), Newton's first step along q is
    r/ε = 1e7 and its line search cannot shorten it enough; the split solver takes the
    root of the multiplier over constrained minima, its moves capped at 0.5: converged,
    to q = 0.1 (the root of q³ + εq = 1e-3) and p = cq², in a few dozen
    factorisations (measured 13; 33 with the mode tilted)."""
    from solver.newton import soft_mode_solve

    m = CurvedSoftValley()
    y = np.array([0.0, 0.0, 1e-3])
    controls = NewtonControls(tolerance=1e-10)
    assert not newton_solve(m, y, controls, "superlu").converged
    res = soft_mode_solve(m, y, np.array([1.0, 0.0]), m.eps, 0.5, controls, "superlu")
    assert res.converged and res.iterations <= 40
    q = res.x[0]
    assert q == pytest.approx(0.1, abs=1e-8)
    assert res.x[1] == pytest.approx(m.c * q * q, abs=1e-10) and res.x[2] == 1e-3
    # the mode need not be exact: tilted by 0.2 rad off q it still finds the root
    tilted = np.array([math.cos(0.2), math.sin(0.2)])
    res = soft_mode_solve(m, y, tilted, m.eps, 0.5, controls, "superlu")
    assert res.converged and res.x[0] == pytest.approx(0.1, abs=1e-8)


def test_soft_mode_solve_converges_at_the_round_off_level_as_newton_does():
    """With a tolerance no residual can meet (1e-30 of the reactions), newton_solve and
    minimize_energy stop at the forces' round-off level ('roundoff'); the split must
    accept the same, not spend its budget on moves of nothing (what it did on the
    78 k-dof fig3 rod, whose round-off level, ~3e-7 N, is above the tolerance)."""
    from solver.newton import residual_resolution, soft_mode_solve

    m = CurvedSoftValley()
    y = np.array([0.0, 0.0, 1e-3])
    controls = NewtonControls(tolerance=1e-30)
    res = soft_mode_solve(m, y, np.array([1.0, 0.0]), m.eps, 0.5, controls, "superlu")
    assert res.converged and res.reason == "roundoff" and res.iterations <= 40
    assert res.x[0] == pytest.approx(0.1, abs=1e-8)
    blocks = FreeBlocks(m.n_dofs, m.clamped)
    assert res.residuals[-1] <= residual_resolution(m, res.x, blocks, controls)


def test_soft_mode_solve_refuses_a_curvature_that_is_not_positive():
    from solver.newton import soft_mode_solve

    m = CurvedSoftValley()
    with pytest.raises(ValueError, match="positive curvature"):
        soft_mode_solve(m, np.zeros(3), np.array([1.0, 0.0]), 0.0, 1.0)


def test_soft_mode_solve_gives_up_within_its_budget():
    """An equilibrium 1e7 away along the soft mode (E = ½εq² − qw + ½Kp², ε = 1e-10),
    moves capped at 0.5: the split cannot reach it and must stop after
    SOFT_MODE_BUDGET·max_iterations factorisations (plus the round under way), so that
    the descent and Newton behind it in the path's corrector still get their turn."""
    from solver.newton import SOFT_MODE_BUDGET, soft_mode_solve

    class FarRoot(CurvedSoftValley):
        def energy(self, x):
            q, p, w = x
            return float(0.5 * self.eps * q * q - q * w + 0.5 * self.k * p * p)

        def gradient(self, x):
            q, p, w = x
            return np.array([self.eps * q - w, self.k * p, -q])

        def hessian(self, x):
            return sp.csr_matrix(np.array([[self.eps, 0.0, -1.0], [0.0, self.k, 0.0],
                                           [-1.0, 0.0, 0.0]]))

    m = FarRoot()
    controls = NewtonControls(tolerance=1e-10, max_iterations=5)
    res = soft_mode_solve(m, np.array([0.0, 0.0, 1e-3]), np.array([1.0, 0.0]), m.eps, 0.5,
                          controls, "superlu")
    assert not res.converged
    assert SOFT_MODE_BUDGET * 5 <= res.iterations <= SOFT_MODE_BUDGET * 5 + 5
    assert res.x[0] > 1.0  # it went the right way, 0.5 a round


@pytest.mark.parametrize("n", [1, 7, 120])
def test_the_bordered_matrix_is_bmats(n):
    """bordered_matrix(H, d) = sp.bmat([[H, d], [dᵀ, 0]]) entry for entry, pattern and
    order included (zeros of d not stored, the zero corner stored), also from a
    non-canonical H (duplicates summed)."""
    rng = np.random.default_rng(n)
    h = sp.random(n, n, density=0.3, random_state=n, format="coo")
    h = sp.coo_matrix((np.r_[h.data, 1.0], (np.r_[h.row, 0], np.r_[h.col, 0])),
                      shape=(n, n)).tocsr()  # a duplicate at (0, 0) when h has one there
    h = h + h.T
    d = rng.standard_normal(n)
    d[rng.random(n) < 0.3] = 0.0
    ref = sp.bmat([[h, sp.csr_matrix(d[:, None])],
                   [sp.csr_matrix(d[None, :]), sp.csr_matrix(([0.0], ([0], [0])), shape=(1, 1))]],
                  format="csr")
    ref.sort_indices()
    got = bordered_matrix(h, d)
    assert got.shape == (n + 1, n + 1)
    assert np.array_equal(got.indptr, ref.indptr) and np.array_equal(got.indices, ref.indices)
    assert np.array_equal(got.data, ref.data)
    # the corner is in the pattern (PARDISO needs the whole diagonal), holding 0
    assert got.indices[got.indptr[n + 1] - 1] == n and got.data[got.indptr[n + 1] - 1] == 0.0


class HardWall:
    """One free dof u on a spring to the clamped point w, behind a wall at u = 1 where the
    energy becomes inf: E = ½k(u − w)² for u < 1. With w > 1 the minimum lies beyond the
    wall, as the Kirchhoff rod's snap at z/L = 0.65 ran into its frame's singularity."""

    n_dofs = 2
    clamped = np.array([1])
    k = 1.0

    def energy(self, x):
        u, w = x
        return math.inf if u >= 1.0 else 0.5 * self.k * (u - w) ** 2

    def gradient(self, x):
        u, w = x
        return np.array([self.k * (u - w), -self.k * (u - w)])

    def hessian(self, x):
        return sp.csr_matrix(np.array([[self.k, -self.k], [-self.k, self.k]]))


def test_a_descent_into_a_wall_stops_as_stalled_not_at_its_budget():
    """The descent creeps up to the wall (each step that would cross it is rejected and
    the shift raised) until its step no longer changes u in floating point; there it
    stops ('stalled'). Before, every later iteration was rejected at the same iterate
    until the budget was spent: 20 000 iterations at the rod's snap."""
    model = HardWall()
    res = minimize_energy(model, np.array([0.0, 2.0]),
                          NewtonControls(descent_iterations=5000), "superlu")
    assert res.reason == "stalled" and not res.converged
    assert res.iterations < 1000  # creeping 1 − u down to round-off takes a few hundred
    assert 1.0 - 1e-12 < res.x[0] < 1.0 and math.isfinite(res.energy)

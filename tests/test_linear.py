"""The direct solvers behind solver.linear.factorize."""

import numpy as np
import pytest
import scipy.sparse as sp

from solver.linear import factorize, half_bandwidths


def _banded_matrix(n=300, kl=3, ku=5, seed=1):
    rng = np.random.default_rng(seed)
    diags = [rng.standard_normal(n - abs(k)) for k in range(-kl, ku + 1)]
    a = sp.diags(diags, list(range(-kl, ku + 1)), format="csr")
    return a + sp.identity(n, format="csr") * 8.0  # diagonally dominant: regular


def test_auto_takes_the_banded_lu_on_a_banded_matrix_and_agrees_with_superlu():
    a = _banded_matrix()
    assert half_bandwidths(a) == (3, 5)
    banded, superlu = factorize(a, "auto"), factorize(a, "superlu")
    assert banded.method == "banded" and superlu.method == "superlu"
    b = np.random.default_rng(2).standard_normal((300, 2))
    for rhs in (b[:, 0], b):
        x = banded.solve(rhs)
        # both are backward stable on a well-conditioned matrix (cond ~ 10): 1e-12
        assert np.abs(a @ x - rhs).max() < 1e-12
        assert np.abs(x - superlu.solve(rhs)).max() < 1e-12


def test_wide_matrices_stay_with_superlu():
    a = _banded_matrix().tolil()
    a[0, 299] = a[299, 0] = 0.5  # one far entry (a bordered row, a wide FE tangent)
    assert factorize(a.tocsr(), "auto").method == "superlu"


def test_singular_banded_matrix_raises_like_superlu():
    a = _banded_matrix().tolil()
    a[10, :] = 0.0
    for method in ("auto", "superlu"):
        with pytest.raises(RuntimeError):
            factorize(a.tocsr(), method)


def test_banded_lu_sums_duplicate_entries_of_a_non_canonical_matrix():
    """A COO-built matrix can hold one entry twice (assembly does); the banded path
    must sum them, as SuperLU does, and leave the caller's matrix untouched."""
    a = _banded_matrix()
    twice = np.repeat(np.arange(a.nnz), 2)  # every stored entry split in two halves
    dup = sp.csr_matrix((0.5 * a.data[twice], a.indices[twice], 2 * a.indptr), shape=a.shape)
    assert dup.nnz == 2 * a.nnz and not dup.has_canonical_format
    b = np.random.default_rng(4).standard_normal(300)
    nnz = dup.nnz
    x = factorize(dup, "auto").solve(b)
    assert dup.nnz == nnz
    assert np.abs(a @ x - b).max() < 1e-12


# --- PARDISO's LDLᵀ with the analysis kept (solver.linear.DirectSolver) -------------------


def _symmetric_indefinite(n=400, seed=5):
    """A sparse symmetric matrix with eigenvalues of both signs, away from zero."""
    rng = np.random.default_rng(seed)
    a = sp.random(n, n, density=0.01, random_state=seed)
    a = (a + a.T).tocsr() + sp.diags(rng.choice([-1.0, 1.0], n) * rng.uniform(3, 4, n))
    a = sp.csr_matrix(a)
    a.sum_duplicates()
    return a


def _pardiso_solver():
    pytest.importorskip("pypardiso")
    from solver.linear import DirectSolver

    return DirectSolver("pardiso")


def _solves_as_superlu(factor, a, columns: int, seed: int, bound: float,
                       relative: bool = False) -> None:
    """``factor`` of ``a`` solves one and ``columns`` random right-hand sides as SuperLU
    does, and with a small residual: both below ``bound``, absolute, or with
    ``relative`` relative to the solution's largest entry (the residual to |a|·|x|)."""
    b = np.random.default_rng(seed).standard_normal((a.shape[0], columns))
    reference = factorize(a, "superlu")
    for rhs in (b[:, 0], b):
        x = factor.solve(rhs)
        assert x.shape == rhs.shape
        size = np.abs(x).max() if relative else 1.0
        magnitude = np.abs(a).max() * size if relative else 1.0
        assert np.abs(x - reference.solve(rhs)).max() < bound * size
        assert np.abs(a @ x - rhs).max() < bound * magnitude


def test_pardiso_ldlt_agrees_with_superlu_on_an_indefinite_matrix():
    a = _symmetric_indefinite()
    eig = np.linalg.eigvalsh(a.toarray())
    assert eig[0] < -1.0 and eig[-1] > 1.0 and np.abs(eig).min() > 0.05
    solver = _pardiso_solver()
    factor = solver.factorize(a)
    assert factor.method == "pardiso-ldlt"
    # cond(a) < 1e3 here: both solvers are backward stable, so 1e-10 is loose
    _solves_as_superlu(factor, a, columns=3, seed=6, bound=1e-10)


def test_pardiso_keeps_one_analysis_and_old_factors_stay_valid():
    """The predictor reuses the last state's factor after Newton has factorised newer
    tangents of the same pattern: more factors than PARDISO's slots must not make an
    old factor solve with a newer matrix."""
    a = _symmetric_indefinite()
    solver = _pardiso_solver()
    n = a.shape[0]
    shifts = [0.0, 0.5, 1.0, 1.5, 2.0]  # 5 factors > 3 slots
    factors = [solver.factorize(a + s * sp.identity(n, format="csr")) for s in shifts]
    b = np.random.default_rng(7).standard_normal(n)
    for s, factor in zip(shifts, factors, strict=True):
        x = factor.solve(b)
        assert np.abs((a + s * sp.identity(n)) @ x - b).max() < 1e-10
    counts = solver.counts
    assert counts["analyses"] == 1 and counts["factorisations"] == 5
    assert counts["refactorisations"] >= 2  # the two evicted ones, on first use


def test_a_new_pattern_is_analysed_and_an_old_one_is_kept():
    a = _symmetric_indefinite()
    wider = a.tolil()
    wider[0, a.shape[0] - 1] = wider[a.shape[0] - 1, 0] = 0.25  # a bordered entry
    wider = wider.tocsr()
    solver = _pardiso_solver()
    b = np.ones(a.shape[0])
    fa = solver.factorize(a)
    fw = solver.factorize(wider)
    fa2 = solver.factorize(2.0 * a)
    assert solver.counts["analyses"] == 2
    assert np.abs(wider @ fw.solve(b) - b).max() < 1e-10
    assert np.abs(2.0 * (a @ fa2.solve(b)) - b).max() < 1e-10
    assert np.abs(a @ fa.solve(b) - b).max() < 1e-10


@pytest.mark.filterwarnings("ignore::scipy.sparse.SparseEfficiencyWarning")
def test_pardiso_falls_back_to_superlu_where_it_would_perturb_a_pivot():
    """An exactly singular matrix (a zero row and column, its diagonal stored as 0):
    PARDISO would perturb the pivot and return a finite answer to the wrong matrix; the
    solver hands the matrix to SuperLU instead, which refuses it like before."""
    a = _symmetric_indefinite().tolil()
    a[10, :] = 0.0
    a[:, 10] = 0.0
    a = a.tocsr()
    a[10, 10] = 0.0  # stored explicitly: PARDISO's symmetric types need the diagonal
    assert a[10, 10] == 0.0 and 10 in a.indices[a.indptr[10]:a.indptr[11]]
    solver = _pardiso_solver()
    with pytest.raises(RuntimeError):
        solver.factorize(a)
    assert solver.counts["perturbed"] == 1


def test_a_matrix_without_its_whole_diagonal_goes_to_superlu():
    a = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))  # no stored diagonal
    solver = _pardiso_solver()
    factor = solver.factorize(a)
    assert factor.method == "superlu"
    assert np.allclose(factor.solve(np.array([1.0, 2.0])), [2.0, 1.0])


def test_the_direct_solver_keeps_the_banded_lu_for_banded_matrices():
    from solver.linear import DirectSolver

    assert DirectSolver("auto").factorize(_banded_matrix()).method == "banded"
    assert DirectSolver("superlu").factorize(_banded_matrix()).method == "superlu"


def test_a_nonsymmetric_matrix_is_not_given_to_the_symmetric_solver():
    """PARDISO's LDLᵀ reads the upper triangle only; a nonsymmetric matrix would be
    solved as another matrix without an error, so its pattern goes to SuperLU."""
    a = _symmetric_indefinite().tolil()
    a[0, 5] += 1.0  # (5, 0) unchanged
    a = a.tocsr()
    solver = _pardiso_solver()
    factor = solver.factorize(a)
    assert factor.method == "superlu" and solver.counts["fallbacks"] == 1
    b = np.ones(a.shape[0])
    assert np.abs(a @ factor.solve(b) - b).max() < 1e-10


def _count_bandwidth_measures(monkeypatch) -> list:
    """The shapes of the matrices whose bandwidth solver.linear measures from now on."""
    import solver.linear as linear

    calls = []
    measure = linear.half_bandwidths

    def counting(a):
        calls.append(a.shape)
        return measure(a)

    monkeypatch.setattr(linear, "half_bandwidths", counting)
    return calls


def test_the_direct_solver_measures_a_wide_patterns_bandwidth_once(monkeypatch):
    """'auto' remembers the patterns it found too wide for the banded LU (measuring the
    bandwidth cost 0.14 s of each ~0.9 s factorisation of the 78 k-dof tangent): the
    same pattern with other numbers is not measured again and solves as before; a banded
    matrix still gets the banded LU, and a new wide pattern is measured."""
    import solver.linear as linear

    calls = _count_bandwidth_measures(monkeypatch)
    solver = linear.DirectSolver("auto")
    wide = sp.random(200, 200, density=0.05, random_state=3, format="csr")
    wide = (wide + wide.T + sp.identity(200) * 20.0).tocsr()
    b = np.arange(200.0)
    for scale in (1.0, 2.0, 3.0):
        factor = solver.factorize(wide * scale)
        assert factor.method != "banded"
        assert np.abs((wide * scale) @ factor.solve(b) - b).max() < 1e-9
    assert len(calls) == 1
    assert solver.factorize(_banded_matrix()).method == "banded" and len(calls) == 2
    other = (wide + sp.random(200, 200, density=0.01, random_state=4) * 0.1).tocsr()
    solver.factorize(other + other.T)
    assert len(calls) == 3


def test_the_direct_solver_keeps_a_banded_patterns_layout(monkeypatch):
    """'auto' keeps the band layout of the last banded pattern (the Kirchhoff rod's
    tangents, one pattern along a whole path): a matrix of that pattern with other
    numbers is factorised without measuring its bandwidth again and solves exactly as a
    fresh factorisation does (the same band storage, the same dgbtrf: equal bit for
    bit); a matrix of another banded pattern is measured and laid out anew; a singular
    one raises as before."""
    import solver.linear as linear

    a = _banded_matrix()
    b = np.random.default_rng(5).standard_normal(300)
    fresh = {scale: linear.factorize(a * scale).solve(b) for scale in (1.0, 2.0, 3.0)}
    calls = _count_bandwidth_measures(monkeypatch)
    solver = linear.DirectSolver("auto")
    for scale, x in fresh.items():
        factor = solver.factorize(a * scale)
        assert factor.method == "banded" and np.array_equal(factor.solve(b), x)
    assert len(calls) == 1
    other = _banded_matrix(kl=2, ku=2, seed=3)  # another pattern, same shape
    x = solver.factorize(other).solve(b)
    assert len(calls) == 2 and np.abs(other @ x - b).max() < 1e-12
    singular = a.tolil()
    singular[:, 7] = 0.0
    singular = singular.tocsr()
    singular.eliminate_zeros()
    with pytest.raises(RuntimeError, match="singular"):
        solver.factorize(singular)
    zeroed = a.copy()  # a's pattern with a zero column: stored zeros, same layout
    zeroed.data[zeroed.indices == 7] = 0.0
    with pytest.raises(RuntimeError, match="singular"):
        solver.factorize(zeroed)


def test_symmetric_definite_banded_matrices_get_the_banded_cholesky():
    """A symmetric positive definite banded matrix is factorised by Cholesky (dpbtrf),
    one that is symmetric but indefinite, or has a symmetric pattern but not symmetric
    numbers, by the LU as before; all solve to the backward error of a well-conditioned
    matrix (cond ~ 10: 1e-12), in the one-shot factorize and in the DirectSolver, whose
    layout serves both kinds of the same pattern."""
    from solver.linear import DirectSolver

    rng = np.random.default_rng(6)
    half = _banded_matrix(kl=4, ku=4, seed=7)
    spd = (half + half.T).tocsr()  # diagonally dominant (16 against < 8): definite
    spd.sort_indices()
    indefinite = spd.copy()
    indefinite.data[indefinite.indices == _row_of(indefinite)] *= np.where(
        np.arange(300) % 2 == 0, 1.0, -1.0)  # diagonal of alternating signs: indefinite
    skewed = spd.copy()
    skewed.data = skewed.data * (1.0 + 0.01 * rng.standard_normal(skewed.nnz))
    b = rng.standard_normal(300)
    solver = DirectSolver("auto")
    for a, method in ((spd, "banded-cholesky"), (indefinite, "banded"), (skewed, "banded"),
                      (spd, "banded-cholesky")):
        for factor in (factorize(a, "auto"), solver.factorize(a)):
            assert factor.method == method
            assert np.abs(a @ factor.solve(b) - b).max() < 1e-12 * np.abs(b).max() * 10
            # a Cholesky that succeeded proves the matrix definite: no negative pivots,
            # which the eigen-solvers' block start of the next state asks for
            # (solver.stability.linearise); the LU does not know its inertia
            assert factor.negative_pivots == (0 if method == "banded-cholesky" else None)
            block = rng.standard_normal((300, 6))  # the block start's solves
            assert np.abs(a @ factor.solve(block) - block).max() < 1e-11 * np.abs(block).max()


def _row_of(a):
    return np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))


# --- a banded matrix bordered by one row and column (solver.banded) ----------------------


def _bordered(a: sp.csr_matrix, d: np.ndarray) -> sp.csr_matrix:
    from solver.constrained import bordered_matrix

    return bordered_matrix(a, d)


def _nearly_singular_tridiagonal(n=400, gap=1e-9):
    """The 1-D Laplacian (a Kirchhoff rod's stiffness in miniature) shifted so that its
    lowest eigenvalue is ``gap`` (relative to its largest, ~4): nearly singular along
    its smooth lowest mode, as a rod's tangent is at a snap's critical point."""
    lap = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    lowest = 2 - 2 * np.cos(np.pi / (n + 1))
    mode = np.sin(np.pi * np.arange(1, n + 1) / (n + 1))
    return (lap + (gap * 4 - lowest) * sp.identity(n)).tocsr(), mode / np.linalg.norm(mode)


def test_a_bordered_banded_matrix_is_solved_on_the_banded_factor():
    """[[A, d], [dᵀ, 0]] with A banded and nearly singular along d's direction (a
    constrained minimum's tangent at a snap): the direct solver takes block elimination
    on A's banded factor with refinement ('bordered-banded'), not PARDISO or SuperLU,
    and its solution is SuperLU's. The bordered matrix is well conditioned (~2e4) while
    A's condition number is ~4e14: plain block elimination was 9e-7 off SuperLU's
    solution (relative), the refined one 3e-14; the bound 1e-10 lies between, with
    room for another machine's round-off (cond × eps ~ 5e-12)."""
    from solver.linear import DirectSolver

    a, mode = _nearly_singular_tridiagonal(gap=1e-14)
    d = mode + 0.1 * np.random.default_rng(7).standard_normal(mode.size) / np.sqrt(mode.size)
    m = _bordered(a, d)
    factor = DirectSolver("auto").factorize(m)
    assert factor.method == "bordered-banded"
    _solves_as_superlu(factor, m, columns=2, seed=8, bound=1e-10, relative=True)


def test_a_bordered_matrix_with_a_singular_banded_block_goes_to_the_general_solver():
    """A exactly singular (a zero row and column inside the band): its banded factor
    fails, so the bordered matrix is factorised in general and still solved, since the
    border restores its regularity."""
    from solver.linear import DirectSolver

    a = _banded_matrix(kl=2, ku=2)
    a = ((a + a.T) / 2).tolil()
    a[10, :] = 0.0
    a[:, 10] = 0.0
    a[10, 10] = 1.0
    a = a.tocsr()
    a[10, 10] = 0.0  # stored, as the tangents' diagonals are
    d = np.zeros(300)
    d[10] = 1.0
    m = _bordered(a, d)
    factor = DirectSolver("auto").factorize(m)
    assert factor.method != "bordered-banded"
    b = np.arange(301.0)
    assert np.abs(m @ factor.solve(b) - b).max() < 1e-9 * np.abs(b).max()


def test_a_bordered_solve_that_cannot_be_refined_is_handed_to_the_general_solver(monkeypatch):
    """Without refinement steps and with a backward error no elimination reaches, every
    solve goes to the general factorisation, made once and reused."""
    import solver.banded as banded
    from solver.linear import DirectSolver

    monkeypatch.setattr(banded, "BORDERED_REFINEMENTS", 0)
    monkeypatch.setattr(banded, "BORDERED_BACKWARD_ERROR", 0.0)
    a, mode = _nearly_singular_tridiagonal(n=200, gap=1e-3)
    m = _bordered(a, mode)
    solver = DirectSolver("superlu")
    made = []
    real = solver.factorize

    def counted(matrix):
        made.append(matrix.shape)
        return real(matrix)

    solver.factorize = counted
    layout = banded.BorderedBandLayout.of(m)
    factor = banded.bordered_banded_lu(m, layout, lambda: solver.factorize(m))
    for seed in (1, 2):
        b = np.random.default_rng(seed).standard_normal(201)
        assert np.abs(m @ factor.solve(b) - b).max() < 1e-10
    assert made == [(201, 201)]

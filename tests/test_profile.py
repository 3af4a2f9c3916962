"""solver.profile: the buckets a solve's time is recorded in (results/solve.json)."""

import numpy as np
import scipy.sparse as sp

from solver.linear import DirectSolver
from solver.profile import Profile, merged, profile_evaluations
from solver.stability import lowest_eigenpairs


class CachedModel:
    """An FERod's evaluation protocol: ``_evaluate(x, level)`` cached on the last x, and
    softer copies from ``with_bulk_modulus``."""

    def __init__(self):
        self._cache_x, self._cache, self.evaluated = None, {}, []

    def _evaluate(self, x, level):
        if self._cache_x is not None and np.array_equal(x, self._cache_x) and \
                self._cache["level"] >= level:
            return self._cache
        self.evaluated.append(level)
        self._cache_x, self._cache = x.copy(), {"level": level}
        return self._cache

    def with_bulk_modulus(self, bulk_modulus):
        return CachedModel()


def test_evaluations_are_counted_per_level_without_the_cache_hits_and_in_softer_copies():
    profile = Profile()
    model = CachedModel()
    profile_evaluations(model, profile)
    x = np.zeros(3)
    model._evaluate(x, 2)
    model._evaluate(x, 0)  # a hit: the tangent's pass has the energy
    model._evaluate(x + 1.0, 0)
    model._evaluate(x + 1.0, 1)
    soft = model.with_bulk_modulus(1.0)
    soft._evaluate(x, 2)
    assert model.evaluated == [2, 0, 1] and soft.evaluated == [2]
    assert profile.calls == {"tangent": 2, "energy": 1, "gradient": 1}
    assert all(s >= 0 for s in profile.seconds.values())


def test_a_direct_solver_times_its_factorisations_solves_and_eigenvalues():
    profile = Profile()
    solver = DirectSolver("superlu", profile=profile)
    n = 300  # above the dense limit: shift-invert Lanczos with the factor
    a = sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1],
                 format="csr")
    factor = solver.factorize(a)
    x = factor.solve(np.ones(n))
    np.testing.assert_allclose(a @ x, np.ones(n), rtol=1e-10)
    w, _ = lowest_eigenpairs(a, factor, 3, solver)
    exact = 2.0 - 2.0 * np.cos(np.pi * np.arange(1, 4) / (n + 1))
    np.testing.assert_allclose(w, exact, rtol=1e-8)
    assert profile.calls["factorise"] == 1 and profile.calls["eigenvalues"] == 1
    assert profile.calls["back-substitute"] > 1  # the Lanczos steps solve with it too
    # two sessions' profiles add up
    total = merged([profile.as_dict(), profile.as_dict()])
    assert total["factorise"]["calls"] == 2
    assert total["eigenvalues"]["seconds"] == 2 * profile.seconds["eigenvalues"]

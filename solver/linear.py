"""Sparse direct solvers behind one small interface: factorise once, solve many.

The path follower factorises the free-free tangent once per Newton iteration and reuses
the factor for the predictor and for shift-invert eigenvalue estimates, so a factor
object (``solve(b)``) is the unit handed around, not a one-shot ``spsolve``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg.lapack as lapack
import scipy.sparse as sp
import scipy.sparse.linalg as spla

METHODS = ("auto", "superlu", "pardiso")

#: 'auto' factorises a matrix whose nonzeros lie within this many diagonals of the main
#: one with LAPACK's banded LU instead of SuperLU: the Kirchhoff rod's interleaved dofs
#: give a tangent of half-bandwidth 10, on which dgbtrf took 0.25–0.3 ms against
#: 1.2–1.9 ms for SuperLU (919 dofs, 9.5-coil rod); the FE rod's tangent is far wider.
BANDED_LIMIT = 32


@dataclass
class Factor:
    """A factorised square sparse matrix. ``solve(b)`` accepts (n,) or (n, k) arrays."""

    method: str
    solve: Callable[[np.ndarray], np.ndarray]
    shape: tuple[int, int]


def pardiso_available() -> bool:
    try:
        import pypardiso  # noqa: F401
    except Exception:  # an MKL that fails to load is as good as absent
        return False
    return True


def resolve_method(method: str) -> str:
    """'auto' → SciPy's SuperLU, which installs everywhere and was faster here (see
    benchmarks/newton.py); 'pardiso' needs the optional pypardiso."""
    if method not in METHODS:
        raise ValueError(f"linear solver '{method}': allowed {', '.join(METHODS)}")
    if method == "auto":
        return "superlu"
    return method


def half_bandwidths(a: sp.csr_matrix) -> tuple[int, int]:
    """(kl, ku): the number of sub- and super-diagonals holding the nonzeros of ``a``."""
    rows = np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))
    offset = a.indices - rows
    if offset.size == 0:
        return 0, 0
    return int(max(-offset.min(), 0)), int(max(offset.max(), 0))


def _banded(a: sp.csr_matrix, kl: int, ku: int) -> Factor:
    """LU with partial pivoting of a banded matrix (LAPACK dgbtrf/dgbtrs)."""
    n = a.shape[0]
    if not a.has_canonical_format:  # duplicates would be overwritten, not summed
        a = a.copy()
        a.sum_duplicates()
    coo = a.tocoo()
    ab = np.zeros((2 * kl + ku + 1, n))
    # plain assignment (no duplicates left): 0.46 ms against 1.1 ms for np.add.at on the
    # 9.5-coil rod at 72 elements per coil (2 743 dofs), of a 2.4 ms factorisation
    ab[kl + ku + coo.row - coo.col, coo.col] = coo.data
    lu, piv, info = lapack.dgbtrf(ab, kl, ku)
    if info > 0:
        raise RuntimeError("Factor is exactly singular")
    if info < 0:
        raise ValueError(f"dgbtrf: illegal argument {-info}")

    def solve(b: np.ndarray) -> np.ndarray:
        x, info_s = lapack.dgbtrs(lu, kl, ku, np.asarray(b, dtype=float), piv)
        if info_s != 0:
            raise ValueError(f"dgbtrs: illegal argument {-info_s}")
        return x

    return Factor("banded", solve, a.shape)


def factorize(matrix: sp.spmatrix, method: str = "auto") -> Factor:
    """Factorise ``matrix`` (square, sparse) with the named direct solver; 'auto' is
    SuperLU, or LAPACK's banded LU when the matrix is banded (BANDED_LIMIT)."""
    auto = method == "auto"
    method = resolve_method(method)
    a = sp.csr_matrix(matrix)
    if auto:
        kl, ku = half_bandwidths(a)
        if max(kl, ku) <= BANDED_LIMIT and a.shape[0] > 4 * (kl + ku + 1):
            return _banded(a, kl, ku)
    if method == "pardiso":
        import os

        import pypardiso

        # PyPardisoSolver() searches sys.prefix recursively for libmkl_rt unless told
        # where it is (measured: 6 s per solver); the module-level solver found it once.
        os.environ.setdefault("PYPARDISO_MKL_RT", pypardiso.ps.libmkl._name)
        solver = pypardiso.PyPardisoSolver()
        solver.set_matrix_type(11)  # real nonsymmetric: safe for indefinite tangents too
        solver.factorize(a)

        def solve(b: np.ndarray) -> np.ndarray:
            return solver.solve(a, np.ascontiguousarray(b, dtype=float))

        return Factor("pardiso", solve, a.shape)
    lu = spla.splu(a.tocsc(), permc_spec="COLAMD")
    return Factor("superlu", lu.solve, a.shape)

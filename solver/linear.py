"""Sparse direct solvers behind one small interface: factorise once, solve many.

The path follower factorises the free-free tangent once per Newton iteration and reuses
the factor for the predictor and for shift-invert eigenvalue estimates, so a factor
object (``solve(b)``) is the unit handed around, not a one-shot ``spsolve``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

METHODS = ("auto", "superlu", "pardiso")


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


def factorize(matrix: sp.spmatrix, method: str = "auto") -> Factor:
    """Factorise ``matrix`` (square, sparse) with the named direct solver."""
    method = resolve_method(method)
    a = sp.csr_matrix(matrix)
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

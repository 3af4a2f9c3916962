"""Sparse direct solvers behind one small interface: factorise once, solve many.

The path follower factorises the free-free tangent once per Newton iteration and reuses
the factor for the predictor and for shift-invert eigenvalue estimates, so a factor
object (``solve(b)``) is the unit handed around, not a one-shot ``spsolve``.
"""

from __future__ import annotations

import ctypes
from dataclasses import replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from solver.banded import (
    BANDED_LIMIT,
    BandLayout,
    BorderedBandLayout,
    banded_factor,
    banded_lu,
    bordered_banded_lu,
    half_bandwidths,
    narrow,
    row_of_entries,
)
from solver.buffers import BufferPool
from solver.factor import Factor
from solver.sparse_pattern import KnownPattern, as_csr, gather

__all__ = ["BANDED_LIMIT", "DirectSolver", "Factor", "PardisoLDLT", "as_direct_solver",
           "factorize", "half_bandwidths", "pardiso_available", "resolve_method"]

METHODS = ("auto", "superlu", "pardiso")


def pardiso_available() -> bool:
    try:
        _import_pypardiso()
    except Exception:  # an MKL that fails to load is as good as absent
        return False
    return True


def _import_pypardiso():
    """pypardiso, imported with PYPARDISO_MKL_RT pointing at the environment's own
    libmkl_rt when there is one (its lib folder, listed without recursion): the import
    makes a module-level solver, which otherwise searches sys.prefix recursively for the
    library (measured: 0.2–0.4 s of a process's start, 1.8 s of CPU under a profiler)."""
    import glob
    import os
    import sys

    if "PYPARDISO_MKL_RT" not in os.environ:
        found = sorted(glob.glob(f"{sys.prefix}/lib/libmkl_rt.so*")
                       + glob.glob(f"{sys.prefix}/lib/libmkl_rt*.dylib"), key=len)
        if found:
            os.environ["PYPARDISO_MKL_RT"] = found[0]
    import pypardiso

    # each PyPardisoSolver() searches the same way unless told: where the listing found
    # nothing, the library the module-level solver found (measured: 6 s per solver)
    os.environ.setdefault("PYPARDISO_MKL_RT", pypardiso.ps.libmkl._name)
    return pypardiso


def resolve_method(method: str) -> str:
    """The solver a one-shot :func:`factorize` uses: 'auto' → SciPy's SuperLU, which
    installs everywhere; 'pardiso' needs the optional pypardiso. (A :class:`DirectSolver`
    resolves 'auto' to PARDISO when it is installed, because it can reuse the analysis.)"""
    if method not in METHODS:
        raise ValueError(f"linear solver '{method}': allowed {', '.join(METHODS)}")
    if method == "auto":
        return "superlu"
    return method


def _superlu(a: sp.csr_matrix) -> Factor:
    lu = spla.splu(a.tocsc(), permc_spec="COLAMD")
    return Factor("superlu", lu.solve, a.shape)


def _pardiso_nonsymmetric(a: sp.csr_matrix) -> Factor:
    pypardiso = _import_pypardiso()
    solver = pypardiso.PyPardisoSolver()
    solver.set_matrix_type(11)  # real nonsymmetric: safe for indefinite tangents too
    solver.factorize(a)

    def solve(b: np.ndarray) -> np.ndarray:
        return solver.solve(a, np.ascontiguousarray(b, dtype=float))

    return Factor("pardiso", solve, a.shape)


def factorize(matrix: sp.spmatrix, method: str | DirectSolver = "auto") -> Factor:
    """Factorise ``matrix`` (square, sparse) with the named direct solver; 'auto' is
    SuperLU, or LAPACK's banded LU when the matrix is banded (BANDED_LIMIT). A
    :class:`DirectSolver` passed as ``method`` factorises with its own state."""
    if isinstance(method, DirectSolver):
        return method.factorize(matrix)
    auto = method == "auto"
    method = resolve_method(method)
    a = sp.csr_matrix(matrix)
    if auto:
        banded = _banded_if_narrow(a)
        if banded is not None:
            return banded
    if method == "pardiso":
        return _pardiso_nonsymmetric(a)
    return _superlu(a)


def _banded_if_narrow(a: sp.csr_matrix) -> Factor | None:
    kl, ku = half_bandwidths(a)
    return banded_factor(a, kl, ku) if narrow(a.shape[0], kl, ku) else None


class DirectSolver:
    """A direct solver that keeps state between factorisations of a path.

    The path follower factorises matrices of one sparsity pattern thousands of times
    (H_ff, H_ff + τI). MKL PARDISO's symmetric indefinite LDLᵀ (:class:`PardisoLDLT`)
    analyses a pattern once (fill-reducing ordering, symbolic factorisation) and then
    only refactorises the numbers. Measured on the default-mesh tangent of the paper's
    rod (77 805 free dofs, 13.1 M nonzeros, one thread; ``python benchmarks/newton.py
    linear``): SuperLU 3.1 s per factorisation and 0.05 s per solve; LDLᵀ 2.2 s the
    first time, then 0.56 s, and 0.05 s per solve. On the fig3 run's state next to its
    injection (λ_min = 1.9e-10 N/mm) a refactorisation took 0.70 s against SuperLU's
    3.2 s, and the three lowest eigenvalues agreed to 6e-6.

    ``method``: 'auto' (banded LU for banded matrices such as the Kirchhoff rod's, the
    same bordered by one row and column by block elimination on it
    (solver.banded.bordered_banded_lu), else PARDISO LDLᵀ when pypardiso is installed,
    else SuperLU), 'superlu', or 'pardiso' (PARDISO LDLᵀ; pypardiso required). A
    matrix PARDISO can only factorise by perturbing pivots (exactly or nearly singular
    to working precision, or indefinite beyond what its supernodal pivoting handles) is
    factorised by SuperLU instead, so the solutions never come from a perturbed matrix.
    ``profile``: a solver.profile.Profile that times the factorisations ('factorise'),
    the solves with their factors ('back-substitute') and the eigenvalues solved with
    this solver (solver.stability.lowest_eigenpairs).
    """

    def __init__(self, method: str = "auto", profile=None):
        self.method = method
        resolve_method(method)
        self.profile = profile
        self._pardiso = None
        self.fallbacks = 0  # matrices PARDISO handed to SuperLU
        # patterns found too wide for the banded LU ('auto'): their bandwidth is not
        # measured again (0.14 s a factorisation of the 78 k-dof tangent, 15.6 s of the
        # 99 s of factorisations in the cProfile of newton.bordered_matrix's docstring)
        self._wide: list[tuple[np.ndarray, np.ndarray]] = []
        # the last banded pattern and its band layout: a path's tangents keep one
        # pattern, whose bandwidth and layout need not be measured per factorisation
        # (the Kirchhoff rod's 7 000 banded LUs of the fig3 protocol: 6.5 s of cProfile
        # time measuring bandwidths, 3 s checking canonical formats)
        self._band: tuple[KnownPattern, BandLayout] | None = None
        # the last banded pattern bordered by one row and column (a constrained
        # minimum's tangent on the Kirchhoff rod), and its layout
        self._bordered: tuple[KnownPattern, BorderedBandLayout] | None = None
        if method == "pardiso" or (method == "auto" and pardiso_available()):
            self._pardiso = PardisoLDLT()

    def factorize(self, matrix: sp.spmatrix) -> Factor:
        if self.profile is None:
            return self._factorize(matrix)
        with self.profile.timed("factorise"):
            factor = self._factorize(matrix)
        return replace(factor, solve=self.profile.wrap("back-substitute", factor.solve))

    def _factorize(self, matrix: sp.spmatrix) -> Factor:
        a = as_csr(matrix)
        if self.method == "auto" and self._band is not None and self._band[0].matches(a):
            # a pattern equal to a canonical one is canonical
            return banded_lu(a.data, self._band[1])
        if (self.method == "auto" and self._bordered is not None
                and self._bordered[0].matches(a)):
            return bordered_banded_lu(a, self._bordered[1], lambda: self._general(a))
        if self.method == "auto" and not self._known_wide(a):
            if not a.has_canonical_format:  # duplicates would be overwritten
                a = a.copy()
                a.sum_duplicates()
            kl, ku = half_bandwidths(a)
            if narrow(a.shape[0], kl, ku):
                layout = BandLayout.of(a, kl, ku)
                self._band = (KnownPattern(a), layout)
                return banded_lu(a.data, layout)
            bordered = BorderedBandLayout.of(a)
            if bordered is not None:
                self._bordered = (KnownPattern(a), bordered)
                return bordered_banded_lu(a, bordered, lambda: self._general(a))
            self._wide = [*self._wide[-1:], KnownPattern(a)]
        return self._general(a)

    def _general(self, a: sp.csr_matrix) -> Factor:
        """PARDISO's LDLᵀ when there is one and it factorises ``a`` unperturbed, else
        SuperLU."""
        if self._pardiso is not None:
            factor = self._pardiso.factorize(a)
            if factor is not None:
                return factor
            self.fallbacks += 1
        return _superlu(a)

    def _known_wide(self, a: sp.csr_matrix) -> bool:
        """Is ``a``'s pattern one of the last two found too wide for the banded LU?"""
        return any(p.matches(a) for p in self._wide)

    @property
    def counts(self) -> dict[str, int]:
        """PARDISO's analyses, numeric factorisations, refactorisations of evicted
        factors, perturbed-pivot refusals, and the matrices given to SuperLU instead."""
        if self._pardiso is None:
            return {}
        return {**self._pardiso.counts, "fallbacks": self.fallbacks}


def as_direct_solver(method: str | DirectSolver) -> DirectSolver:
    """``method`` itself if it is a DirectSolver, else a new one for the named method."""
    return method if isinstance(method, DirectSolver) else DirectSolver(method)


class PardisoLDLT:
    """MKL PARDISO, real symmetric indefinite (mtype −2, Bunch–Kaufman LDLᵀ of the upper
    triangle), with the analysis of each sparsity pattern kept and ``slots`` numeric
    factors of it alive at once (PARDISO's maxfct/mnum), so that a factor handed out
    earlier (the last state's, reused by the predictor) stays valid while Newton
    factorises new tangents. A factor whose slot has since been taken is refactorised
    when it is next used. No iterative refinement (iparm[7] = 0): the factor is exact
    unless pivots were perturbed, and then ``factorize`` returns None (the caller falls
    back to SuperLU).
    """

    PATTERNS = 2  # H_ff and the bordered matrix of a constrained minimum

    def __init__(self, slots: int = 3):
        pypardiso = _import_pypardiso()
        self._pypardiso = pypardiso
        self.slots = slots
        self._patterns: list[_PardisoPattern] = []
        self.counts = {"analyses": 0, "factorisations": 0, "refactorisations": 0,
                       "perturbed": 0}

    def factorize(self, a: sp.csr_matrix) -> Factor | None:
        if not a.has_canonical_format:
            a = a.copy()
            a.sum_duplicates()
        pattern = next((p for p in self._patterns if p.matches(a)), None)
        if pattern is None:
            if not _full_diagonal(a):  # PARDISO's symmetric types need every a_ii stored
                return None
            if not _symmetric(a):  # the upper triangle alone would be solved wrongly
                return None
            pattern = _PardisoPattern(self._pypardiso, a, self.slots, self.counts)
            self._patterns.insert(0, pattern)
            for old in self._patterns[self.PATTERNS:]:
                old.release()
            del self._patterns[self.PATTERNS:]
        return pattern.factorize(gather(a.data, pattern.upper,
                                        pattern.buffers.empty(pattern.upper.size)))


def _symmetric(a: sp.csr_matrix) -> bool:
    """Symmetric to round-off (checked on a pattern's first matrix: the tangents of a
    path keep their symmetry, while a caller's nonsymmetric matrix keeps its pattern
    out of PARDISO's symmetric solver)."""
    scale = float(np.abs(a.data).max(initial=0.0))
    return float(abs(a - a.T).max()) <= 1e-10 * scale


def _full_diagonal(a: sp.csr_matrix) -> bool:
    rows = row_of_entries(a)
    return int(np.count_nonzero(a.indices == rows)) == a.shape[0]


class _PardisoPattern:
    """One sparsity pattern's PARDISO handle: the analysis and ``slots`` numeric factors."""

    def __init__(self, pypardiso, a: sp.csr_matrix, slots: int, counts: dict):
        self.shape = a.shape
        self.pattern = KnownPattern(a)
        rows = row_of_entries(a)
        self.upper = np.flatnonzero(a.indices >= rows)
        # the upper triangles factorised (the slots' and the live factors' data), reused
        # once no factor holds them (solver.buffers)
        self.buffers = BufferPool(keep=slots + 2)
        upper = sp.csr_matrix((a.data[self.upper], a.indices[self.upper],
                               np.concatenate([[0], np.cumsum(np.bincount(
                                   rows[self.upper], minlength=a.shape[0]))])),
                              shape=a.shape)
        self.ia = (upper.indptr + 1).astype(np.int32)  # PARDISO's one-based CSR
        self.ja = (upper.indices + 1).astype(np.int32)
        self.counts = counts
        self._handle = pypardiso.PyPardisoSolver(mtype=-2)
        self._call = self._handle._mkl_pardiso
        self.iparm = np.zeros(64, dtype=np.int32)
        self.iparm[0] = 1  # the values below, not PARDISO's defaults
        self.iparm[1] = 2  # METIS nested dissection
        self.iparm[7] = 0  # no iterative refinement
        self.iparm[9] = 8  # pivot perturbation 1e-8 (the symmetric default), detected below
        diagonal = upper.diagonal()
        if np.any(diagonal == 0.0):
            # a saddle-point matrix (the bordered tangent's zero corner): symmetric
            # weighted matching and scaling pair the zero pivot with its row before the
            # factorisation, where pivoting within supernodes alone may meet it first
            self.iparm[10] = 1
            self.iparm[12] = 1
        self.iparm[34] = 0  # one-based indices
        self.maxfct = slots
        self._owner = [None] * slots  # the data array factorised in each slot
        self._clock = [0] * slots
        self._tick = 0
        self._run(11, 1, upper.data)
        self.counts["analyses"] += 1

    def matches(self, a: sp.csr_matrix) -> bool:
        return a.shape == self.shape and self.pattern.matches(a)

    def _run(self, phase: int, mnum: int, data: np.ndarray, b: np.ndarray | None = None):
        n = self.shape[0]
        b = np.zeros((n, 1)) if b is None else np.asfortranarray(b, dtype=float)
        x = np.zeros_like(b)
        error = ctypes.c_int32(0)
        i32 = ctypes.POINTER(ctypes.c_int32)
        f64 = ctypes.POINTER(ctypes.c_double)
        data = np.ascontiguousarray(data, dtype=float)
        self._call(self._handle.pt.ctypes.data_as(ctypes.POINTER(self._handle._pt_type[0])),
                   ctypes.byref(ctypes.c_int32(self.maxfct)), ctypes.byref(ctypes.c_int32(mnum)),
                   ctypes.byref(ctypes.c_int32(-2)), ctypes.byref(ctypes.c_int32(phase)),
                   ctypes.byref(ctypes.c_int32(n)), data.ctypes.data_as(f64),
                   self.ia.ctypes.data_as(i32), self.ja.ctypes.data_as(i32),
                   self._handle.perm.ctypes.data_as(i32),
                   ctypes.byref(ctypes.c_int32(b.shape[1] if b.ndim == 2 else 1)),
                   self.iparm.ctypes.data_as(i32), ctypes.byref(ctypes.c_int32(0)),
                   b.ctypes.data_as(f64), x.ctypes.data_as(f64), ctypes.byref(error))
        if error.value != 0:
            raise RuntimeError(f"PARDISO error {error.value} in phase {phase}")
        return x

    def _numeric(self, data: np.ndarray) -> tuple[int, bool]:
        """Factorise ``data`` into the least recently used slot: (slot, clean)."""
        slot = int(np.argmin(self._clock))
        self._run(22, slot + 1, data)
        self._owner[slot] = data
        self._tick += 1
        self._clock[slot] = self._tick
        return slot, int(self.iparm[13]) == 0  # iparm[13]: perturbed pivots

    def factorize(self, data: np.ndarray) -> Factor | None:
        try:
            slot, clean = self._numeric(data)
        except RuntimeError:
            return None
        self.counts["factorisations"] += 1
        if not clean:
            self.counts["perturbed"] += 1
            self._owner[slot] = None
            return None
        held = {"slot": slot}

        def solve(b: np.ndarray) -> np.ndarray:
            if self._owner[held["slot"]] is not data:  # the slot went to a later factor
                held["slot"], _ = self._numeric(data)
                self.counts["refactorisations"] += 1
            self._tick += 1
            self._clock[held["slot"]] = self._tick
            rhs = np.asarray(b, dtype=float)
            x = self._run(33, held["slot"] + 1, data, rhs.reshape(rhs.shape[0], -1))
            return x.reshape(rhs.shape)

        # iparm[22]: the negative eigenvalues of the factorised matrix (PARDISO's
        # inertia for the symmetric indefinite types); a perturbed factor is refused above
        return Factor("pardiso-ldlt", solve, self.shape, int(self.iparm[22]))

    def release(self) -> None:
        """Free PARDISO's memory for this pattern (phase −1); idempotent."""
        if self._handle is None:
            return
        try:
            self._run(-1, 1, np.zeros(self.ja.size))
        except RuntimeError:
            pass
        self._handle = None

    def __del__(self):
        try:
            self.release()
        except Exception:  # at interpreter shutdown MKL may be gone already
            pass

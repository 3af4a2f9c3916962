"""LAPACK's banded factorisations for the Kirchhoff rod's tangents, and for those
tangents bordered by one row and column.

The rod's interleaved dofs give a tangent of half-bandwidth 10, which the banded
Cholesky or LU factorises in a fraction of a millisecond. The constrained minima of a
snap's relaxation (solver.constrained) solve the same tangent bordered by the critical
direction, [[H, d], [dᵀ, 0]]: one dense row and column, so no longer banded.
:func:`bordered_banded_lu` solves it by block elimination on H's banded factor, with
iterative refinement on the whole matrix, instead of a general sparse factorisation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg.lapack as lapack
import scipy.sparse as sp

from solver.factor import Factor

#: 'auto' factorises a matrix whose nonzeros lie within this many diagonals of the main
#: one with LAPACK's banded LU instead of SuperLU: the Kirchhoff rod's interleaved dofs
#: give a tangent of half-bandwidth 10, on which dgbtrf took 0.25–0.3 ms against
#: 1.2–1.9 ms for SuperLU (919 dofs, 9.5-coil rod); the FE rod's tangent is far wider.
BANDED_LIMIT = 32


def row_of_entries(a: sp.csr_matrix) -> np.ndarray:
    """The row of each stored entry of a CSR matrix, (nnz,)."""
    return np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))


def half_bandwidths(a: sp.csr_matrix) -> tuple[int, int]:
    """(kl, ku): the number of sub- and super-diagonals holding the nonzeros of ``a``."""
    return _offset_bandwidths(a.indices - row_of_entries(a))


def _offset_bandwidths(offset: np.ndarray) -> tuple[int, int]:
    """(kl, ku) of entries at column − row = ``offset``."""
    if offset.size == 0:
        return 0, 0
    return int(max(-offset.min(), 0)), int(max(offset.max(), 0))


def banded_factor(a: sp.csr_matrix, kl: int, ku: int) -> Factor:
    """LU with partial pivoting of a banded matrix (LAPACK dgbtrf/dgbtrs)."""
    if not a.has_canonical_format:  # duplicates would be overwritten, not summed
        a = a.copy()
        a.sum_duplicates()
    return banded_lu(a.data, BandLayout.of(a, kl, ku))


@dataclass(frozen=True)
class BandLayout:
    """Where a canonical CSR pattern's entries go in LAPACK's band storage: the matrix
    (2kl + ku + 1, n), entry (i, j) at row kl + ku + i − j, column j (``flat``: those
    positions in the flattened array, in the order of the CSR data). For a pattern
    that is its own transpose, also the upper triangle in symmetric band storage
    (ku + 1, n), entry (i ≤ j) at row ku + i − j (``upper``: which data, ``upper_flat``:
    where), and ``transpose``: the data's permutation to the transpose's order."""

    kl: int
    ku: int
    n: int
    flat: np.ndarray
    upper: np.ndarray | None = None
    upper_flat: np.ndarray | None = None
    transpose: np.ndarray | None = None

    @classmethod
    def of(cls, a: sp.csr_matrix, kl: int, ku: int) -> BandLayout:
        n = a.shape[0]
        rows = row_of_entries(a)
        flat = (kl + ku + rows - a.indices) * n + a.indices
        key = rows.astype(np.int64) * n + a.indices  # sorted: canonical CSR
        mirrored = a.indices.astype(np.int64) * n + rows
        where = np.minimum(np.searchsorted(key, mirrored), key.size - 1)
        if kl != ku or not np.array_equal(key[where], mirrored):
            return cls(kl, ku, n, flat)
        upper = np.flatnonzero(rows <= a.indices)
        upper_flat = (ku + rows[upper] - a.indices[upper]) * n + a.indices[upper]
        return cls(kl, ku, n, flat, upper, upper_flat, where)


def banded_lu(data: np.ndarray, layout: BandLayout) -> Factor:
    """The factor of the matrix whose CSR data are ``data`` on the pattern of ``layout``:
    Cholesky (LAPACK dpbtrf/dpbtrs) when it is symmetric positive definite, else LU with
    partial pivoting (dgbtrf/dgbtrs). Why Cholesky first: the Kirchhoff rod's tangents
    are symmetric and, along its stable branches, definite, and on the paper's rod
    (2 729 free dofs, half-bandwidth 10) dpbtrf took 0.25 ms against dgbtrf's 0.50 ms
    and a solve 0.06 ms against 0.12 ms (best of 30, side by side); an indefinite or
    singular matrix costs one failed dpbtrf more and gets the LU as before.
    Plain assignment into the band (no duplicates): 0.46 ms against 1.1 ms for np.add.at
    on that rod, of a 2.4 ms factorisation."""
    kl, ku, n = layout.kl, layout.ku, layout.n
    if layout.upper is not None and np.array_equal(data, data[layout.transpose]):
        sb = np.zeros((ku + 1, n))
        sb.ravel()[layout.upper_flat] = data[layout.upper]
        c, info = lapack.dpbtrf(sb, overwrite_ab=1)
        if info == 0:
            def solve_cholesky(b: np.ndarray) -> np.ndarray:
                x, info_s = lapack.dpbtrs(c, np.asarray(b, dtype=float))
                if info_s != 0:
                    raise ValueError(f"dpbtrs: illegal argument {-info_s}")
                return x

            # a Cholesky that succeeds proves the matrix positive definite: no negative
            # pivots, the inertia the eigen-solvers' block start needs (stability.py)
            return Factor("banded-cholesky", solve_cholesky, (n, n), 0)
    ab = np.zeros((2 * kl + ku + 1, n))
    ab.ravel()[layout.flat] = data
    lu, piv, info = lapack.dgbtrf(ab, kl, ku, overwrite_ab=1)
    if info > 0:
        raise RuntimeError("Factor is exactly singular")
    if info < 0:
        raise ValueError(f"dgbtrf: illegal argument {-info}")

    def solve(b: np.ndarray) -> np.ndarray:
        x, info_s = lapack.dgbtrs(lu, kl, ku, np.asarray(b, dtype=float), piv)
        if info_s != 0:
            raise ValueError(f"dgbtrs: illegal argument {-info_s}")
        return x

    return Factor("banded", solve, (n, n))


def narrow(n: int, kl: int, ku: int) -> bool:
    """Is the banded LU the one for an n × n matrix of half-bandwidths kl, ku
    (BANDED_LIMIT)?"""
    return max(kl, ku) <= BANDED_LIMIT and n > 4 * (kl + ku + 1)


#: refinement steps of a bordered solve at most (each one matrix-vector product and
#: one elimination on the banded factor)
BORDERED_REFINEMENTS = 6

#: the backward error a bordered solve must reach, relative to |A|·|x| + |b| in the
#: max-norm; a solve that cannot is handed to the general factorisation
BORDERED_BACKWARD_ERROR = 1e-12


@dataclass(frozen=True)
class BorderedBandLayout:
    """Where the blocks of an arrowhead matrix [[A, c], [rᵀ, s]] lie in its canonical
    CSR data, A (m × m, m = n − 1) banded: ``lead`` is A's band layout, ``lead_take``
    the positions of A's entries, ``column_rows``/``column_take`` and
    ``row_columns``/``row_take`` those of c and r, ``corner_take`` that of s (−1 when
    it is not stored)."""

    lead: BandLayout
    lead_take: np.ndarray
    column_rows: np.ndarray
    column_take: np.ndarray
    row_columns: np.ndarray
    row_take: np.ndarray
    corner_take: int

    @classmethod
    def of(cls, a: sp.csr_matrix) -> BorderedBandLayout | None:
        """The layout of canonical ``a`` when its leading (n − 1) block is narrow (see
        :func:`narrow`), else None."""
        n = a.shape[0]
        m = n - 1
        if m < 1:
            return None
        if not _sampled_rows_narrow(a, m):
            return None
        rows = row_of_entries(a)
        cols = a.indices
        inner = (rows < m) & (cols < m)
        lead_take = np.flatnonzero(inner)
        # the bandwidth first, from the entries' offsets: a wide matrix (the FE tangent,
        # 13 M entries) is turned away without building its leading block
        kl, ku = _offset_bandwidths(cols[lead_take] - rows[lead_take])
        if not narrow(m, kl, ku):
            return None
        counts = np.bincount(rows[lead_take], minlength=m)
        lead = sp.csr_matrix((np.zeros(lead_take.size), cols[lead_take],
                              np.concatenate([[0], np.cumsum(counts)])), shape=(m, m))
        column = np.flatnonzero((cols == m) & (rows < m))
        row = np.flatnonzero((rows == m) & (cols < m))
        corner = np.flatnonzero((rows == m) & (cols == m))
        return cls(BandLayout.of(lead, kl, ku), lead_take, rows[column], column, cols[row],
                   row, int(corner[0]) if corner.size else -1)


def _sampled_rows_narrow(a: sp.csr_matrix, m: int, samples: int = 64) -> bool:
    """Do ``samples`` evenly spaced rows of ``a``'s leading m × m block lie within
    BANDED_LIMIT of the diagonal? A necessary condition, which turns a wide matrix away
    without a pass over all its entries (0.5 s on the 13 M entries of the FE tangent)."""
    for r in np.unique(np.linspace(0, m - 1, samples).astype(np.int64)):
        cols = a.indices[a.indptr[r]:a.indptr[r + 1]]
        cols = cols[cols < m]
        if cols.size and np.abs(cols - r).max() > BANDED_LIMIT:
            return False
    return True


def bordered_banded_lu(a: sp.csr_matrix, layout: BorderedBandLayout,
                       fallback: Callable[[], Factor]) -> Factor:
    """The factor of the arrowhead matrix ``a`` = [[A, c], [rᵀ, s]] (``layout``): A's
    banded factor (:func:`banded_lu`), w = A⁻¹c and the Schur complement s − rᵀw, so
    that a solve is two banded back-substitutions; then iterative refinement on ``a``
    itself until the backward error is below BORDERED_BACKWARD_ERROR.

    Why refinement: at a snap's critical point A is nearly singular along the very
    direction the border holds, so w and A⁻¹b are large and cancel in x, and plain
    block elimination loses digits in proportion to A's condition number (measured on
    the paper's rod, λ_min(A) from −1.3e-7 to 2.2e-5 N/mm); each refinement step
    regains them, since the bordered matrix itself is well conditioned. A solve that
    does not reach the bound in BORDERED_REFINEMENTS steps, an exactly singular A or a
    zero Schur complement hand the matrix to ``fallback()`` (called once, on first
    need), which factorises it in general."""
    data = a.data
    m = a.shape[0] - 1
    held: dict[str, Factor] = {}

    def general() -> Factor:
        if "factor" not in held:
            held["factor"] = fallback()
        return held["factor"]

    try:
        lead = banded_lu(data[layout.lead_take], layout.lead)
    except RuntimeError:  # A exactly singular
        return general()
    c = np.zeros(m)
    c[layout.column_rows] = data[layout.column_take]
    r = np.zeros(m)
    r[layout.row_columns] = data[layout.row_take]
    corner = float(data[layout.corner_take]) if layout.corner_take >= 0 else 0.0
    w = lead.solve(c)
    schur = corner - float(r @ w)
    if not (np.isfinite(schur) and np.all(np.isfinite(w))) or schur == 0.0:
        return general()
    magnitude = abs(a)

    def eliminate(b: np.ndarray) -> np.ndarray:
        y = lead.solve(b[:m])
        last = (b[m] - r @ y) / schur
        return np.concatenate([y - np.multiply.outer(w, last), last[None]]) if b.ndim == 2 \
            else np.concatenate([y - w * last, [last]])

    def solve(b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        x = eliminate(b)
        for refined in range(BORDERED_REFINEMENTS + 1):
            residual = b - a @ x
            scale = np.abs(magnitude @ np.abs(x)).max(initial=0.0) + np.abs(b).max(initial=0.0)
            if np.abs(residual).max(initial=0.0) <= BORDERED_BACKWARD_ERROR * scale:
                return x
            if refined < BORDERED_REFINEMENTS:
                x = x + eliminate(residual)
        return general().solve(b)

    return Factor("bordered-banded", solve, a.shape)

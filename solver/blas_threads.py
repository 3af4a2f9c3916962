"""numpy's and scipy's own BLAS (OpenBLAS) kept to one thread while a path is followed.

The solver's heavy parallel work is MKL PARDISO's (its OpenMP threads) and the numba
element kernel's (numba's threads). numpy's and scipy's OpenBLAS only ever sees vectors
and small dense blocks there (ARPACK's and the Ritz pass's orthogonalisations, the
predictor's products), but with more than one thread its idle threads keep spinning
after each call and take the cores from the next PARDISO solve or kernel call. On the
default-mesh fig3 rod (78 147 dofs, 2 cores, ``benchmarks/fe_unwind.py --frame``) a
back-substitution took 51 ms inside ARPACK and 72 ms in the predictor with OpenBLAS on
two threads, against 23 and 26 ms on one (23 ms on its own); over 8 steps a tangent
0.174 s against 0.135 s (docs/design-notes.md, "numpy's BLAS threads").
"""

from __future__ import annotations

from threadpoolctl import ThreadpoolController

__all__ = ["sequential_openblas"]


def sequential_openblas():
    """A context manager holding every OpenBLAS loaded so far to one thread (MKL's, which
    runs PARDISO, and numba's pool keep theirs); the previous limits come back on exit.
    Selected by the internal API: the libraries' names differ between builds of numpy
    and scipy (libopenblas, libscipy_openblas, libscipy_openblas64_)."""
    return ThreadpoolController().select(internal_api="openblas").limit(limits=1)

"""numpy's and scipy's own BLAS (OpenBLAS) kept to one thread while a path is followed.

The solver's heavy parallel work is MKL PARDISO's (its OpenMP threads) and the numba
element kernel's (numba's threads). numpy's and scipy's OpenBLAS only ever sees vectors
and small dense blocks there (ARPACK's and the Ritz pass's orthogonalisations, the
predictor's products), but with more than one thread its idle threads keep spinning
after each call and take the cores from the next PARDISO solve or kernel call. On the
default-mesh fig3 rod (78 147 dofs, 2 cores, ``benchmarks/fe_unwind.py --frame``) a
back-substitution took 52 ms inside ARPACK and 74 ms in the predictor with OpenBLAS on
two threads, against 23 and 22 ms on one, as long as on its own; a tangent 0.19 s
against 0.14 s.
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

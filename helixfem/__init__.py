"""helixfem: the clamped elastomer helix unwound through a travelling perversion.

The public Python API (helixfem.api): :func:`load_case` reads a case, :func:`run` runs
its stages into a case directory (or :func:`mesh`, :func:`solve`, :func:`kirchhoff`,
:func:`post` one at a time), and :func:`open_results` reads a directory's results back
as a :class:`Result`; :func:`run_sweep` runs a sweep file's variants on a dask cluster
and :func:`open_sweep` reads its outputs back as a :class:`SweepResult`. Bad input
raises :class:`CaseError`, naming the key; a case directory in use by another process
:class:`LockError` (a CaseError); a failed write (a full disk) :class:`WriteError` (an
OSError).
"""

from casemodel.case import Case, CaseError, load_case
from helixfem._version import __version__
from helixfem.api import (
    STAGES,
    LockError,
    SolveError,
    WriteError,
    kirchhoff,
    mesh,
    post,
    run,
    run_sweep,
    solve,
)
from helixfem.results import Result, open_results
from helixfem.sweep_results import SweepResult, open_sweep

__all__ = [
    "STAGES",
    "Case",
    "CaseError",
    "LockError",
    "Result",
    "SolveError",
    "SweepResult",
    "WriteError",
    "__version__",
    "kirchhoff",
    "load_case",
    "mesh",
    "open_results",
    "open_sweep",
    "post",
    "run",
    "run_sweep",
    "solve",
]

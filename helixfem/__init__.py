"""helixfem: the clamped elastomer helix unwound through a travelling perversion.

The public Python API (helixfem.api): :func:`load_case` reads a case, :func:`run` runs
its stages into a case directory (or :func:`mesh`, :func:`solve`, :func:`kirchhoff`,
:func:`post` one at a time), and :func:`open_results` reads a directory's results back
as a :class:`Result`. Bad input raises :class:`CaseError`, naming the key.
"""

from casemodel.case import Case, CaseError, load_case
from helixfem._version import __version__
from helixfem.api import STAGES, SolveError, kirchhoff, mesh, post, run, solve
from helixfem.results import Result, open_results

__all__ = [
    "STAGES",
    "Case",
    "CaseError",
    "Result",
    "SolveError",
    "__version__",
    "kirchhoff",
    "load_case",
    "mesh",
    "open_results",
    "post",
    "run",
    "solve",
]

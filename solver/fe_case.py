"""The FE rod of a case: solver.hyperelastic.FERod built from the case's [geometry],
[material] and [solver] tables."""

from __future__ import annotations

import os

__all__ = ["fe_rod", "kernel_threads"]


def kernel_threads(threads: int) -> int:
    """[solver] threads, with 0 meaning the cores this process may run on."""
    if threads > 0:
        return threads
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def fe_rod(case, rod_mesh):
    """The FE model of ``case`` (casemodel.Case) on ``rod_mesh`` (mesh.rodmesh.RodMesh):
    its quadrature order, element-kernel threads and the softest K/μ of a snap's
    descent from [solver]."""
    from solver.hyperelastic import FERod

    return FERod(rod_mesh, case.geometry, case.material, case.solver.quadrature_order,
                 threads=kernel_threads(case.solver.threads),
                 softest_bulk_ratio=case.solver.snap_softest_bulk_ratio)

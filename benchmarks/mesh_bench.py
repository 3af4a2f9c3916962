"""Timings of the mesher and of the mesh files (prints; asserts nothing).

    python benchmarks/mesh_bench.py            # the paper's rod at a few resolutions

Each line: resolution, counts, wall time of build_rod_mesh (best of 3), volume error
and minimum scaled Jacobian (mesh_summary), and for the default resolution the times
of write_mesh, read_rod_mesh and section_stations.
"""

from __future__ import annotations

import os
import tempfile
import time

from casemodel.case import Geometry, MeshSpec
from mesh.helix import build_rod_mesh
from mesh.io import read_rod_mesh, write_mesh
from mesh.quality import mesh_summary
from mesh.rodgeometry import rod_chirality, section_stations


def best_of(n, fn):
    """Best wall time over n calls (the 2 cores are shared: the best is the least
    disturbed), the CPU time of that call, and the result."""
    best, cpu, out = float("inf"), float("inf"), None
    for _ in range(n):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall = time.perf_counter() - t
        if wall < best:
            best, cpu = wall, time.process_time() - c
    return best, cpu, out


def main() -> None:
    paper = Geometry()  # R0 = 3.9, P0 = 4.7, d = 1.7, n0 = 9.5
    specs = {
        "default (hex27, 2x2 core, 1 ring, 24/coil)": MeshSpec(),
        "hex8 default section": MeshSpec(order=1),
        "hex27 4x4 core, 2 rings, 24/coil": MeshSpec(core_divisions=4, ring_divisions=2),
        "hex27 2x2 core, 1 ring, 48/coil": MeshSpec(elements_per_coil=48),
        "hex27 4x4 core, 2 rings, 48/coil": MeshSpec(core_divisions=4, ring_divisions=2,
                                                       elements_per_coil=48),
    }
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"paper's rod: R0={paper.radius} P0={paper.pitch} d={paper.thickness} "
          f"n0={paper.coils}, L={paper.length:.3f} mm")
    for name, spec in specs.items():
        t, cpu, m = best_of(3, lambda spec=spec: build_rod_mesh(paper, spec))
        q = mesh_summary(m, paper)
        print(f"{name:44s} nodes {q['nodes']:7d} elements {q['elements']:6d} "
              f"dofs {q['dofs']:7d}  build {t:6.3f} s (cpu {cpu:6.3f} s)  "
              f"volume err {q['volume_relative_error']:+.2e}"
              f"  min scaled J (gauss/nodes) {q['min_scaled_jacobian_gauss']:.3f}/"
              f"{q['min_scaled_jacobian_nodes']:.3f}")
    m = build_rod_mesh(paper, MeshSpec())
    with tempfile.TemporaryDirectory() as tmp:
        write_mesh(m, tmp, paper, MeshSpec())  # first call imports vtk (~1 s)
        tw, _, _ = best_of(3, lambda: write_mesh(m, tmp, paper, MeshSpec()))
        tr, _, _ = best_of(3, lambda: read_rod_mesh(tmp))
    ts, _, st = best_of(3, lambda: section_stations(m))
    tc, _, _ = best_of(3, lambda: rod_chirality(m, m.points, paper.chirality, st))
    print(f"default resolution: write_mesh {tw:.3f} s, read_rod_mesh {tr:.3f} s, "
          f"section_stations {ts:.3f} s, rod_chirality (with stations) {tc * 1e3:.1f} ms")


if __name__ == "__main__":
    main()

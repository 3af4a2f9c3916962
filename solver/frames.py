"""VTU frames of the deformed rod and the PVD collection ParaView plays as a time series.

Each frame is the reference mesh (quadratic cells as VTK_TRIQUADRATIC_HEXAHEDRON) with
point data ``displacement`` (mm; use ParaView's Warp By Vector, scale 1), ``arclength``
(mm), ``handedness`` (+1 natural, −1 inverted), cell data from the model's ``fields``
(J, stresses), and field data ``n``, ``z``, ``torque``, ``tension``, ``step``, ``alpha``
so the state of each frame is readable in ParaView's spreadsheet. meshio does not write
VTU field data, so frames are written through VTK (pyvista).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from solver.output import atomic_write_bytes, vtu_bytes, write_pvd


class FrameWriter:
    """Writes results/solution_NNNNN.vtu and keeps results/solution.pvd listing them."""

    def __init__(self, results: Path, rod_mesh, model, stem: str = "solution"):
        import pyvista as pv

        from mesh.io import skfem_to_vtk_order
        from mesh.rodgeometry import node_handedness

        self.results = Path(results)
        self.stem = stem
        self.model = model
        self.rod_mesh = rod_mesh
        self._node_handedness = node_handedness
        cell_type = pv.CellType.TRIQUADRATIC_HEXAHEDRON if rod_mesh.order == 2 \
            else pv.CellType.HEXAHEDRON
        cells = np.asarray(rod_mesh.cells)[:, skfem_to_vtk_order(rod_mesh.order)]
        self.grid = pv.UnstructuredGrid({cell_type: cells},
                                        np.asarray(rod_mesh.points, dtype=float))
        self.grid.point_data["arclength"] = np.asarray(rod_mesh.arclength, dtype=float)
        self.frames: list[tuple[float, str]] = []

    @property
    def count(self) -> int:
        return len(self.frames)

    def resume(self, frames: list[tuple[float, str]]) -> None:
        """Continue after the frames of a checkpoint (later ones are rewritten)."""
        self.frames = list(frames)
        write_pvd(self.results / f"{self.stem}.pvd", self.frames)

    def write(self, record, chirality) -> Path:
        x = np.asarray(record.x, dtype=float)
        grid = self.grid.copy(deep=False)
        grid.point_data["handedness"] = self._node_handedness(self.rod_mesh, chirality)
        fields = self.model.fields(x)
        for name, values in fields["point"].items():
            grid.point_data[name] = np.asarray(values)
        for name, values in fields["cell"].items():
            grid.cell_data[name] = np.asarray(values)
        for name, value in (("step", record.step), ("n", record.n), ("z", record.z),
                            ("torque", record.loads.torque), ("tension", record.loads.tension),
                            ("energy", record.energy), ("alpha", chirality.alpha)):
            grid.field_data[name] = np.array([value], dtype=float)
        name = f"{self.stem}_{record.step:05d}.vtu"
        path = self.results / name
        # no VTK file writer (see vtu_bytes); not fsynced, as the frames never were: a
        # kill leaves the old or the new frame, a crash of the machine may lose it
        atomic_write_bytes(path, vtu_bytes(grid), durable=False)
        self.frames.append((float(record.step), name))
        write_pvd(self.results / f"{self.stem}.pvd", self.frames)
        return path

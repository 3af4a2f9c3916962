"""The solver's PVD/VTU time series as ParaView reads it (VTK's own XML readers).

Frames are written by solver/frames.py for a small quadratic FE rod at two states; the
test reads them back with vtkXMLUnstructuredGridReader (what ParaView's VTU reader is)
and pyvista's PVD reader (which parses the collection and hands each file to that
reader), and checks the cell type, the node order (VTK's interpolation of each cell at
parametric points against scikit-fem's), and the field data n, z, M, T.
"""

import numpy as np
import pytest

from casemodel.case import case_from_dict
from mesh.helix import build_rod_mesh
from solver.frames import FrameWriter
from solver.hyperelastic import FERod
from solver.model import Loads
from solver.path import StepRecord

VTK_TRIQUADRATIC_HEXAHEDRON = 29


@pytest.fixture(scope="module")
def series(tmp_path_factory):
    out = tmp_path_factory.mktemp("pvd")
    case = case_from_dict({"geometry": {"coils": 1.0},
                           "mesh": {"core_divisions": 1, "ring_divisions": 1,
                                    "elements_per_coil": 6}})
    rod_mesh = build_rod_mesh(case.geometry, case.mesh)
    model = FERod(rod_mesh, case.geometry, case.material)
    writer = FrameWriter(out, rod_mesh, model)
    states = []
    for step, stretch in ((0, 0.0), (3, 0.2)):
        x = np.zeros_like(rod_mesh.points)
        x[:, 2] = stretch * rod_mesh.points[:, 2]  # lift proportional to height
        x = x.ravel()
        loads = Loads(torque=-0.01 * step, tension=0.05 * step, torque_bottom=0.01 * step,
                      tension_bottom=-0.05 * step)
        rec = StepRecord(step=step, stage=0, n=1.0 - 0.1 * step, z=14.1 + step, x=x,
                         energy=model.energy(x), loads=loads, iterations=0,
                         min_eigenvalue=np.nan)
        writer.write(rec, model.chirality(x))
        states.append(rec)
    return out, rod_mesh, states


def _read_vtu(path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    fields = {grid.GetFieldData().GetArrayName(i):
              vtk_to_numpy(grid.GetFieldData().GetArray(i))
              for i in range(grid.GetFieldData().GetNumberOfArrays())}
    points = {grid.GetPointData().GetArrayName(i):
              vtk_to_numpy(grid.GetPointData().GetArray(i))
              for i in range(grid.GetPointData().GetNumberOfArrays())}
    return grid, fields, points


def test_frames_carry_quadratic_cells_and_the_state_as_field_data(series):
    out, rod_mesh, states = series
    for rec in states:
        grid, fields, points = _read_vtu(out / f"solution_{rec.step:05d}.vtu")
        assert grid.GetNumberOfCells() == rod_mesh.n_elements
        types = {grid.GetCellType(i) for i in range(grid.GetNumberOfCells())}
        assert types == {VTK_TRIQUADRATIC_HEXAHEDRON}
        for name, value in (("n", rec.n), ("z", rec.z), ("torque", rec.loads.torque),
                            ("tension", rec.loads.tension), ("step", rec.step)):
            assert fields[name] == pytest.approx([value], rel=1e-15, abs=1e-300)
        assert points["displacement"] == pytest.approx(rec.x.reshape(-1, 3), abs=0)
        assert set(np.unique(points["handedness"])) <= {-1, 0, 1}


def test_vtk_interpolates_each_cell_as_the_fe_element(series):
    # VTK's triquadratic hexahedron evaluated at parametric points must land where the
    # scikit-fem element puts them: a wrong node order moves or inverts the cell.
    import skfem
    from vtkmodules.vtkCommonCore import reference

    out, rod_mesh, _ = series
    grid, _, _ = _read_vtu(out / "solution_00000.vtu")
    element = skfem.ElementHex2()
    ref = np.array([[0.5, 0.5, 0.5], [0.2, 0.7, 0.1], [0.9, 0.3, 0.6]])
    phi = np.stack([element.lbasis(ref.T, a)[0] for a in range(27)], axis=1)  # (3, 27)
    expected = np.einsum("pa,eai->epi", phi, rod_mesh.points[rod_mesh.cells])
    weights = np.zeros(27)
    sub = reference(0)
    for e in range(grid.GetNumberOfCells()):
        cell = grid.GetCell(e)
        for k, pc in enumerate(ref):
            xyz = [0.0, 0.0, 0.0]
            cell.EvaluateLocation(sub, list(pc), xyz, weights)
            assert xyz == pytest.approx(expected[e, k], abs=1e-10)


def test_pvd_collection_lists_the_frames_in_step_order(series):
    import pyvista as pv

    out, rod_mesh, states = series
    reader = pv.get_reader(str(out / "solution.pvd"))
    assert list(reader.time_values) == [float(r.step) for r in states]
    reader.set_active_time_value(3.0)
    mesh = reader.read()[0]
    assert mesh.n_cells == rod_mesh.n_elements
    assert float(mesh.field_data["tension"][0]) == pytest.approx(states[1].loads.tension)


def test_the_fast_frame_reader_returns_what_vtk_reads(series, tmp_path):
    """post reads every frame's displacement with solver.output's own VTU reader; it
    must give VTK's arrays bit for bit, and refuse (ValueError, so that post falls back
    to meshio) a layout it does not decode."""
    import meshio

    from solver.output import read_vtu_point_arrays

    out, rod_mesh, _ = series
    frames = sorted(out.glob("*.vtu"))
    assert len(frames) == 2
    for path in frames:
        grid, _, points = _read_vtu(path)
        from vtkmodules.util.numpy_support import vtk_to_numpy

        fast = read_vtu_point_arrays(path, ("Points", "displacement", "arclength",
                                            "handedness"))
        assert np.array_equal(fast["Points"], vtk_to_numpy(grid.GetPoints().GetData()))
        for name in ("displacement", "arclength", "handedness"):
            assert fast[name].dtype == points[name].dtype
            assert np.array_equal(fast[name], points[name])
    assert np.abs(fast["displacement"]).max() > 0  # the stretched state, not zeros
    ascii_frame = tmp_path / "ascii.vtu"
    meshio.write(ascii_frame, meshio.read(frames[0]), binary=False)
    with pytest.raises(ValueError):
        read_vtu_point_arrays(ascii_frame, ("displacement",))

"""The helical-rod mesher (mesh/helix.py), its quality summary and its files (mesh/io.py).

The geometry is checked against the analytic helix written out here independently of
mesh/tube.py: r(θ) = (R cos θ, χ R sin θ, c θ), tangent r'/|r'|. Meshes are short
(1.5–2.5 coils) and coarse so that the whole file runs in seconds.
"""

import math
from pathlib import Path

import gmsh
import numpy as np
import pytest
import skfem
from scipy.spatial import cKDTree
from skfem.mapping import MappingIsoparametric

from casemodel.case import CaseError, Geometry, MeshSpec
from mesh.gmsh_session import gmsh_model
from mesh.helix import build_rod_mesh, to_skfem
from mesh.io import (
    JSON_NAME,
    MSH_NAME,
    VTU_NAME,
    ensure_mesh,
    mesh_matches,
    read_rod_mesh,
    write_mesh,
)
from mesh.quality import mesh_summary
from mesh.rodgeometry import section_centerline

RIGHT = Geometry(radius=3.9, pitch=4.7, thickness=1.7, coils=2.5)
LEFT = Geometry(radius=3.9, pitch=4.7, thickness=1.7, coils=-2.5)
STRAIGHT = Geometry(radius=0.0, pitch=4.7, thickness=1.7, coils=1.5)
COARSE = MeshSpec(elements_per_coil=12)
SPECS = [COARSE, MeshSpec(order=1, elements_per_coil=12)]


def helix_point(g: Geometry, s: np.ndarray) -> np.ndarray:
    """Analytic centerline point at arclength s (docs/outputs.md)."""
    if g.straight:
        return np.stack([0 * s, 0 * s, s], axis=1)
    th = s / math.hypot(g.radius, g.c)
    return np.stack([g.radius * np.cos(th), g.chirality * g.radius * np.sin(th), g.c * th], 1)


def helix_tangent(g: Geometry, s: np.ndarray) -> np.ndarray:
    if g.straight:
        return np.tile([0.0, 0.0, 1.0], (len(s), 1))
    ell = math.hypot(g.radius, g.c)
    th = s / ell
    return np.stack([-g.radius * np.sin(th), g.chirality * g.radius * np.cos(th),
                     g.c + 0 * th], 1) / ell


_cache = {}


def mesh_of(g, spec):
    key = (g, spec)
    if key not in _cache:
        _cache[key] = build_rod_mesh(g, spec)
    return _cache[key]


# ---------------------------------------------------------------------------- geometry

@pytest.mark.parametrize("g", [RIGHT, LEFT, STRAIGHT], ids=["right", "left", "straight"])
@pytest.mark.parametrize("spec", SPECS + [MeshSpec(ring_divisions=3, elements_per_coil=12)],
                         ids=["hex27", "hex8", "hex27-k3"])
def test_nodes_on_the_exact_tube(g, spec):
    """Every node, vertex or high-order, is at r(s) + u N + v B: in the normal plane of
    the helix at its arclength, at distance |(u, v)| from the centerline, with the
    lateral nodes exactly on the circle. Tolerance 1e-12·L: rounding only — a node
    misplaced by gmsh's setOrder(2) is off by ~1e-2 mm."""
    m = mesh_of(g, spec)
    tol = 1e-12 * g.length
    rel = m.points - helix_point(g, m.arclength)
    assert np.abs(np.einsum("ij,ij->i", rel, helix_tangent(g, m.arclength))).max() < tol
    assert np.abs(np.linalg.norm(rel, axis=1) - np.linalg.norm(m.section, axis=1)).max() < tol
    lat = m.groups["lateral"]
    assert np.abs(np.linalg.norm(rel[lat], axis=1) - g.thickness / 2).max() < tol
    inner = np.setdiff1d(np.arange(m.n_nodes), lat)
    assert np.linalg.norm(m.section[inner], axis=1).max() < g.thickness / 2 * (1 - 1e-6)
    assert m.arclength.min() == 0.0 and m.arclength.max() == g.length


@pytest.mark.parametrize("g", [RIGHT, LEFT, STRAIGHT], ids=["right", "left", "straight"])
@pytest.mark.parametrize("spec", SPECS, ids=["hex27", "hex8"])
def test_centerline_is_the_analytic_helix(g, spec):
    """Section centroids (area-weighted, mesh/rodgeometry.py) lie on the analytic helix.
    The O-grid is symmetric under u → −u and v → −v, so ∫u dA = ∫v dA = 0 on the
    discrete section and the centroid is r(s) exactly; 1e-12·L allows rounding only."""
    m = mesh_of(g, spec)
    s, c = section_centerline(m, m.points)
    assert np.abs(c - helix_point(g, s)).max() < 1e-12 * g.length
    layers = round(spec.elements_per_coil * abs(g.coils))
    assert len(s) == spec.order * layers + 1
    assert np.all(np.diff(s) > 0)


@pytest.mark.parametrize("g", [RIGHT, LEFT, STRAIGHT], ids=["right", "left", "straight"])
def test_end_faces_are_perpendicular_to_the_tangent(g):
    """The best-fit plane of each end face has the helix tangent as its normal (to
    rounding, 1e-12) and passes through the end point of the centerline."""
    m = mesh_of(g, COARSE)
    for group, s in (("bottom", 0.0), ("top", g.length)):
        x = m.points[m.groups[group]]
        _, _, vt = np.linalg.svd(x - x.mean(axis=0))
        normal = vt[-1]
        t = helix_tangent(g, np.array([s]))[0]
        assert abs(abs(normal @ t) - 1) < 1e-12
        assert np.abs((x - helix_point(g, np.array([s]))[0]) @ t).max() < 1e-12 * g.length
        assert np.all(m.arclength[m.groups[group]] == s)


def test_left_handed_mesh_is_the_mirror_image():
    """n0 < 0 is the mirror y → −y of n0 > 0 (docs/outputs.md): same node set mirrored,
    same arclengths, section coordinates (u, v) → (u, −v) (B is a pseudo-vector)."""
    r, l_ = mesh_of(RIGHT, COARSE), mesh_of(LEFT, COARSE)
    mirrored = r.points * [1, -1, 1]
    dist, idx = cKDTree(mirrored).query(l_.points)
    assert dist.max() < 1e-12 * RIGHT.length
    assert np.allclose(l_.arclength, r.arclength[idx], rtol=0, atol=1e-12 * RIGHT.length)
    assert np.allclose(l_.section, r.section[idx] * [1, -1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("spec", SPECS, ids=["hex27", "hex8"])
def test_counts_of_the_swept_o_grid(spec):
    """Structured counts: per layer m² + 4mk elements; per station (order·m + 1)² core
    nodes + 4·order·m·order·k ring nodes; 9.5 coils give 9 whole extrusions and a half
    one of round(epc/2) layers."""
    g = Geometry(coils=9.5)
    sp = MeshSpec(order=spec.order, elements_per_coil=6, core_divisions=2, ring_divisions=2)
    m = build_rod_mesh(g, sp)
    layers = 9 * 6 + 3
    mm, k, o = 2, 2, spec.order
    assert m.n_elements == layers * (mm * mm + 4 * mm * k)
    per_station = (o * mm + 1) ** 2 + 4 * (o * mm) * (o * k)
    assert m.n_nodes == (o * layers + 1) * per_station
    assert m.cells.shape == (m.n_elements, 27 if o == 2 else 8)
    assert len(m.groups["bottom"]) == len(m.groups["top"]) == per_station
    assert len(m.groups["lateral"]) == (o * layers + 1) * 4 * o * mm


# ---------------------------------------------------------------------------- skfem order

@pytest.mark.parametrize("spec", SPECS, ids=["hex27", "hex8"])
def test_skfem_mesh_has_the_rodmesh_numbering_and_order(spec):
    """to_skfem keeps the RodMesh's node numbering, and cells[:, j] is the node at
    scikit-fem's reference point ElementHex*.doflocs[j] (the reference map sends it there)."""
    m = mesh_of(RIGHT, spec)
    sk = to_skfem(m)
    assert np.array_equal(sk.doflocs.T, m.points)
    elem = skfem.ElementHex2() if spec.order == 2 else skfem.ElementHex1()
    assert np.array_equal(sk.dofs.element_dofs.T, m.cells)
    mapping = MappingIsoparametric(sk, elem)
    mapped = mapping.F(np.ascontiguousarray(elem.doflocs.T))  # (3, E, nloc)
    assert np.abs(mapped.transpose(1, 2, 0) - m.points[m.cells]).max() < 1e-12 * RIGHT.length


@pytest.mark.parametrize("g", [RIGHT, LEFT, STRAIGHT], ids=["right", "left", "straight"])
@pytest.mark.parametrize("spec", [
    COARSE, MeshSpec(order=1, elements_per_coil=12),
    MeshSpec(core_divisions=1, ring_divisions=3, elements_per_coil=5, core_fraction=0.3),
    MeshSpec(core_divisions=3, ring_divisions=1, elements_per_coil=7, core_fraction=0.6),
], ids=["hex27", "hex8", "m1k3", "m3k1"])
def test_jacobians_positive_at_every_quadrature_point(g, spec):
    """det J > 0 at all 3×3×3 (hex27) / 2×2×2 (hex8) Gauss points and at every node of
    every element; the scaled Jacobian stays above 0.5 (measured ≥ 0.70 at the default
    resolution: only the corners of the core block are distorted, by the O-grid)."""
    m = build_rod_mesh(g, spec)
    q = mesh_summary(m, g)
    assert q["min_jacobian_sign"] == 1
    assert q["min_det_jacobian_gauss"] > 0
    assert q["min_scaled_jacobian_gauss"] > 0.5
    assert q["min_scaled_jacobian_nodes"] > 0.5
    assert q["dofs"] == 3 * m.n_nodes


# ---------------------------------------------------------------------------- volume

@pytest.mark.parametrize("g", [RIGHT, LEFT, STRAIGHT], ids=["right", "left", "straight"])
def test_quadratic_volume_is_exact_to_1e_3(g):
    """Volume π d²/4 · L (Pappus) to 1e-3 with hex27 at the default section (2×2 core,
    one ring: the circle is 8 quadratic arcs; measured −7.9e-4, the same for the straight
    rod: the error is the section's, the helix itself is exact)."""
    q = mesh_summary(mesh_of(g, COARSE), g)
    assert abs(q["volume_relative_error"]) < 1e-3
    assert q["volume"] < q["exact_volume"]  # isoparametric arcs lie inside the circle


def test_volume_converges_at_the_orders_of_the_elements():
    """Refining the section by 2 divides the volume error by ~2^4 for hex27 (quadratic
    arcs) and by ~2^2 for hex8 (chords). Measured ratios 13.3 and 4.1 on this rod; the
    bounds (8 and 3) leave room for the pre-asymptotic range. The linear mesh's error at
    the default section is about −11 % (an octagon: 2√2/π − 1 = −10 %, plus the chords
    along the helix)."""
    g = Geometry(radius=3.9, pitch=4.7, thickness=1.7, coils=1.0)
    err = {}
    for order in (1, 2):
        for m_ in (2, 4):
            spec = MeshSpec(order=order, core_divisions=m_, ring_divisions=m_ // 2,
                            elements_per_coil=12 * m_)
            err[order, m_] = mesh_summary(build_rod_mesh(g, spec), g)["volume_relative_error"]
    assert err[2, 4] < 0 and err[2, 2] / err[2, 4] > 8
    assert err[1, 4] < 0 and err[1, 2] / err[1, 4] > 3
    assert -0.12 < err[1, 2] < -0.09


# ---------------------------------------------------------------------------- bad input

def test_invalid_geometry_and_core_fraction_raise_case_errors():
    with pytest.raises(CaseError, match="core_fraction"):
        build_rod_mesh(RIGHT, MeshSpec(core_fraction=0.75))
    with pytest.raises(CaseError, match="elements_per_coil"):
        build_rod_mesh(RIGHT, MeshSpec(elements_per_coil=2))
    build_rod_mesh(STRAIGHT, MeshSpec(elements_per_coil=1))  # one element per pitch is fine
    with pytest.raises(CaseError, match="thickness"):
        build_rod_mesh(Geometry(radius=0.8, thickness=1.7, coils=1.0), COARSE)


# ---------------------------------------------------------------------------- files

@pytest.mark.parametrize("spec", SPECS, ids=["hex27", "hex8"])
def test_write_read_round_trip(tmp_path, spec):
    m = mesh_of(LEFT, spec)
    write_mesh(m, tmp_path, LEFT, spec)
    r = read_rod_mesh(tmp_path)
    assert r.order == m.order
    assert np.array_equal(r.cells, m.cells)
    # the VTU is binary: exact; the .msh (ASCII, 16 digits) is checked against it on read
    assert np.array_equal(r.points, m.points)
    assert np.array_equal(r.arclength, m.arclength)
    assert np.array_equal(r.section, m.section)
    for name, nodes in m.groups.items():
        assert np.array_equal(r.groups[name], np.sort(nodes)), name
    assert mesh_matches(tmp_path, LEFT, spec)


def test_mesh_matches_detects_another_case_and_edited_files(tmp_path):
    m = mesh_of(RIGHT, COARSE)
    write_mesh(m, tmp_path, RIGHT, COARSE)
    assert mesh_matches(tmp_path, RIGHT, COARSE)
    assert not mesh_matches(tmp_path, LEFT, COARSE)
    assert not mesh_matches(tmp_path, RIGHT, MeshSpec(elements_per_coil=13))
    assert not mesh_matches(tmp_path / "nowhere", RIGHT, COARSE)
    with open(tmp_path / VTU_NAME, "ab") as f:
        f.write(b"\n")
    assert not mesh_matches(tmp_path, RIGHT, COARSE)
    # ensure_mesh rebuilds what no longer matches, then reads it back
    again = ensure_mesh(tmp_path, RIGHT, COARSE)
    assert mesh_matches(tmp_path, RIGHT, COARSE)
    assert np.array_equal(again.points, m.points)


def test_missing_or_corrupt_files_raise_case_errors_naming_the_file(tmp_path):
    with pytest.raises(CaseError, match=MSH_NAME):
        read_rod_mesh(tmp_path)
    write_mesh(mesh_of(RIGHT, COARSE), tmp_path, RIGHT, COARSE)
    (tmp_path / VTU_NAME).write_text("<VTKFile> truncated", encoding="utf-8")
    with pytest.raises(CaseError, match=VTU_NAME):
        read_rod_mesh(tmp_path)
    (tmp_path / MSH_NAME).write_text("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n9 9\n")
    with pytest.raises(CaseError, match=MSH_NAME):
        read_rod_mesh(tmp_path)
    (tmp_path / JSON_NAME).write_text("{not json")
    assert not mesh_matches(tmp_path, RIGHT, COARSE)


def _gauss(n):
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1) / 2, w / 2


@pytest.mark.parametrize("spec", SPECS, ids=["hex27", "hex8"])
def test_vtu_opens_in_vtk_with_positive_cells(tmp_path, spec):
    """VTK's XML reader sees cell type 29 (12 for hex8), and VTK's own shape functions
    (vtkTriQuadraticHexahedron.InterpolationDerivs) on the file's node order give det J > 0
    at every Gauss point and the same volume as scikit-fem's map (1e-12: same
    polynomial map, only if the node orders correspond)."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    m = mesh_of(RIGHT, spec)
    write_mesh(m, tmp_path, RIGHT, spec)
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tmp_path / VTU_NAME))
    reader.Update()
    grid = reader.GetOutput()
    assert grid.GetNumberOfCells() == m.n_elements
    types = vtk_to_numpy(grid.GetCellTypes())
    cell = vtk.vtkTriQuadraticHexahedron() if spec.order == 2 else vtk.vtkHexahedron()
    assert set(types) == {29 if spec.order == 2 else 12}
    nloc = cell.GetNumberOfPoints()
    conn = vtk_to_numpy(grid.GetCells().GetConnectivityArray()).reshape(-1, nloc)
    pts = vtk_to_numpy(grid.GetPoints().GetData())
    for name in ("arclength", "section_u", "section_v"):
        assert grid.GetPointData().HasArray(name)
    xg, wg = _gauss(3 if spec.order == 2 else 2)
    volume_per_cell = np.zeros(len(conn))
    min_det = np.inf
    for a, wa in zip(xg, wg, strict=True):
        for b, wb in zip(xg, wg, strict=True):
            for c, wc in zip(xg, wg, strict=True):
                derivs = [0.0] * (3 * nloc)
                cell.InterpolationDerivs([a, b, c], derivs)
                dn = np.array(derivs).reshape(3, nloc)  # dN_k/dr_i
                jac = np.einsum("ik,ekj->eij", dn, pts[conn])  # ∂x_j/∂r_i
                det = np.linalg.det(jac)
                min_det = min(min_det, det.min())
                volume_per_cell += det * wa * wb * wc
    assert min_det > 0
    assert np.all(volume_per_cell > 0)
    q = mesh_summary(m, RIGHT, points_per_direction=3 if spec.order == 2 else 2)
    assert volume_per_cell.sum() == pytest.approx(q["volume"], rel=1e-12)


@pytest.mark.parametrize("spec", SPECS, ids=["hex27", "hex8"])
def test_msh_opens_in_gmsh_with_positive_jacobians_and_outward_faces(tmp_path, spec):
    """gmsh reads helix.msh: its own Jacobians of the hexahedra are positive at its Gauss
    points and sum to the mesh volume (1e-12); the physical groups are named; the
    boundary quadrangles are oriented outward (−T at the bottom, +T at the top, away
    from the centerline on the lateral surface)."""
    m = mesh_of(RIGHT, spec)
    write_mesh(m, tmp_path, RIGHT, spec)
    hex_type, quad_type = (12, 10) if spec.order == 2 else (5, 3)
    with gmsh_model("test"):
        gmsh.merge(str(tmp_path / MSH_NAME))
        names = {gmsh.model.getPhysicalName(d, t): (d, t)
                 for d, t in gmsh.model.getPhysicalGroups()}
        assert set(names) == {"volume", "bottom", "top", "lateral"}
        local, weights = gmsh.model.mesh.getIntegrationPoints(hex_type, "Gauss5")
        _, det, _ = gmsh.model.mesh.getJacobians(hex_type, local)
        det = det.reshape(m.n_elements, -1)
        # gmsh's reference cube is [-1, 1]³ (weights sum to 8)
        volume = float(np.sum(det * weights))
        outward = {}
        for group in ("bottom", "top", "lateral"):
            dim, ptag = names[group]
            (entity,) = gmsh.model.getEntitiesForPhysicalGroup(dim, ptag)
            _, _, nodes = gmsh.model.mesh.getElements(dim, entity)
            outward[group] = nodes[0].reshape(-1, 9 if spec.order == 2 else 4)[:, :4] - 1
    assert det.min() > 0
    assert volume == pytest.approx(mesh_summary(m, RIGHT)["volume"], rel=1e-12)
    for group, quads in outward.items():
        x = m.points[quads]
        normal = np.cross(x[:, 1] - x[:, 0], x[:, 3] - x[:, 0])
        centre = x.mean(axis=1)
        s = m.arclength[quads].mean(axis=1)
        if group == "lateral":
            direction = centre - helix_point(RIGHT, s)
        else:
            direction = helix_tangent(RIGHT, s) * (1 if group == "top" else -1)
        assert np.all(np.einsum("ij,ij->i", normal, direction) > 0), group


def test_a_python_signal_handler_survives_gmsh():
    """gmshInitialize resets SIGTERM to its default action at the C level while Python
    still reports its handler: ``kill`` then ended a resumed solve at once (status 143,
    no solve.json) until the next record reinstalled the handler. In a fresh process
    (gmsh started by gmsh_model, as in a solve), a SIGTERM sent inside and after the
    block must reach the Python handler both times."""
    import subprocess
    import sys

    code = (
        "import os, signal\n"
        "from mesh.gmsh_session import gmsh_model\n"
        "got = []\n"
        "signal.signal(signal.SIGTERM, lambda s, f: got.append(s))\n"
        "with gmsh_model():\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "print(len(got))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0 and proc.stdout.split() == ["2"], (proc.returncode,
                                                                   proc.stderr)

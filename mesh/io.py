"""Writing and reading the rod mesh of a case directory (CASE/mesh/).

Files written by :func:`write_mesh`:
- ``helix.msh``: gmsh MSH 4.1 (ASCII). All nodes (tags 1..N in RodMesh order) on one
  discrete volume holding the hexahedra (gmsh type 12 = 27-node, 5 = 8-node, in gmsh's
  node order), and three discrete surfaces holding the boundary quadrangles (type 10 /
  3), outward oriented. Physical groups by name: ``volume`` (3D), ``bottom``, ``top``,
  ``lateral`` (2D).
- ``helix.vtu``: VTK XML (meshio, binary), cells VTK_TRIQUADRATIC_HEXAHEDRON (29) or
  VTK_HEXAHEDRON (12) in VTK's node order; point data ``arclength`` (mm),
  ``section_u``, ``section_v`` (mm) and 0/1 masks ``bottom``, ``top``, ``lateral``.
- ``helix.json``: what the mesh was built from (the [geometry] and [mesh] tables) and
  the SHA-256 of the two mesh files, for :func:`mesh_matches`.

Node orders are converted by matching reference coordinates that each library reports
itself (scikit-fem's ``ElementHex*.doflocs``, gmsh's ``getElementProperties``, VTK's
``GetParametricCoords``), never by a copied table.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import gmsh
import meshio
import numpy as np
import skfem

from casemodel.case import CaseError, Geometry, MeshSpec

from .gmsh_session import gmsh_model
from .helix import build_rod_mesh
from .rodmesh import RodMesh

__all__ = ["MSH_NAME", "VTU_NAME", "JSON_NAME", "write_mesh", "read_rod_mesh", "mesh_matches",
           "ensure_mesh", "skfem_to_gmsh_order", "skfem_to_vtk_order"]

MSH_NAME, VTU_NAME, JSON_NAME = "helix.msh", "helix.vtu", "helix.json"
FORMAT = "helixfem-rodmesh"
FORMAT_VERSION = 1
_GMSH_HEX = {1: 5, 2: 12}
_GMSH_QUAD = {1: 3, 2: 10}
_VTK_TYPE = {1: "hexahedron", 2: "hexahedron27"}
BOUNDARY_GROUPS = ("bottom", "top", "lateral")


def _skfem_ref(order: int) -> np.ndarray:
    return (skfem.ElementHex2 if order == 2 else skfem.ElementHex1).doflocs


def _match(ref_from: np.ndarray, ref_to: np.ndarray) -> np.ndarray:
    """perm with ref_to[i] == ref_from[perm[i]] (reference coordinates, rows)."""
    d = np.abs(ref_to[:, None, :] - ref_from[None, :, :]).max(axis=2)
    perm = d.argmin(axis=1)
    if not np.all(d[np.arange(len(perm)), perm] < 1e-12) or len(set(perm)) != len(perm):
        raise RuntimeError("node orders do not match: reference coordinates differ")
    return perm


def skfem_to_gmsh_order(order: int) -> np.ndarray:
    """perm such that gmsh_cells = cells[:, perm] (needs gmsh initialised)."""
    props = gmsh.model.mesh.getElementProperties(_GMSH_HEX[order])
    ref = (np.asarray(props[4]).reshape(-1, 3) + 1) / 2  # gmsh's [-1, 1]³ → [0, 1]³
    return _match(_skfem_ref(order), ref)


def skfem_to_vtk_order(order: int) -> np.ndarray:
    """perm such that vtk_cells = cells[:, perm]."""
    import vtk

    cell = vtk.vtkTriQuadraticHexahedron() if order == 2 else vtk.vtkHexahedron()
    pc = cell.GetParametricCoords()
    ref = np.array([pc[i] for i in range(3 * cell.GetNumberOfPoints())]).reshape(-1, 3)
    return _match(_skfem_ref(order), ref)


def _face_orders(order: int):
    """For each face of the reference cube: (axis, value, skfem local nodes of the face in
    gmsh's quadrangle order, outward normal)."""
    ref = _skfem_ref(order)
    props = gmsh.model.mesh.getElementProperties(_GMSH_QUAD[order])
    qref = (np.asarray(props[4]).reshape(-1, 2) + 1) / 2
    out = []
    for axis in range(3):
        for value in (0.0, 1.0):
            on = np.flatnonzero(ref[:, axis] == value)
            b, c = (axis + 1) % 3, (axis + 2) % 3
            if value == 0.0:  # e_b × e_c = +e_axis: swap for the face whose normal is −e_axis
                b, c = c, b
            local = on[_match(ref[on][:, [b, c]], qref)]
            out.append(local)
    return out


def _boundary_faces(rod_mesh: RodMesh, group: str, faces) -> np.ndarray:
    """(F, nq) node indices of the element faces lying in a boundary node group."""
    mask = np.zeros(rod_mesh.n_nodes, dtype=bool)
    mask[rod_mesh.groups[group]] = True
    found = []
    for local in faces:
        nodes = rod_mesh.cells[:, local]
        found.append(nodes[mask[nodes].all(axis=1)])
    return np.concatenate(found)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_mesh(rod_mesh: RodMesh, directory, geometry: Geometry | None = None,
               spec: MeshSpec | None = None) -> dict[str, Path]:
    """Write helix.msh, helix.vtu and helix.json into ``directory`` (created if needed).

    ``geometry`` and ``spec`` (what the mesh was built from) are recorded in helix.json
    so that :func:`mesh_matches` can tell whether the files still belong to a case.
    Returns the paths written.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    msh, vtu, meta = directory / MSH_NAME, directory / VTU_NAME, directory / JSON_NAME
    order = rod_mesh.order
    tags = np.arange(1, rod_mesh.n_nodes + 1, dtype=np.uint64)
    with gmsh_model("write"):
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.option.setNumber("Mesh.Binary", 0)
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        volume = gmsh.model.addDiscreteEntity(3)
        gmsh.model.mesh.addNodes(3, volume, tags, rod_mesh.points.ravel())
        hex_nodes = rod_mesh.cells[:, skfem_to_gmsh_order(order)] + 1
        next_tag = 1
        gmsh.model.mesh.addElementsByType(
            volume, _GMSH_HEX[order],
            np.arange(next_tag, next_tag + rod_mesh.n_elements, dtype=np.uint64),
            hex_nodes.astype(np.uint64).ravel())
        next_tag += rod_mesh.n_elements
        gmsh.model.addPhysicalGroup(3, [volume], name="volume")
        faces = _face_orders(order)
        for group in BOUNDARY_GROUPS:
            quads = _boundary_faces(rod_mesh, group, faces) + 1
            surface = gmsh.model.addDiscreteEntity(2)
            gmsh.model.mesh.addElementsByType(
                surface, _GMSH_QUAD[order],
                np.arange(next_tag, next_tag + len(quads), dtype=np.uint64),
                quads.astype(np.uint64).ravel())
            next_tag += len(quads)
            gmsh.model.addPhysicalGroup(2, [surface], name=group)
        gmsh.write(str(msh))

    point_data = {
        "arclength": rod_mesh.arclength,
        "section_u": rod_mesh.section[:, 0],
        "section_v": rod_mesh.section[:, 1],
    }
    for group in BOUNDARY_GROUPS:
        m = np.zeros(rod_mesh.n_nodes, dtype=np.uint8)
        m[rod_mesh.groups[group]] = 1
        point_data[group] = m
    cells = rod_mesh.cells[:, skfem_to_vtk_order(order)]
    meshio.Mesh(rod_mesh.points, [(_VTK_TYPE[order], cells)], point_data=point_data).write(
        vtu, file_format="vtu", compression=None)

    record = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "geometry": dataclasses.asdict(geometry) if geometry is not None else None,
        "mesh": dataclasses.asdict(spec) if spec is not None else None,
        "order": order,
        "nodes": rod_mesh.n_nodes,
        "elements": rod_mesh.n_elements,
        "sha256": {MSH_NAME: _sha256(msh), VTU_NAME: _sha256(vtu)},
    }
    meta.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return {"msh": msh, "vtu": vtu, "json": meta}


def _read_msh(path: Path):
    """(points, cells in skfem order, order, groups) from a helix.msh of write_mesh."""
    with gmsh_model("read"):
        try:
            gmsh.merge(str(path))
        except Exception as exc:  # gmsh raises a bare Exception with its own message
            raise CaseError(f"{path}: not a readable gmsh mesh ({exc})") from None
        tags, coords, _ = gmsh.model.mesh.getNodes()
        types = [t for t in gmsh.model.mesh.getElementTypes() if t in _GMSH_HEX.values()]
        if len(types) != 1:
            raise CaseError(f"{path}: expected one kind of hexahedra (8- or 27-node), "
                            f"found element types {list(gmsh.model.mesh.getElementTypes())}")
        order = 1 if types[0] == 5 else 2
        _, hex_nodes = gmsh.model.mesh.getElementsByType(types[0])
        n = tags.size
        if n == 0 or tags.min() != 1 or tags.max() != n:
            raise CaseError(f"{path}: node tags are not 1..{n} as written by helixfem")
        points = np.empty((n, 3))
        points[tags.astype(np.int64) - 1] = coords.reshape(-1, 3)
        perm = skfem_to_gmsh_order(order)
        cells = np.empty((hex_nodes.size // perm.size, perm.size), dtype=np.int64)
        cells[:, perm] = hex_nodes.reshape(-1, perm.size).astype(np.int64) - 1
        groups = {}
        for dim, ptag in gmsh.model.getPhysicalGroups():
            name = gmsh.model.getPhysicalName(dim, ptag)
            nodes, _ = gmsh.model.mesh.getNodesForPhysicalGroup(dim, ptag)
            groups[name] = np.sort(nodes.astype(np.int64) - 1)
    missing = [g for g in (*BOUNDARY_GROUPS, "volume") if g not in groups]
    if missing:
        raise CaseError(f"{path}: physical group(s) {', '.join(missing)} missing")
    return points, cells, order, groups


def _read_vtu(path: Path, order: int):
    try:
        mesh = meshio.read(path, file_format="vtu")
    except (Exception, SystemExit) as exc:  # meshio calls sys.exit on unparsable XML
        raise CaseError(f"{path}: not a readable VTU file ({exc})") from None
    kind = _VTK_TYPE[order]
    blocks = [c.data for c in mesh.cells if c.type == kind]
    if len(blocks) != 1:
        raise CaseError(f"{path}: expected one block of {kind} cells")
    for name in ("arclength", "section_u", "section_v"):
        if name not in mesh.point_data:
            raise CaseError(f"{path}: point data '{name}' missing")
    perm = skfem_to_vtk_order(order)
    cells = np.empty_like(blocks[0], dtype=np.int64)
    cells[:, perm] = blocks[0]
    return mesh.points, cells, mesh.point_data


def read_rod_mesh(directory) -> RodMesh:
    """The RodMesh written by :func:`write_mesh` into ``directory``.

    Nodes, cells and groups come from helix.msh, the per-node fields from helix.vtu, and
    the two files must agree. Raises CaseError naming the file when a file is missing,
    unreadable or inconsistent.
    """
    directory = Path(directory)
    msh, vtu = directory / MSH_NAME, directory / VTU_NAME
    for path in (msh, vtu):
        if not path.is_file():
            raise CaseError(f"{path}: mesh file missing (write it with `helixfem mesh`)")
    points, cells, order, groups = _read_msh(msh)
    vpoints, vcells, data = _read_vtu(vtu, order)
    scale = float(np.abs(points).max()) or 1.0
    # the .msh is ASCII with 16 significant digits: its coordinates agree to ~1e-16·scale
    if vpoints.shape != points.shape or np.abs(vpoints - points).max() > 1e-12 * scale:
        raise CaseError(f"{vtu}: its points do not match {msh}")
    if vcells.shape != cells.shape or np.any(vcells != cells):
        raise CaseError(f"{vtu}: its cells do not match {msh}")
    section = np.stack([data["section_u"], data["section_v"]], axis=1).astype(float)
    return RodMesh(points=np.asarray(vpoints, dtype=float), cells=cells, order=order,
                   arclength=np.asarray(data["arclength"], dtype=float), section=section,
                   groups=groups)


def mesh_matches(directory, geometry: Geometry, spec: MeshSpec) -> bool:
    """True when ``directory`` holds the mesh files write_mesh wrote for exactly this
    geometry and mesh spec, unchanged since (checksums in helix.json)."""
    directory = Path(directory)
    try:
        record = json.loads((directory / JSON_NAME).read_text(encoding="utf-8"))
        if record.get("format") != FORMAT or record.get("version") != FORMAT_VERSION:
            return False
        if record.get("geometry") != dataclasses.asdict(geometry):
            return False
        if record.get("mesh") != dataclasses.asdict(spec):
            return False
        return all(_sha256(directory / name) == digest
                   for name, digest in record["sha256"].items())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def ensure_mesh(directory, geometry: Geometry, spec: MeshSpec) -> RodMesh:
    """The case's mesh: read from ``directory`` when it matches, else built and written."""
    if mesh_matches(directory, geometry, spec):
        return read_rod_mesh(directory)
    rod_mesh = build_rod_mesh(geometry, spec)
    write_mesh(rod_mesh, directory, geometry, spec)
    return rod_mesh

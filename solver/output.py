"""Files a run leaves behind, written so that a kill at any moment leaves valid files.

- history.csv: one row per converged stable state, appended, flushed and fsynced row by
  row. Floats are written with 17 significant digits, so a resumed run's history can be
  compared with an uninterrupted one to round-off.
- checkpoint.npz: the state needed to continue, replaced atomically (write a temporary
  file in the same folder, fsync, rename, fsync the folder); the one it replaces is kept
  as checkpoint.previous.npz, for a resume when the newest cannot be read. Plain arrays
  only (``allow_pickle=False`` on load): a checkpoint is data, never code.
- solution.pvd: the ParaView collection of the VTU frames, rewritten atomically after
  each frame, so it only ever names frames that exist; the frames are written whole
  too (:func:`vtu_bytes`, then an atomic write).

A write that fails (a full disk, an I/O error) raises OSError whose ``filename`` is the
file being written, and leaves no temporary file and no part of a history row behind:
every file is as it was before that write.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

#: the cells of an event row after ``event``: how the state was reached (the follower's
#: 'fold' or 'bifurcation', or 'continuous': a perversion came or went between two stable
#: states with no loss of stability), the state just before (n, M, T, E of the last
#: stable state of the lost branch, or of the critical one at a bifurcation) and the
#: energy released by the snap (N·mm: E_before + mandrel work − E_after)
EVENT_COLUMNS = ("event_kind", "n_before", "torque_before", "tension_before",
                 "energy_before", "energy_released")

HISTORY_COLUMNS = (
    "step", "stage", "n", "z", "z_over_L",
    "torque", "tension", "torque_bottom", "tension_bottom",
    "torque_traction", "tension_traction",
    "energy", "alpha", "perversion", "perversions", "contact_gap",
    "iterations", "min_eigenvalue", "event", *EVENT_COLUMNS,
)  # fmt: skip


def event_cells(event: str, event_info: dict | None, perversions_before: int | None,
                perversions: int) -> dict:
    """``event`` and the EVENT_COLUMNS of a history row.

    ``event``/``event_info``: the path follower's (solver.path.StepRecord); with no
    event, a change of the perversion count 0 ↔ 1 from the previous stable state
    (``perversions_before``, None at the first) to this one (``perversions``) is the
    event, of kind 'continuous' (on the paper's rod the Kirchhoff model absorbs its
    perversion so, near-critically, without a snap), and releases no energy."""
    from solver.stability import classify_event

    if not event and perversions_before is not None and {perversions_before,
                                                         perversions} == {0, 1}:
        return {"event": classify_event(perversions_before, perversions),
                "event_kind": "continuous", "energy_released": 0.0}
    info = event_info or {}
    cells = {"event": event, "event_kind": info.get("kind")}
    cells.update({c: info.get(c) for c in EVENT_COLUMNS[1:]})
    return cells


# ---------------------------------------------------------------------------- atomic files


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # some filesystems do not let a folder be opened; the rename still holds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _named(exc: OSError, path: Path) -> OSError:
    # a failed write() or fsync() names no file: the error is about ``path``
    exc.filename = str(path)
    return exc


def atomic_write_bytes(path: str | Path, data: bytes, durable: bool = True,
                       before_replace=None) -> None:
    """Replace ``path`` by ``data`` so that readers see the old or the new file, never a mix.

    durable: fsync the file and its folder, so that the new file survives a crash of the
    machine too. Without (files a rerun recomputes in seconds, such as the Kirchhoff
    rod's), a kill of the process still leaves the old or the new file — the rename is
    atomic and the written data outlive the process — and the two fsyncs, ~6 ms on the
    loaded machine, are saved.

    On failure (OSError naming ``path``) the old file is untouched and the temporary one
    removed. ``before_replace()``, if given, runs once the new data are written, just
    before they replace the old."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        if before_replace is not None:
            before_replace()
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _named(exc, path) from None
    except BaseException:  # an interrupt between write and rename: no temporary left
        tmp.unlink(missing_ok=True)
        raise
    if durable:
        _fsync_dir(path.parent)


def atomic_write_text(path: str | Path, text: str, durable: bool = True) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), durable)


# ---------------------------------------------------------------------------- history.csv


def format_value(value) -> str:
    """CSV text of one cell: '' for None/NaN, 17 significant digits for floats."""
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else repr(float(value))
    return str(value)


class HistoryFile:
    """Append-only CSV of converged states with a fixed header; each row hits the disk
    (fsynced; with ``durable=False`` written and flushed only, see atomic_write_bytes).

    Appending to a file written before a column was added (its header is the current
    columns with some left out, in the same order) first rewrites it, atomically, with
    the current header and those cells empty, so that a run started by an older version
    resumes; any other header is refused.
    """

    def __init__(self, path: str | Path, columns=HISTORY_COLUMNS, append: bool = False,
                 durable: bool = True):
        self.path = Path(path)
        self.columns = tuple(columns)
        self.durable = durable
        if append and self.path.exists():
            text = complete_lines(self.path.read_text(encoding="utf-8"))
            header = tuple(text.split("\n", 1)[0].split(","))
            if header != self.columns:
                if not _older_header(header, self.columns):
                    raise ValueError(f"{self.path}: header {','.join(header)!r} differs from "
                                     f"{self.columns}")
                self._upgrade(text)
        else:
            atomic_write_text(self.path, ",".join(self.columns) + "\n", durable)

    def _upgrade(self, text: str) -> None:
        # the cells are copied as text, so the old rows stay bit-exact
        rows = csv.DictReader(io.StringIO(text))
        out = io.StringIO()
        out.write(",".join(self.columns) + "\n")
        for row in rows:
            out.write(",".join(row.get(c) or "" for c in self.columns) + "\n")
        atomic_write_text(self.path, out.getvalue())

    def append(self, row: dict) -> None:
        """Append ``row`` (and fsync it, when durable); a failed write (OSError naming
        the file) cuts the file back to its rows before, so that no part of the row
        stays."""
        data = (",".join(format_value(row.get(c)) for c in self.columns) + "\n").encode()
        # unbuffered: a buffer would retry the failed bytes when the file is closed
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            size = os.fstat(fd).st_size
            try:
                view = memoryview(data)
                while view:
                    view = view[os.write(fd, view):]
                if self.durable:
                    os.fsync(fd)
            except OSError as exc:
                os.ftruncate(fd, size)  # frees what the torn row took
                raise _named(exc, self.path) from None
        finally:
            os.close(fd)


def history_header_known(header: tuple, columns=HISTORY_COLUMNS) -> bool:
    """``header`` is a history's: the columns, or those of an older version (some left
    out, in the same order), which :class:`HistoryFile` upgrades when it appends."""
    header, columns = tuple(header), tuple(columns)
    return header == columns or _older_header(header, columns)


def _older_header(header: tuple, columns: tuple) -> bool:
    """``header`` is ``columns`` with some columns left out (same order, none unknown)."""
    it = iter(columns)
    return len(header) < len(columns) and all(c in it for c in header)


def complete_lines(text: str) -> str:
    """``text`` without a torn last line (one a kill cut before its newline)."""
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return text


def read_history(path: str | Path) -> list[dict]:
    """Rows of a history CSV as dicts of strings; a torn last line is dropped."""
    return list(csv.DictReader(io.StringIO(complete_lines(Path(path).read_text("utf-8")))))


def truncate_history(path: str | Path, n_rows: int) -> None:
    """Keep the header and the first ``n_rows`` complete rows (resume after a kill)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8").split("\n")
    keep = lines[: 1 + n_rows]
    atomic_write_text(path, "\n".join(keep) + "\n")


# ---------------------------------------------------------------------------- checkpoint


def previous_checkpoint(path: str | Path) -> Path:
    """Where :func:`write_checkpoint` keeps the checkpoint it replaced:
    checkpoint.previous.npz next to checkpoint.npz."""
    path = Path(path)
    return path.with_name(f"{path.stem}.previous{path.suffix}")


def write_checkpoint(path: str | Path, arrays: dict, keep_previous: bool = False) -> None:
    """Atomically replace the checkpoint with ``arrays`` (names → numbers or arrays).

    With ``keep_previous`` the file it replaces becomes :func:`previous_checkpoint`
    (by a hard link, so no data is copied) once the new one is on disk: at every
    moment checkpoint.npz is the old or the new state, and the previous one the state
    before it; a write that fails leaves both as they were.
    """
    path = Path(path)
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    keep = None
    if keep_previous and path.exists():
        def keep():
            _keep(path, previous_checkpoint(path))
    atomic_write_bytes(path, buf.getvalue(), before_replace=keep)


def _keep(path: Path, previous: Path) -> None:
    tmp = previous.with_name(f".{previous.name}.tmp{os.getpid()}")
    tmp.unlink(missing_ok=True)
    try:
        os.link(path, tmp)
    except OSError:  # a file system without hard links: a copy
        try:
            atomic_write_bytes(previous, path.read_bytes())
        except OSError as exc:
            raise _named(exc, previous) from None
        return
    try:
        os.replace(tmp, previous)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _named(exc, previous) from None


def read_checkpoint(path: str | Path) -> dict:
    """The arrays of a checkpoint; 0-d arrays come back as Python scalars."""
    with np.load(path, allow_pickle=False) as data:
        out = {}
        for key in data.files:
            value = data[key]
            out[key] = value.item() if value.ndim == 0 else value.copy()
    return out


# ---------------------------------------------------------------------------- ParaView PVD


def write_pvd(path: str | Path, frames: list[tuple[float, str]], durable: bool = True) -> None:
    """ParaView collection: ``frames`` = [(time, file name relative to the pvd), ...];
    ``durable`` as in atomic_write_bytes."""
    rows = "\n".join(
        f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(f)}/>' for t, f in frames
    )
    text = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        "  <Collection>\n"
        f"{rows}\n"
        "  </Collection>\n"
        "</VTKFile>\n"
    )
    atomic_write_text(path, text, durable)


def vtu_bytes(grid) -> bytes:
    """The VTU file of a VTK (pyvista) unstructured grid as pyvista's ``save`` writes it
    (inline binary, zlib-compressed), made in memory: VTK's own file writer crashes the
    process on a full disk (a segfault in its compressed writer), while a failing
    :func:`atomic_write_bytes` of these bytes raises OSError and leaves nothing."""
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridWriter  # not all of `vtk`

    writer = vtkXMLUnstructuredGridWriter()
    writer.SetInputData(grid)
    writer.SetDataModeToBinary()
    writer.SetCompressorTypeToZLib()
    writer.SetWriteToOutputString(True)
    if not writer.Write():
        raise RuntimeError("VTK could not write the VTU frame in memory")
    return writer.GetOutputString().encode("utf-8")


def read_pvd(path: str | Path) -> list[tuple[float, str]]:
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


# ------------------------------------------------------------------------ VTU arrays back

_VTU_DTYPES = {"Float64": "<f8", "Float32": "<f4", "Int64": "<i8", "Int32": "<i4",
               "Int8": "<i1", "UInt8": "<u1", "UInt32": "<u4", "UInt64": "<u8"}


def _zlib_blocks(text: str, header_dtype: str) -> bytes:
    """The bytes of one binary DataArray of a zlib-compressed VTU: a base64 header
    [blocks, block size, last block size, compressed sizes...], then the base64 of the
    concatenated compressed blocks (VTK's vtkZLibDataCompressor layout)."""
    import base64
    import zlib

    text = text.strip()  # one line, indented
    size = np.dtype(header_dtype).itemsize
    first = base64.b64decode(text[:4 * math.ceil(size / 3) + 4])  # holds the block count
    blocks = int(np.frombuffer(first[:size], dtype=header_dtype)[0])
    header_chars = 4 * math.ceil((3 + blocks) * size / 3)
    header = np.frombuffer(base64.b64decode(text[:header_chars]), dtype=header_dtype)
    data = base64.b64decode(text[header_chars:])
    out, start = [], 0
    for length in header[3:3 + blocks].astype(int):
        out.append(zlib.decompress(data[start:start + length]))
        start += length
    return b"".join(out)


def read_vtu_point_arrays(path: str | Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The named point arrays (and 'Points' if asked) of a zlib-compressed binary VTU as
    written by :mod:`meshio` (the solver's frames), without decoding the others.

    Reading a default-mesh frame of the fig3 run (26 k nodes, 20 arrays) with meshio took
    45 ms; post only needs the points, the displacement and the arclength of every frame.
    Raises ValueError for a layout it does not read (appended data, other compressors);
    callers fall back to meshio then.
    """
    import re

    text = Path(path).read_text(encoding="ascii", errors="strict")
    head = re.search(r"<VTKFile[^>]*>", text)
    if head is None or 'compressor="vtkZLibDataCompressor"' not in head.group(0):
        raise ValueError(f"{path}: not a zlib-compressed VTU")
    header_type = re.search(r'header_type="(\w+)"', head.group(0))
    header_dtype = _VTU_DTYPES[header_type.group(1) if header_type else "UInt32"]
    out: dict[str, np.ndarray] = {}
    for m in re.finditer(r"<DataArray([^>]*)>", text):
        attrs = dict(re.findall(r'(\w+)="([^"]*)"', m.group(1)))
        name = attrs.get("Name")
        if name not in names or name in out:  # cell arrays of the same name come later
            continue
        if attrs.get("format") != "binary":
            raise ValueError(f"{path}: DataArray {name} is not inline binary")
        end = text.find("</DataArray>", m.end())
        values = np.frombuffer(_zlib_blocks(text[m.end():end], header_dtype),
                               dtype=_VTU_DTYPES[attrs["type"]])
        k = int(attrs.get("NumberOfComponents", "1"))
        out[name] = values.reshape(-1, k) if k > 1 else values
    return out

"""ParaView-ready VTK frames: point clouds as compressed binary ``.vtu`` files and a ``.pvd`` index.

Each frame is a ``vtkUnstructuredGrid`` with one ``VTK_VERTEX`` cell per point, written by
``vtkXMLUnstructuredGridWriter`` in *appended raw binary* mode, 64-bit block headers, compressed
with lz4 by default (about 10x faster than zlib for files ~15% larger, see
benchmarks/results/output.md; ``compressor="zlib"`` for readers older than VTK 8.1 / ParaView
5.5).  Point-data arrays: a scalar field is ``(M,)``, a vector ``(M, 3)``, a tensor ``(M, 3, 3)``
is written as 9 components in row-major order (xx, xy, xz, yx, ...: the order ParaView expects),
a bool array as uint8 (0/1).  Arrays are handed to VTK through
``numpy_support`` without Python loops and, when already C-contiguous, without copies.

A distributed run writes each frame of its material points as one ``.vtu`` piece per rank and
a ``.pvtu`` that names them (:class:`FrameWriter` with ``ranks``); :func:`read_frame` reads
either form back in the order of the whole body.
"""

from __future__ import annotations

import contextlib
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.util.vtkConstants import VTK_ID_TYPE, VTK_VERTEX
from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkObject, vtkPoints
from vtkmodules.vtkCommonMisc import vtkErrorCode
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkUnstructuredGrid
from vtkmodules.vtkIOCore import vtkLZ4DataCompressor, vtkLZMADataCompressor, vtkZLibDataCompressor
from vtkmodules.vtkIOXML import (vtkXMLPUnstructuredGridReader, vtkXMLUnstructuredGridReader,
                                 vtkXMLUnstructuredGridWriter)

from pyotm.errors import UserError
from pyotm.output.rundir import FRAMES_DIR, atomic_path, atomic_write, on_ranks, record_output
from pyotm.state import MaterialPoints, Nodes

COMPRESSORS = {"zlib": vtkZLibDataCompressor, "lz4": vtkLZ4DataCompressor,
               "lzma": vtkLZMADataCompressor}
#: the point-data array of a frame's piece (a distributed run's) that holds each point's index
#: in the whole body, by which a reader puts the pieces' points back in the body's order
GLOBAL_ID = "global_id"


def write_material_points(path, mp: MaterialPoints, fields: dict, *, time: float | None = None,
                          compressor: str = "lz4") -> Path:
    """Write the material points at ``mp.x`` with point data ``fields`` to the ``.vtu`` ``path``.

    ``material_point_fields(mp, ...)`` builds the standard set of fields.
    """
    return write_points(path, mp.x, fields, time=time, compressor=compressor)


def write_nodes(path, nodes: Nodes, fields: dict, *, time: float | None = None,
                compressor: str = "lz4") -> Path:
    """Write the nodes at ``nodes.x`` with point data ``fields`` to the ``.vtu`` ``path``.

    ``node_fields(nodes)`` builds the standard set of fields.
    """
    return write_points(path, nodes.x, fields, time=time, compressor=compressor)


def write_points(path, positions, fields: dict, *, time: float | None = None,
                 compressor: str = "lz4") -> Path:
    """Write a point cloud ``positions (M, 3)`` [m] with point data ``fields`` to ``path``.

    ``time`` [s], if given, is stored as the field-data array ``TimeValue`` (read by ParaView).
    The file is written to a temporary name and renamed, so a reader never sees half a frame.
    """
    if compressor not in COMPRESSORS:
        raise ValueError(f"compressor={compressor!r}; valid values: {sorted(COMPRESSORS)}")
    path = Path(path)
    grid, keep_alive = _point_cloud(positions, fields)  # keep_alive: the buffers VTK reads
    if time is not None:
        t = vtkDoubleArray()
        t.SetName("TimeValue")
        t.InsertNextValue(float(time))
        grid.GetFieldData().AddArray(t)
    writer = vtkXMLUnstructuredGridWriter()
    writer.SetInputData(grid)
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()
    writer.SetHeaderTypeToUInt64()
    writer.SetCompressor(COMPRESSORS[compressor]())
    with atomic_path(path) as tmp, quiet_vtk():
        writer.SetFileName(str(tmp))
        if writer.Write() != 1 or writer.GetErrorCode():
            raise OSError(f"VTK could not write '{path}' ({_vtk_error_text(writer)})")
    return path


@contextlib.contextmanager
def quiet_vtk():
    """Keep VTK's own error printing (several lines on stderr) off while a file is written:
    the caller checks the writer's result and raises one error instead."""
    shown = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()
    try:
        yield
    finally:
        vtkObject.SetGlobalWarningDisplay(shown)


def _vtk_error_text(writer) -> str:
    """The error of a VTK writer in words."""
    code = writer.GetErrorCode()
    if code == vtkErrorCode.OutOfDiskSpaceError:
        return "out of disk space, or the file size limit was reached"
    return vtkErrorCode.GetStringFromErrorCode(code) if code else "no error code"


def _point_cloud(positions, fields: dict):
    """vtkUnstructuredGrid of VTK_VERTEX cells; returns it with the numpy arrays it points into."""
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions has shape {x.shape}; expected (M, 3)")
    m = len(x)
    keep_alive = [x]
    points = vtkPoints()
    points.SetData(numpy_support.numpy_to_vtk(x, deep=False))
    # cell p is the vertex at point p: offsets 0..M, connectivity 0..M-1
    offsets = np.arange(m + 1, dtype=numpy_support.get_numpy_array_type(VTK_ID_TYPE))
    keep_alive.append(offsets)
    cells = vtkCellArray()
    cells.SetData(numpy_support.numpy_to_vtkIdTypeArray(offsets, deep=False),
                  numpy_support.numpy_to_vtkIdTypeArray(offsets[:-1], deep=False))
    grid = vtkUnstructuredGrid()
    grid.SetPoints(points)
    grid.SetCells(VTK_VERTEX, cells)
    for name, values in fields.items():
        flat = _as_point_data(name, values, m)
        keep_alive.append(flat)
        array = numpy_support.numpy_to_vtk(flat, deep=False)
        array.SetName(name)
        grid.GetPointData().AddArray(array)
    return grid, keep_alive


def _as_point_data(name: str, values, m: int) -> np.ndarray:
    """(M,), (M, 3) or (M, 3, 3) array -> C-contiguous (M,) or (M, k); bool -> uint8."""
    a = np.asarray(values)
    if a.shape[:1] != (m,) or a.shape[1:] not in ((), (3,), (3, 3)):
        raise ValueError(f"field '{name}' has shape {a.shape}; expected ({m},), ({m}, 3) or "
                         f"({m}, 3, 3)")
    if a.dtype == np.bool_:
        a = a.view(np.uint8)
    elif not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"field '{name}' has dtype {a.dtype}; expected a real, integer or bool")
    if a.ndim == 3:
        a = a.reshape(m, 9)
    return np.ascontiguousarray(a)


def _vtk_type_name(dtype: np.dtype) -> str:
    """The XML type name of a point-data array of ``dtype`` (as the XML writers name it)."""
    kind = {"f": "Float", "i": "Int", "u": "UInt"}[dtype.kind]
    return f"{kind}{8 * dtype.itemsize}"


def write_pvtu(path, pieces, fields: dict, *, time: float | None = None) -> Path:
    """Write the ``.pvtu`` ``path`` that makes one dataset of the ``.vtu`` ``pieces`` (paths;
    stored relative to ``path``), each written by :func:`write_points` with point data of the
    names, dtypes and shapes of ``fields`` (one piece's arrays; what a piece holds is not read
    here). It is the file vtkXMLPUnstructuredGridWriter writes for pieces: ParaView and
    vtkXMLPUnstructuredGridReader read the pieces one after the other. ``time`` [s] is stored
    as the field-data array ``TimeValue`` (as in each piece), written exactly (``repr``).
    Atomic, as every frame."""
    path = Path(path)
    root = ET.Element("VTKFile", type="PUnstructuredGrid", version="1.0",
                      byte_order="LittleEndian", header_type="UInt64")
    grid = ET.SubElement(root, "PUnstructuredGrid", GhostLevel="0")
    if time is not None:
        field_data = ET.SubElement(grid, "FieldData")
        ET.SubElement(field_data, "DataArray", type="Float64", Name="TimeValue",
                      NumberOfTuples="1", format="ascii").text = repr(float(time))
    point_data = ET.SubElement(grid, "PPointData")
    for name, values in fields.items():
        a = _as_point_data(name, values, len(values))
        attributes = {"type": _vtk_type_name(a.dtype), "Name": name}
        if a.ndim == 2:
            attributes["NumberOfComponents"] = str(a.shape[1])
        ET.SubElement(point_data, "PDataArray", attributes)
    points = ET.SubElement(grid, "PPoints")
    ET.SubElement(points, "PDataArray", type="Float64", Name="Points", NumberOfComponents="3")
    for piece in pieces:
        source = os.path.relpath(Path(piece).absolute(), path.absolute().parent)
        ET.SubElement(grid, "Piece", Source=Path(source).as_posix())
    ET.indent(root)
    with atomic_write(path) as f:
        ET.ElementTree(root).write(f, encoding="utf-8", xml_declaration=True)
    return path


def pvtu_pieces(path) -> list[Path]:
    """The piece files a ``.pvtu`` names, as paths beside it."""
    path = Path(path)
    return [path.parent / piece.get("Source") for piece in ET.parse(path).getroot().iter("Piece")]


def read_frame(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(positions (M, 3), point data {name: array})`` of a frame, a ``.vtu`` or the ``.pvtu``
    of a distributed run's pieces, which comes back in the order of the whole body (by the
    pieces' :data:`GLOBAL_ID`, which is among the arrays): the same arrays as the ``.vtu`` of
    a one-process run, in the same order. Tensors come as 9 components, bools as uint8, as VTK
    holds them. A missing or unreadable file (a piece among them) is a UserError naming it."""
    path = Path(path)
    parallel = path.suffix == ".pvtu"
    try:
        files = [path, *(pvtu_pieces(path) if parallel else ())]
    except (OSError, ET.ParseError) as exc:
        raise UserError(f"cannot read frame '{path}': {exc}") from None
    for file in files:
        if not file.is_file():
            raise UserError(f"cannot read frame '{path}': '{file}' does not exist")
    reader = vtkXMLPUnstructuredGridReader() if parallel else vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    with quiet_vtk():
        reader.Update()
    grid = reader.GetOutput()
    if reader.GetErrorCode() or grid is None or grid.GetPoints() is None:
        raise UserError(f"cannot read frame '{path}': VTK could not read it")
    x = numpy_support.vtk_to_numpy(grid.GetPoints().GetData())
    data = grid.GetPointData()
    arrays = {data.GetArrayName(i): numpy_support.vtk_to_numpy(data.GetArray(i))
              for i in range(data.GetNumberOfArrays())}
    if parallel:
        ids = arrays.get(GLOBAL_ID)
        m = len(x)
        if ids is None or not np.array_equal(np.sort(ids), np.arange(m)):
            raise UserError(f"cannot read frame '{path}': its pieces' '{GLOBAL_ID}' arrays are "
                            f"not the ids 0 to {m - 1} once each")
        order = np.empty(m, dtype=np.intp)
        order[ids] = np.arange(m)
        x = x[order]
        arrays = {name: values[order] for name, values in arrays.items()}
    return x, arrays


def von_mises_stress(stress: np.ndarray) -> np.ndarray:
    """sqrt(3/2 s:s) of the deviator s of Cauchy stresses ``(M, 3, 3)`` [Pa]."""
    s = stress - np.trace(stress, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
    return np.sqrt(1.5 * np.einsum("pij,pij->p", s, s))


def material_point_fields(mp: MaterialPoints, velocity=None, fragment_id=None) -> dict:
    """Standard material-point fields: mass, volume, failed, von_mises_stress and every
    ``mp.internal`` array (e.g. plastic_strain, temperature); plus ``velocity (M, 3)``
    (interpolated from the nodes by the caller) and ``fragment_id (M,)`` where given."""
    fields = {"mass": mp.mass, "volume": mp.volume, "failed": mp.failed,
              "von_mises_stress": von_mises_stress(mp.stress)}
    fields.update(mp.internal)
    if velocity is not None:
        fields["velocity"] = velocity
    if fragment_id is not None:
        fields["fragment_id"] = fragment_id
    return fields


def node_fields(nodes: Nodes) -> dict:
    """Standard nodal fields: velocity, mass, fixed (bool per component)."""
    return {"velocity": nodes.v, "mass": nodes.mass, "fixed": nodes.fixed}


class PvdSeries:
    """The ``.pvd`` collection of a run: (time, file) entries of one or more datasets.

    Each dataset (e.g. ``"material_points"``, ``"nodes"``) is a ``part`` of the collection, which
    ParaView opens as one multiblock with a time axis.  The file is rewritten atomically after
    every ``add``, so a killed run leaves a valid ``.pvd`` listing every finished frame; file
    paths are stored relative to the ``.pvd`` so the run directory can be moved.

    A new series writes an empty collection at once.  ``resume_from=t`` reads the existing
    ``.pvd`` and keeps only its entries with time <= t (restart from a checkpoint at time t).
    """

    def __init__(self, path, resume_from: float | None = None):
        self.path = Path(path)
        self.entries: list[tuple[float, str, str]] = []  # (time, dataset, relative file)
        if resume_from is not None:
            try:
                self.entries = [e for e in read_pvd(self.path) if e[0] <= resume_from]
            except (OSError, ET.ParseError) as exc:
                raise UserError(f"cannot resume frame collection '{self.path}': {exc}") from exc
        self._write()

    @property
    def datasets(self) -> list[str]:
        return list(dict.fromkeys(name for _, name, _ in self.entries))

    def add(self, time: float, dataset: str, file) -> None:
        """Add the frame ``file`` of ``dataset`` at ``time`` [s] and rewrite the ``.pvd``."""
        rel = os.path.relpath(Path(file).absolute(), self.path.absolute().parent)
        self.entries.append((float(time), dataset, Path(rel).as_posix()))
        self._write()

    def _write(self) -> None:
        parts = {name: i for i, name in enumerate(self.datasets)}
        root = ET.Element("VTKFile", type="Collection", version="1.0", byte_order="LittleEndian")
        collection = ET.SubElement(root, "Collection")
        for time, name, file in self.entries:
            ET.SubElement(collection, "DataSet", timestep=repr(time), group="",
                          part=str(parts[name]), name=name, file=file)
        ET.indent(root)
        with atomic_write(self.path) as f:
            ET.ElementTree(root).write(f, encoding="utf-8", xml_declaration=True)


def read_pvd(path) -> list[tuple[float, str, str]]:
    """(time, dataset name, file as written) entries of a ``.pvd`` collection."""
    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("name", d.get("part", "0")), d.get("file"))
            for d in root.iter("DataSet")]


class FrameWriter:
    """Frames of a run: ``frames/NAME_mp_000012.vtu`` and ``frames/NAME_nodes_000012.vtu``
    indexed by ``NAME.pvd`` in the run directory.

    ``resume_from=t`` keeps the frames up to time t in the ``.pvd`` and numbers the next frame
    after them (later files are overwritten).

    ``ranks`` (a :class:`pyotm.distributed.Ranks` of several ranks): the writer of a
    distributed run, made and used on every rank (collectively). Each rank writes the piece
    ``frames/NAME_mp_000012_rank0003.vtu`` of its own material points, with their indices in
    the whole body as the point data :data:`GLOBAL_ID`; rank 0 writes the
    ``frames/NAME_mp_000012.pvtu`` that names the pieces, the nodes (whole, as on one rank) and
    the ``.pvd``, which lists the ``.pvtu``. Rank 0 records every name in the run directory's
    manifest before any rank creates the file. An error on any rank (a full disk) stops every
    rank with it (:func:`~pyotm.output.rundir.on_ranks`).
    """

    def __init__(self, run_dir, name: str, *, resume_from: float | None = None,
                 compressor: str = "lz4", ranks=None):
        self.run_dir = Path(run_dir)
        self.name = name
        self.compressor = compressor
        self.ranks = ranks if ranks is not None and ranks.size > 1 else None
        self.pvd = None
        self.frame = on_ranks(self.ranks, lambda: self._open(resume_from), root_only=True)
        if self.ranks is not None:
            self.frame = self.ranks.bcast(self.frame)

    def _open(self, resume_from: float | None) -> int:
        """The frames folder and the ``.pvd`` (rank 0's); returns the number of the next frame."""
        if not (self.run_dir / FRAMES_DIR).is_dir():
            record_output(self.run_dir / FRAMES_DIR, directory=True)
        (self.run_dir / FRAMES_DIR).mkdir(exist_ok=True)
        self.pvd = PvdSeries(self.run_dir / f"{self.name}.pvd", resume_from=resume_from)
        return len({t for t, _, _ in self.pvd.entries})

    def _file(self, dataset: str, suffix: str = ".vtu", rank: int | None = None) -> Path:
        piece = "" if rank is None else f"_rank{rank:04d}"
        return self.run_dir / FRAMES_DIR / f"{self.name}_{dataset}_{self.frame:06d}{piece}{suffix}"

    def write(self, time: float, mp: MaterialPoints, mp_fields: dict, nodes: Nodes | None = None,
              nodes_fields: dict | None = None, *, global_ids=None) -> None:
        """Write one frame at ``time`` [s] (the nodes too, if given) and update the ``.pvd``.
        A distributed writer: ``mp`` and ``mp_fields`` are this rank's points and
        ``global_ids (m,)`` their indices in the whole body; every rank calls it."""
        if self.ranks is None:
            mp_file = self._file("mp")
            write_material_points(mp_file, mp, mp_fields, time=time, compressor=self.compressor)
            self.pvd.add(time, "material_points", mp_file)
            self._write_nodes(time, nodes, nodes_fields)
            self.frame += 1
            return
        ranks = self.ranks
        pieces = [self._file("mp", rank=r) for r in range(ranks.size)]
        fields = {**mp_fields, GLOBAL_ID: np.asarray(global_ids, dtype=np.int64)}
        on_ranks(ranks, lambda: self._record(pieces), root_only=True)
        on_ranks(ranks, lambda: write_material_points(pieces[ranks.rank], mp, fields, time=time,
                                                      compressor=self.compressor))
        on_ranks(ranks, lambda: self._index(time, pieces, fields, nodes, nodes_fields),
                 root_only=True)
        self.frame += 1

    def _record(self, pieces) -> None:
        """Rank 0: the names of a distributed frame's files, recorded before any is written."""
        for file in (self._file("mp", ".pvtu"), *pieces):
            record_output(file)

    def _index(self, time: float, pieces, fields: dict, nodes, nodes_fields) -> None:
        """Rank 0: the ``.pvtu`` of the written ``pieces``, the nodes and the ``.pvd``."""
        pvtu = write_pvtu(self._file("mp", ".pvtu"), pieces, fields, time=time)
        self.pvd.add(time, "material_points", pvtu)
        self._write_nodes(time, nodes, nodes_fields)

    def _write_nodes(self, time: float, nodes: Nodes | None, nodes_fields: dict | None) -> None:
        if nodes is not None:
            nodes_file = self._file("nodes")
            write_nodes(nodes_file, nodes, nodes_fields if nodes_fields is not None else
                        node_fields(nodes), time=time, compressor=self.compressor)
            self.pvd.add(time, "nodes", nodes_file)

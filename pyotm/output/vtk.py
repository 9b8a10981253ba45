"""ParaView-ready VTK frames: point clouds as compressed binary ``.vtu`` files and a ``.pvd`` index.

Each frame is a ``vtkUnstructuredGrid`` with one ``VTK_VERTEX`` cell per point, written by
``vtkXMLUnstructuredGridWriter`` in *appended raw binary* mode, 64-bit block headers, compressed
with lz4 by default (about 10x faster than zlib for files ~15% larger, see
benchmarks/results/output.md; ``compressor="zlib"`` for readers older than VTK 8.1 / ParaView
5.5).  Point-data arrays: a scalar field is ``(M,)``, a vector ``(M, 3)``, a tensor ``(M, 3, 3)``
is written as 9 components in row-major order (xx, xy, xz, yx, ...: the order ParaView expects),
a bool array as uint8 (0/1).  Arrays are handed to VTK through
``numpy_support`` without Python loops and, when already C-contiguous, without copies.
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
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridWriter

from pyotm.errors import UserError
from pyotm.output.rundir import FRAMES_DIR, atomic_path, atomic_write, record_output
from pyotm.state import MaterialPoints, Nodes

COMPRESSORS = {"zlib": vtkZLibDataCompressor, "lz4": vtkLZ4DataCompressor,
               "lzma": vtkLZMADataCompressor}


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
    """

    def __init__(self, run_dir, name: str, *, resume_from: float | None = None,
                 compressor: str = "lz4"):
        self.run_dir = Path(run_dir)
        self.name = name
        self.compressor = compressor
        if not (self.run_dir / FRAMES_DIR).is_dir():
            record_output(self.run_dir / FRAMES_DIR, directory=True)
        (self.run_dir / FRAMES_DIR).mkdir(exist_ok=True)
        self.pvd = PvdSeries(self.run_dir / f"{name}.pvd", resume_from=resume_from)
        self.frame = len({t for t, _, _ in self.pvd.entries})

    def write(self, time: float, mp: MaterialPoints, mp_fields: dict, nodes: Nodes | None = None,
              nodes_fields: dict | None = None) -> None:
        """Write one frame at ``time`` [s] (the nodes too, if given) and update the ``.pvd``."""
        mp_file = self.run_dir / FRAMES_DIR / f"{self.name}_mp_{self.frame:06d}.vtu"
        write_material_points(mp_file, mp, mp_fields, time=time, compressor=self.compressor)
        self.pvd.add(time, "material_points", mp_file)
        if nodes is not None:
            nodes_file = self.run_dir / FRAMES_DIR / f"{self.name}_nodes_{self.frame:06d}.vtu"
            write_nodes(nodes_file, nodes, nodes_fields if nodes_fields is not None else
                        node_fields(nodes), time=time, compressor=self.compressor)
            self.pvd.add(time, "nodes", nodes_file)
        self.frame += 1

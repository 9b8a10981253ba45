"""Off-screen PNG snapshots of a point cloud (e.g. the material points coloured by fragment).

Rendering is off-screen with VTK's OpenGL2 backend.  Without an X display (no ``DISPLAY``) the
pip ``vtk`` wheel (>= 9.4) falls back to EGL; this module selects ``vtkEGLRenderWindow`` directly
in that case so VTK does not first try (and warn about) X.  EGL needs Mesa's libraries on the
host (Debian: ``libegl1 libegl-mesa0 libgl1-mesa-dri``), see docs/output.md.
"""

from __future__ import annotations

import ctypes.util
import os
from pathlib import Path

import numpy as np
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL render window)
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonColor import vtkColorSeries
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkIOImage import vtkPNGWriter
from vtkmodules.vtkRenderingCore import (vtkActor, vtkColorTransferFunction, vtkPointGaussianMapper,
                                         vtkRenderer, vtkRenderWindow, vtkWindowToImageFilter)

from pyotm.output.rundir import atomic_path

#: Colour of points with a negative category (e.g. fragment_id -1: eroded / unassigned).
UNASSIGNED_RGB = (128, 128, 128)
#: Default viewing direction, from the focal point towards the camera: oblique, from above.
OBLIQUE_VIEW = (1.0, -1.4, 1.0)
#: Fragment shader of a sphere imposter: discard outside the unit disk, darken towards the rim.
_SPHERE_SPLAT = """//VTK::Color::Impl
float dist = dot(offsetVCVSOutput.xy, offsetVCVSOutput.xy);
if (dist > 1.0) { discard; }
float shade = sqrt(1.0 - dist);
ambientColor *= shade;
diffuseColor *= shade;
"""


def render_points_png(path, positions, scalars=None, *, radius, categorical: bool | None = None,
                      scalar_range=None, size=(1024, 768), view_direction=OBLIQUE_VIEW,
                      view_up=(0.0, 0.0, 1.0), background=(1.0, 1.0, 1.0)) -> Path:
    """Render ``positions (M, 3)`` [m] as spheres of ``radius`` [m] (a number or ``(M,)``) to PNG.

    ``scalars (M,)`` colour the spheres: ``categorical`` (default: for integer or bool scalars)
    cycles ``qualitative_palette()`` (ids differing by less than 15 get distinct colours; negative
    ids are grey), otherwise the cool-to-warm map over ``scalar_range`` (default: min, max).  The
    camera looks along ``-view_direction`` (parallel projection) and frames all the spheres.
    """
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
        raise ValueError(f"positions has shape {x.shape}; expected (M, 3) with M > 0")
    m = len(x)
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (m,))
    if not np.all(r > 0):
        raise ValueError(f"radius must be > 0; got min {r.min()}")
    rgb = _colours(m, scalars, categorical, scalar_range)

    cloud = vtkPolyData()
    points = vtkPoints()
    points.SetData(numpy_support.numpy_to_vtk(x, deep=True))
    cloud.SetPoints(points)
    scale = numpy_support.numpy_to_vtk(np.ascontiguousarray(r), deep=True)
    scale.SetName("radius")
    colours = numpy_support.numpy_to_vtk(rgb, deep=True)
    colours.SetName("colour")
    cloud.GetPointData().AddArray(scale)
    cloud.GetPointData().SetScalars(colours)

    mapper = vtkPointGaussianMapper()  # one shaded sphere imposter (a quad) per point
    mapper.SetInputData(cloud)
    mapper.SetScaleArray("radius")
    mapper.SetScaleFactor(1.0)
    mapper.EmissiveOff()
    mapper.SetSplatShaderCode(_SPHERE_SPLAT)
    mapper.SetColorModeToDirectScalars()
    mapper.ScalarVisibilityOn()
    actor = vtkActor()
    actor.SetMapper(mapper)

    renderer = vtkRenderer()
    renderer.AddActor(actor)
    renderer.SetBackground(*background)
    window = _offscreen_window(size)
    window.AddRenderer(renderer)
    _frame_points(renderer.GetActiveCamera(), x, r, view_direction, view_up, size)
    renderer.ResetCameraClippingRange()
    window.Render()
    image = vtkWindowToImageFilter()
    image.SetInput(window)
    image.ReadFrontBufferOff()
    image.Update()
    path = Path(path)
    from pyotm.output.vtk import quiet_vtk

    with atomic_path(path) as tmp, quiet_vtk():
        writer = vtkPNGWriter()
        writer.SetFileName(str(tmp))
        writer.SetInputConnection(image.GetOutputPort())
        writer.Write()
        if writer.GetErrorCode():
            raise OSError(f"VTK could not write '{path}'")
    window.Finalize()
    return path


def _frame_points(camera, x, r, view_direction, view_up, size) -> None:
    """Parallel projection along ``view_direction`` that just frames every sphere."""
    d = np.asarray(view_direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    right = np.cross(np.asarray(view_up, dtype=np.float64), d)
    if np.linalg.norm(right) < 1e-12:
        raise ValueError(f"view_up={view_up} is parallel to view_direction={view_direction}")
    right /= np.linalg.norm(right)
    up = np.cross(d, right)
    u, v = x @ right, x @ up
    lo_u, hi_u, lo_v, hi_v = (u - r).min(), (u + r).max(), (v - r).min(), (v + r).max()
    depth = x @ d
    focal = 0.5 * (lo_u + hi_u) * right + 0.5 * (lo_v + hi_v) * up + depth.mean() * d
    extent = np.ptp(depth) + 2.0 * r.max()
    camera.ParallelProjectionOn()
    camera.SetFocalPoint(*focal)
    camera.SetPosition(*(focal + 2.0 * extent * d))
    camera.SetViewUp(*up)
    aspect = size[0] / size[1]
    camera.SetParallelScale(0.5 * 1.05 * max(hi_v - lo_v, (hi_u - lo_u) / aspect))


def offscreen_rendering_available() -> bool:
    """Whether VTK can find an OpenGL context here: an X/Wayland display, or libEGL / libOSMesa.

    Without one VTK cannot render (and may abort rather than raise), so callers (the CLI) check
    first and skip the PNGs with a warning.
    """
    return _has_display() or any(ctypes.util.find_library(lib) for lib in ("EGL", "OSMesa"))


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _offscreen_window(size) -> vtkRenderWindow:
    if not _has_display():
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    window = vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetSize(*size)
    return window


def _colours(m: int, scalars, categorical, scalar_range) -> np.ndarray:
    """(M, 3) uint8 colours of the points."""
    if scalars is None:
        return np.tile(np.array(qualitative_palette()[0], np.uint8), (m, 1))
    s = np.asarray(scalars)
    if s.shape != (m,):
        raise ValueError(f"scalars has shape {s.shape}; expected ({m},)")
    if categorical is None:
        categorical = np.issubdtype(s.dtype, np.integer) or s.dtype == np.bool_
    if categorical:
        palette = np.array(qualitative_palette(), np.uint8)
        ids = s.astype(np.int64)
        rgb = palette[np.mod(ids, len(palette))]
        rgb[ids < 0] = UNASSIGNED_RGB
        return rgb
    lo, hi = (np.nanmin(s), np.nanmax(s)) if scalar_range is None else scalar_range
    u = np.clip((s - lo) / (hi - lo) if hi > lo else np.zeros(m), 0.0, 1.0)
    table = cool_to_warm_table()
    return table[np.rint(u * (len(table) - 1)).astype(np.intp)]


def cool_to_warm_table(n: int = 256) -> np.ndarray:
    """(n, 3) uint8 diverging blue-grey-red colour map (Moreland 2009, ParaView's default)."""
    ctf = vtkColorTransferFunction()
    ctf.SetColorSpaceToDiverging()
    ctf.AddRGBPoint(0.0, 0.230, 0.299, 0.754)
    ctf.AddRGBPoint(1.0, 0.706, 0.016, 0.150)
    rgb = np.array([ctf.GetColor(v) for v in np.linspace(0.0, 1.0, n)])
    return np.rint(255.0 * rgb).astype(np.uint8)


def qualitative_palette() -> list[tuple[int, int, int]]:
    """15 distinct colours, RGB 0-255: ColorBrewer 'Set1' then 'Dark2', each without its grey."""
    series = vtkColorSeries()
    colours = []
    for scheme in (vtkColorSeries.BREWER_QUALITATIVE_SET1, vtkColorSeries.BREWER_QUALITATIVE_DARK2):
        series.SetColorScheme(scheme)
        colours += [tuple(series.GetColor(i)) for i in range(series.GetNumberOfColors() - 1)]
    return colours

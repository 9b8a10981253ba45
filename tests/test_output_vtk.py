"""VTK frames: exact round trip through VTK's own XML reader, file format, .pvd collection,
and the off-screen PNG renderer."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.util.vtkConstants import VTK_VERTEX
from vtkmodules.vtkIOImage import vtkPNGReader
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

from pyotm.errors import UserError
from pyotm.output import rundir
from pyotm.output.vtk import (FrameWriter, PvdSeries, material_point_fields, node_fields,
                              read_pvd, von_mises_stress, write_material_points, write_nodes)
from pyotm.state import MaterialPoints, Nodes


def read_vtu(path):
    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    pd = grid.GetPointData()
    arrays = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i))
              for i in range(pd.GetNumberOfArrays())}
    return grid, arrays


@pytest.fixture
def material_points():
    rng = np.random.default_rng(42)
    m = 257
    mp = MaterialPoints.undeformed(rng.random((m, 3)), rng.random(m) * 1e-9, 7900.0, 1e-3)
    mp.stress = rng.standard_normal((m, 3, 3)) * 1e8
    mp.failed = rng.random(m) < 0.3
    mp.internal["plastic_strain"] = rng.random(m)
    mp.internal["temperature"] = 300.0 + 100.0 * rng.random(m)
    return mp


def test_material_points_round_trip_exactly(tmp_path, material_points):
    mp = material_points
    rng = np.random.default_rng(1)
    fields = material_point_fields(mp, velocity=rng.standard_normal((len(mp), 3)),
                                   fragment_id=rng.integers(-1, 50, len(mp)).astype(np.int32))
    fields["F"] = mp.F + 1e-3 * rng.standard_normal((len(mp), 3, 3))
    path = write_material_points(tmp_path / "mp.vtu", mp, fields, time=1.25e-5)

    grid, arrays = read_vtu(path)
    assert grid.GetNumberOfPoints() == len(mp) == grid.GetNumberOfCells()
    assert list(vtk_to_numpy(grid.GetDistinctCellTypesArray())) == [VTK_VERTEX]
    assert np.array_equal(vtk_to_numpy(grid.GetCells().GetConnectivityArray()), np.arange(len(mp)))
    assert np.array_equal(vtk_to_numpy(grid.GetPoints().GetData()), mp.x)
    assert set(arrays) == set(fields) == {"mass", "volume", "failed", "von_mises_stress",
                                          "plastic_strain", "temperature", "velocity",
                                          "fragment_id", "F"}
    for name, values in fields.items():
        expected = np.asarray(values)
        if expected.dtype == bool:
            assert arrays[name].dtype == np.uint8
            expected = expected.astype(np.uint8)
        else:
            assert arrays[name].dtype == expected.dtype, name
        assert np.array_equal(arrays[name], expected.reshape(arrays[name].shape)), name
    assert arrays["F"].shape == (len(mp), 9)  # row-major xx, xy, xz, yx, ...
    assert np.array_equal(arrays["F"][:, 1], fields["F"][:, 0, 1])
    assert vtk_to_numpy(grid.GetFieldData().GetArray("TimeValue"))[0] == 1.25e-5


def test_nodes_round_trip_and_fixed_is_uint8(tmp_path):
    rng = np.random.default_rng(3)
    nodes = Nodes.at_rest(rng.random((40, 3)))
    nodes.v = rng.standard_normal((40, 3))
    nodes.mass = rng.random(40)
    nodes.fixed[::3, 2] = True
    grid, arrays = read_vtu(write_nodes(tmp_path / "n.vtu", nodes, node_fields(nodes)))
    assert np.array_equal(vtk_to_numpy(grid.GetPoints().GetData()), nodes.x)
    assert np.array_equal(arrays["velocity"], nodes.v)
    assert np.array_equal(arrays["mass"], nodes.mass)
    assert arrays["fixed"].dtype == np.uint8
    assert np.array_equal(arrays["fixed"], nodes.fixed.astype(np.uint8))


@pytest.mark.parametrize("compressor, vtk_name", [("zlib", "vtkZLibDataCompressor"),
                                                  ("lz4", "vtkLZ4DataCompressor")])
def test_file_is_compressed_appended_raw_binary(tmp_path, material_points, compressor, vtk_name):
    mp = material_points
    path = write_material_points(tmp_path / "mp.vtu", mp, {"mass": mp.mass, "zeros":
                                 np.zeros(len(mp))}, compressor=compressor)
    raw = path.read_bytes()
    header = raw[:raw.index(b"<AppendedData")].decode()
    assert f'compressor="{vtk_name}"' in header
    assert 'header_type="UInt64"' in header
    start = raw.index(b"<AppendedData")
    assert raw[start:raw.index(b"_", start)].strip() == b'<AppendedData encoding="raw">'
    assert 'format="ascii"' not in header and 'format="binary"' not in header  # all appended
    # compression works: the 257 zeros (2056 bytes of float64) add far fewer bytes to the file
    without = write_material_points(tmp_path / "b.vtu", mp, {"mass": mp.mass},
                                    compressor=compressor).stat().st_size
    assert len(raw) - without < 2056 // 4  # (the XML declaration of the array is ~150 bytes)
    _, arrays = read_vtu(path)
    assert np.array_equal(arrays["mass"], mp.mass)


def test_bad_fields_are_rejected_with_their_name(tmp_path, material_points):
    mp = material_points
    with pytest.raises(ValueError, match="field 'v'.*shape"):
        write_material_points(tmp_path / "a.vtu", mp, {"v": np.zeros((len(mp), 2))})
    with pytest.raises(ValueError, match="field 'n'.*shape"):
        write_material_points(tmp_path / "a.vtu", mp, {"n": np.zeros(len(mp) + 1)})
    with pytest.raises(ValueError, match="compressor"):
        write_material_points(tmp_path / "a.vtu", mp, {}, compressor="gzip")
    assert not any(tmp_path.iterdir())  # nothing, not even a temporary file, is left


def test_von_mises_of_known_stress_states():
    s = np.zeros((3, 3, 3))
    s[0, 0, 0] = 2.0e8                       # uniaxial: sigma_vm = |sigma|
    s[1, 0, 1] = s[1, 1, 0] = 1.0e8          # pure shear: sqrt(3) tau
    s[2] = -5.0e9 * np.eye(3)                # hydrostatic: 0
    assert np.allclose(von_mises_stress(s), [2.0e8, np.sqrt(3.0) * 1.0e8, 0.0], rtol=1e-14,
                       atol=1e-6)


def test_pvd_is_valid_after_every_frame_and_relative(tmp_path, material_points):
    mp = material_points
    nodes = Nodes.at_rest(np.random.default_rng(0).random((20, 3)))
    frames = FrameWriter(tmp_path, "cap")
    times = [0.0, 1e-6, 2.5e-6]
    for k, t in enumerate(times):
        frames.write(t, mp, {"mass": mp.mass}, nodes)
        # the .pvd on disk already lists every finished frame (as after a kill)
        entries = read_pvd(tmp_path / "cap.pvd")
        assert [e[0] for e in entries] == [tt for tt in times[:k + 1] for _ in range(2)]
    root = ET.parse(tmp_path / "cap.pvd").getroot()
    assert root.get("type") == "Collection"
    datasets = root.findall("Collection/DataSet")
    assert {(d.get("name"), d.get("part")) for d in datasets} == {("material_points", "0"),
                                                                 ("nodes", "1")}
    for d in datasets:
        assert not d.get("file").startswith("/")
        grid, _ = read_vtu(tmp_path / d.get("file"))
        assert grid.GetNumberOfPoints() == (len(mp) if d.get("name") == "material_points" else 20)
    assert float(datasets[-1].get("timestep")) == 2.5e-6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap.pvd", "frames"]  # no temp files


def test_pvd_rewrite_is_atomic(tmp_path, monkeypatch):
    pvd = PvdSeries(tmp_path / "run.pvd")
    pvd.add(0.0, "material_points", tmp_path / "frames" / "a.vtu")
    good = (tmp_path / "run.pvd").read_bytes()

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(ET.ElementTree, "write", crash)
    with pytest.raises(OSError, match="disk full"):
        pvd.add(1.0, "material_points", tmp_path / "frames" / "b.vtu")
    assert (tmp_path / "run.pvd").read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["run.pvd"]


def test_frames_resume_after_checkpoint(tmp_path, material_points):
    mp = material_points
    frames = FrameWriter(tmp_path, "cap")
    for t in (0.0, 1.0, 2.0, 3.0):
        frames.write(t, mp, {"mass": mp.mass})
    resumed = FrameWriter(tmp_path, "cap", resume_from=1.5)
    assert [e[0] for e in read_pvd(tmp_path / "cap.pvd")] == [0.0, 1.0]
    resumed.write(2.0, mp, {"mass": mp.mass * 2})
    entries = read_pvd(tmp_path / "cap.pvd")
    assert [e[0] for e in entries] == [0.0, 1.0, 2.0]
    assert entries[-1][2] == "frames/cap_mp_000002.vtu"
    _, arrays = read_vtu(tmp_path / entries[-1][2])
    assert np.array_equal(arrays["mass"], mp.mass * 2)


def read_png(path):
    reader = vtkPNGReader()
    reader.SetFileName(str(path))
    reader.Update()
    image = reader.GetOutput()
    nx, ny, _ = image.GetDimensions()
    return vtk_to_numpy(image.GetPointData().GetScalars()).reshape(ny, nx, -1)[..., :3]


def _offscreen():
    from pyotm.output.render import offscreen_rendering_available
    return offscreen_rendering_available()


needs_opengl = pytest.mark.skipif(not _offscreen(), reason="no display, libEGL or libOSMesa "
                                  "(docs/output.md says what to install)")


@needs_opengl
def test_render_headless_png_shows_spheres_of_their_radius(tmp_path):
    from pyotm.output.render import qualitative_palette, render_points_png

    # two unit spheres 3 m apart, seen side-on: the frame is 5 m wide, 2 m tall (+5% margin)
    path = render_points_png(tmp_path / "two.png", np.array([[0.0, 0, 0], [3.0, 0, 0]]),
                             np.array([0, 1]), radius=1.0, size=(400, 300),
                             view_direction=(0.0, -1.0, 0.0))
    rgb = read_png(path).astype(int)
    assert rgb.shape == (300, 400, 3)
    foreground = (rgb < 250).any(axis=-1)
    ys, xs = np.nonzero(foreground)
    scale = 0.5 * 1.05 * 5.0 / (400 / 300)  # parallel scale: half the frame height [m]
    diameter_px = 2.0 / (2.0 * scale) * 300
    assert abs((ys.max() - ys.min() + 1) - diameter_px) <= 2
    assert abs((xs.max() - xs.min() + 1) - 5.0 / (2.0 * scale * 400 / 300) * 400) <= 2
    assert abs(foreground.sum() - 2 * np.pi * (diameter_px / 2) ** 2) < 0.02 * foreground.sum()
    # the left sphere has palette colour 0, the right one colour 1 (shaded: same hue, darker)
    for half, colour in ((rgb[:, :200], qualitative_palette()[0]),
                         (rgb[:, 200:], qualitative_palette()[1])):
        fg = half[(half < 250).any(axis=-1)]
        brightest = fg[np.argmax(fg.sum(axis=1))]
        direction = np.asarray(colour) / np.linalg.norm(colour)
        assert np.dot(brightest / np.linalg.norm(brightest), direction) > 0.99


@needs_opengl
def test_render_continuous_scalars_and_inputs(tmp_path):
    from pyotm.output.render import cool_to_warm_table, render_points_png

    x = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    path = render_points_png(tmp_path / "c.png", x, np.array([10.0, 20.0]), radius=1.0,
                             size=(200, 150), view_direction=(0.0, -1.0, 0.0))
    rgb = read_png(path).astype(int)
    table = cool_to_warm_table()
    left, right = rgb[:, :100], rgb[:, 100:]
    assert left[..., 2].max() > left[..., 0][(left < 250).any(-1)].max()   # blue end
    assert right[..., 0][(right < 250).any(-1)].max() > right[..., 2][(right < 250).any(-1)].max()
    assert table[0, 2] > table[0, 0] and table[-1, 0] > table[-1, 2]
    with pytest.raises(ValueError, match="radius"):
        render_points_png(tmp_path / "d.png", x, radius=0.0)
    with pytest.raises(ValueError, match="scalars"):
        render_points_png(tmp_path / "d.png", x, np.zeros(3), radius=1.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.png"]


def test_frames_dir_matches_rundir_cleanup(tmp_path, material_points):
    """What FrameWriter writes in a run directory is recorded, so that
    prepare_run_dir(overwrite=True) cleans exactly that."""
    with rundir.open_run_dir(tmp_path):
        FrameWriter(tmp_path, "cap").write(0.0, material_points, {"mass": material_points.mass},
                                           Nodes.at_rest(np.zeros((2, 3))))
    (tmp_path / "notes.txt").write_text("mine")
    rundir.prepare_run_dir(tmp_path, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == [rundir.MANIFEST, "notes.txt"]


def test_empty_cloud_and_missing_pvd_on_resume(tmp_path):
    mp = MaterialPoints.undeformed(np.zeros((0, 3)), np.zeros(0), 7900.0, 1e-3)
    path = write_material_points(tmp_path / "e.vtu", mp, material_point_fields(mp))
    grid, arrays = read_vtu(path)
    assert grid.GetNumberOfPoints() == 0 and arrays["mass"].shape == (0,)
    assert read_pvd(PvdSeries(tmp_path / "new.pvd").path) == []  # valid before the first frame
    with pytest.raises(UserError, match="missing.pvd"):
        PvdSeries(tmp_path / "missing.pvd", resume_from=0.0)

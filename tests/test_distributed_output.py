"""The outputs of a distributed run (pyotm.output): a frame as one .vtu piece per rank and a
.pvtu, a checkpoint as one piece per rank, the nodes and a manifest written last.

Under ``mpiexec -n 2`` and ``-n 4`` (launched as in tests/test_distributed.py, whose helpers
and tolerance these tests share): the .pvtu frames of R ranks hold the points and point fields
of the one-rank run's .vtu frames, matched by their global ids, to ``RTOL``; the .pvd lists the
.pvtu; the pieces' checkpoint resumes on the same R, on one rank and on another R to the
uninterrupted run's tables, and the readers of the frames (zones, report) read the pieces.
Without MPI: the collective writers on two ranks emulated by two threads, a crash between the
pieces and the manifest, and a piece that cannot be written.
"""

from __future__ import annotations

import contextlib
import json
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOXML import (vtkXMLGenericDataObjectReader, vtkXMLPUnstructuredGridReader,
                                 vtkXMLUnstructuredGridReader)

from test_distributed import RTOL, _assert_same_run, _run, _run_script, needs_mpi
from thread_ranks import on_threads

from pyotm import report
from pyotm.errors import UserError
from pyotm.output import checkpoint, rundir
from pyotm.output.checkpoint import (MANIFEST, find_checkpoint, load_checkpoint,
                                     load_checkpoint_share, remove_distributed_checkpoint,
                                     save_checkpoint, save_distributed_checkpoint)
from pyotm.output.vtk import GLOBAL_ID, FrameWriter, read_frame, read_pvd
from pyotm.state import MaterialPoints, Nodes

#: the tiny cap to this end time [us] for the frames (erosion starts at about 5 us)
FRAMES_T_END_US = 6
#: the resumed runs: to RESUME_AT_US, then resumed to T_END_US
RESUME_AT_US, T_END_US = 5, 10


def _read(path: Path, reader) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Positions and point data of ``path`` through VTK's own ``reader`` (not pyotm's)."""
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    data = grid.GetPointData()
    return (vtk_to_numpy(grid.GetPoints().GetData()),
            {data.GetArrayName(i): vtk_to_numpy(data.GetArray(i))
             for i in range(data.GetNumberOfArrays())})


def _tiny(ranks: int, out: Path, t_end_us: float, *extra: str):
    done = _run(ranks, "run", "cap", "--resolution", "tiny", "--t-end", str(t_end_us),
                "--quiet", "--out", str(out), *extra)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def one_rank_frames(tmp_path_factory) -> Path:
    return _tiny(1, tmp_path_factory.mktemp("r1") / "run", FRAMES_T_END_US)


@pytest.fixture(scope="module")
def one_rank_run(tmp_path_factory) -> Path:
    return _tiny(1, tmp_path_factory.mktemp("r1_long") / "run", T_END_US)


# ------------------------------------------------------------------ frames under mpiexec
@needs_mpi
@pytest.mark.parametrize("ranks", [2, 4])
def test_the_pvtu_frames_of_r_ranks_hold_the_one_rank_frames(one_rank_frames, tmp_path, ranks):
    """Every material-point frame of R ranks, read by vtkXMLPUnstructuredGridReader from its
    .pvtu, holds the points and point fields of the one-rank frame (read by
    vtkXMLUnstructuredGridReader), matched by ``global_id``, to RTOL; each rank's piece holds
    its own points, every point once; the nodes frames are whole, as on one rank; the .pvd lists
    the .pvtu, and VTK's generic reader opens every file it lists."""
    out = _tiny(ranks, tmp_path / "run", FRAMES_T_END_US)
    mine, theirs = read_pvd(out / "cap.pvd"), read_pvd(one_rank_frames / "cap.pvd")
    assert [(name, Path(f).stem) for _, name, f in mine] == \
        [(name, Path(f).stem) for _, name, f in theirs]
    np.testing.assert_allclose([t for t, _, _ in mine], [t for t, _, _ in theirs], rtol=RTOL)
    for (_, name, file), (_, _, reference) in zip(mine, theirs):
        if name == "nodes":
            assert file == reference and file.endswith(".vtu")
            continue
        assert file.endswith(".pvtu") and reference.endswith(".vtu")
        pieces = [out / "frames" / p.get("Source")
                  for p in ET.parse(out / file).getroot().iter("Piece")]
        assert [p.name for p in pieces] == [f"{Path(file).stem}_rank{r:04d}.vtu"
                                            for r in range(ranks)]
        x, data = _read(out / file, vtkXMLPUnstructuredGridReader())
        x1, data1 = _read(one_rank_frames / reference, vtkXMLUnstructuredGridReader())
        ids = data.pop(GLOBAL_ID)
        assert np.array_equal(np.sort(ids), np.arange(len(x1)))  # every point once
        assert np.array_equal(np.concatenate([_read(p, vtkXMLUnstructuredGridReader())[1]
                                              [GLOBAL_ID] for p in pieces]), ids)
        assert data.keys() == data1.keys()
        scale = np.max(np.abs(x1))
        np.testing.assert_allclose(x, x1[ids], rtol=RTOL, atol=RTOL * scale, err_msg=file)
        for field, values in data1.items():
            assert data[field].dtype == values.dtype, field
            scale = np.max(np.abs(values), initial=0.0)
            np.testing.assert_allclose(data[field], values[ids], rtol=RTOL, atol=RTOL * scale,
                                       err_msg=f"{file}: {field}")
    last = [f for _, name, f in mine if name == "material_points"][-1]
    _, data = read_frame(out / last)  # pyotm's reader: the body's order
    _, data1 = read_frame(one_rank_frames / theirs[-2][2])
    assert np.array_equal(data["fragment_id"], data1["fragment_id"])  # the same fragments
    assert np.array_equal(data[GLOBAL_ID], np.arange(len(data1["mass"])))
    for _, _, file in mine:
        generic = vtkXMLGenericDataObjectReader()
        generic.SetFileName(str(out / file))
        generic.Update()
        assert generic.GetOutput().GetNumberOfPoints() > 0, file
    assert re.search(r"fragments_3d.png: the cap at t = ", (out / "report.txt").read_text())
    # the figure rank 0 drew from the body the ranks gathered is the one drawn from the last
    # checkpoint's pieces read whole
    drawn = (out / "fragments_3d.png").read_bytes()
    with rundir.RunDirectory(out, lock=False, adopt=report.OUTPUTS):
        report._render_fragments(out, report.last_checkpoint_body(out))
    assert (out / "fragments_3d.png").read_bytes() == drawn


@needs_mpi
def test_the_readers_of_frames_read_the_pieces(one_rank_frames, tmp_path):
    """pyotm.cases.cap.zones reads a two-rank run's .pvtu frames as the one-rank run's .vtu:
    the eroded mass by zone at every frame and the fragments' zones of origin, to RTOL."""
    from pyotm.cases.cap.zones import erosion_by_zone, fragments_of_origin, reference_radius

    out = _tiny(2, tmp_path / "run", FRAMES_T_END_US)
    r0 = reference_radius(out)
    mine, theirs = erosion_by_zone(out, r0), erosion_by_zone(one_rank_frames, r0)
    assert len(mine) == len(theirs) == len({t for t, _, _ in read_pvd(out / "cap.pvd")})
    for a, b in zip(mine, theirs):
        np.testing.assert_allclose(a["zones"], b["zones"], rtol=RTOL, atol=RTOL)
    assert any(row["eroded_mass_fraction"] > 0 for row in mine)
    np.testing.assert_allclose(fragments_of_origin(out, r0)[1],
                               fragments_of_origin(one_rank_frames, r0)[1], rtol=RTOL)


# ------------------------------------------------------------------ checkpoints under mpiexec
@needs_mpi
def test_a_checkpoint_of_two_ranks_is_pieces_and_resumes_on_two(one_rank_run, tmp_path):
    """Two ranks write a piece each, the nodes and the manifest (no checkpoint.npz); resumed on
    two ranks it gives the uninterrupted run's tables to RTOL, and the run writes its next
    checkpoints into the other slot of pieces."""
    out = _tiny(2, tmp_path / "run", RESUME_AT_US)
    manifest = json.loads((out / MANIFEST).read_text())
    assert not (out / "checkpoint.npz").exists()
    assert manifest["ranks"] == 2 and sum(manifest["points"]) == manifest["n_points"]
    assert [Path(p).name for p in manifest["pieces"]] == ["rank0000.npz", "rank0001.npz"]
    assert all((out / p).is_file() for p in (*manifest["pieces"], manifest["nodes"]))
    _, _, t, step, _ = load_checkpoint(out)
    assert (t, step) == (manifest["time"], manifest["step"])
    assert t >= RESUME_AT_US * 1e-6 * (1 - 1e-12)
    before = json.loads((out / "summary.json").read_text())["per_mpi_rank"]
    done = _run(2, "run", "--resume", str(out), "--t-end", str(T_END_US), "--quiet")
    assert done.returncode == 0, done.stderr
    _assert_same_run(one_rank_run, out)
    assert json.loads((out / MANIFEST).read_text())["step"] > step
    # each rank's own figures go on from the checkpoint's (the same two ranks)
    after = json.loads((out / "summary.json").read_text())["per_mpi_rank"]
    assert after["since_s"] == before["since_s"] == 0.0
    for key in ("wall_time_s", "neighbour_list_checks"):
        assert all(b > a for a, b in zip(before[key], after[key])), key


@needs_mpi
def test_pieces_resume_on_one_rank_and_a_whole_checkpoint_on_two(one_rank_run, tmp_path):
    """Any R resumes either form: the pieces of two ranks on one (which replaces them with
    checkpoint.npz), the checkpoint.npz of one rank on two (which replaces it with pieces),
    each to the uninterrupted run's tables to RTOL; --overwrite then deletes every piece."""
    two = _tiny(2, tmp_path / "two", RESUME_AT_US)
    done = _run(1, "run", "--resume", str(two), "--t-end", str(T_END_US), "--quiet")
    assert done.returncode == 0, done.stderr
    _assert_same_run(one_rank_run, two)
    assert (two / "checkpoint.npz").is_file() and not (two / MANIFEST).exists()
    assert not list((two / "checkpoint").glob("*/*.npz"))
    one = _tiny(1, tmp_path / "one", RESUME_AT_US)
    done = _run(2, "run", "--resume", str(one), "--t-end", str(T_END_US), "--quiet")
    assert done.returncode == 0, done.stderr
    _assert_same_run(one_rank_run, one)
    assert (one / MANIFEST).is_file() and not (one / "checkpoint.npz").exists()
    (one / "notes.txt").write_text("mine")
    _tiny(1, one, 0.5, "--overwrite")
    assert not (one / MANIFEST).exists() and not (one / "checkpoint").exists()
    assert (one / "notes.txt").read_text() == "mine"


@needs_mpi
def test_a_whole_checkpoint_with_the_body_eroded_resumes_on_two_ranks(tmp_path):
    """A one-process checkpoint at 30 us, a fifth of the mass discarded, resumed on two ranks to
    31 us: the tables of the one-process continuation to RTOL. The live points split the body
    unlike the construction's split, so a rank holds points past its construction's rows: the
    restore once read the lumped speed of its failed points from the construction's shape
    functions, past their rows (a crash, or garbage, at random)."""
    one, two = tmp_path / "one", tmp_path / "two"
    for out in (one, two):
        _tiny(1, out, 30)
    assert json.loads((one / "summary.json").read_text())["discarded_mass_fraction"] > 0.1
    for ranks, out in ((1, one), (2, two)):
        done = _run(ranks, "run", "--resume", str(out), "--t-end", "31", "--quiet", timeout=300)
        assert done.returncode == 0, done.stderr
    _assert_same_run(one, two)


@needs_mpi
def test_a_rank_killed_between_its_piece_and_the_manifest_leaves_the_previous_checkpoint(
        one_rank_run, tmp_path):
    """SIGKILL of rank 1 just after it has written its piece of the 12th checkpoint (5.5 us),
    before rank 0 can write the manifest: the run dies, the manifest still names the 11th
    checkpoint, whole, and two ranks resume from it to the uninterrupted run's tables."""
    out = tmp_path / "run"
    script = tmp_path / "kill_rank_1.py"
    script.write_text(
        "import os, signal, sys\n"
        "from pyotm import cli\n"
        "from pyotm.output import checkpoint\n"
        "real, pieces = checkpoint._save, [0]\n"
        "def save(path, arrays, meta):\n"
        "    result = real(path, arrays, meta)\n"
        "    if meta.get('format') == checkpoint.PIECE_FORMAT and meta.get('rank') == 1:\n"
        "        pieces[0] += 1\n"
        "        if pieces[0] == 12:\n"
        "            os.kill(os.getpid(), signal.SIGKILL)\n"
        "    return result\n"
        "checkpoint._save = save\n"
        f"sys.exit(cli.main(['run', 'cap', '--resolution', 'tiny', '--t-end', '{T_END_US}',\n"
        f"                   '--quiet', '--out', {str(out)!r}]))\n")
    done = _run_script(2, script)
    assert done.returncode != 0
    manifest = json.loads((out / MANIFEST).read_text())
    killed = np.load(out / "checkpoint" / ("1" if manifest["slot"] == "0" else "0") /
                     "rank0001.npz")
    assert json.loads(str(killed["__metadata__"]))["step"] > manifest["step"]  # written, unused
    frame_times = sorted({t for t, _, _ in read_pvd(out / "cap.pvd")})
    assert manifest["time"] == frame_times[10] and load_checkpoint(out)[2] == manifest["time"]
    done = _run(2, "run", "--resume", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    _assert_same_run(one_rank_run, out)
    assert not list(out.rglob("*.tmp"))


@needs_mpi
def test_a_checkpoint_of_two_ranks_resumes_on_four(one_rank_run, tmp_path):
    out = _tiny(2, tmp_path / "run", RESUME_AT_US)
    resumed_at = json.loads((out / MANIFEST).read_text())["time"]
    done = _run(4, "run", "--resume", str(out), "--t-end", str(T_END_US), "--quiet")
    assert done.returncode == 0, done.stderr
    _assert_same_run(one_rank_run, out)
    assert json.loads((out / MANIFEST).read_text())["ranks"] == 4
    # the four ranks' own figures count from the resume
    own = json.loads((out / "summary.json").read_text())["per_mpi_rank"]
    assert own["since_s"] == resumed_at and len(own["neighbour_list_builds"]) == 4


# ------------------------------------------------------------------ the writers, on threads
def _body(m: int = 40, seed: int = 0) -> tuple[Nodes, MaterialPoints]:
    rng = np.random.default_rng(seed)
    nodes = Nodes.at_rest(rng.random((12, 3)))
    nodes.v = rng.standard_normal((12, 3))
    mp = MaterialPoints.undeformed(rng.random((m, 3)), rng.random(m) * 1e-9, 7900.0, 2e-3)
    mp.F = mp.F + 1e-3 * rng.standard_normal((m, 3, 3))
    mp.energy_density = rng.random(m)
    mp.failed[::5] = True
    mp.internal = {"plastic_strain": rng.random(m), "flag": rng.integers(0, 3, m)}
    return nodes, mp


#: the global ids each of two ranks owns (not contiguous: a bisection's are not)
_OWNED = (np.arange(0, 40, 3), np.setdiff1d(np.arange(40), np.arange(0, 40, 3)))


def _own(mp: MaterialPoints, ids: np.ndarray) -> MaterialPoints:
    from pyotm.distributed import owned_points
    return owned_points(mp, ids)


def _checkpoint_on_two(run_dir: Path, nodes, mp, time, step):
    def save(ranks):
        ids = _OWNED[ranks.rank]
        with rundir.RunDirectory(run_dir) if ranks.is_root else contextlib.nullcontext():
            return save_distributed_checkpoint(run_dir, ranks, nodes=nodes,
                                               material_points=_own(mp, ids), global_ids=ids,
                                               time=time, step=step,
                                               extra={"dt": 1e-9, "h": np.ones(3)})
    return on_threads(2, save)


def _assert_same_state(loaded, nodes, mp, time, step):
    nodes2, mp2, t2, step2, extra = loaded
    assert (t2, step2) == (time, step) and extra["dt"] == 1e-9
    for name in ("x", "v", "mass"):
        assert getattr(nodes2, name).tobytes() == getattr(nodes, name).tobytes()
    for name in ("x", "F", "energy_density", "failed", "spacing"):
        a, b = getattr(mp2, name), getattr(mp, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
    assert mp2.internal.keys() == mp.internal.keys()
    for name in mp.internal:
        assert mp2.internal[name].tobytes() == mp.internal[name].tobytes()


def test_the_pieces_of_two_ranks_load_as_the_whole_body_bit_for_bit(tmp_path):
    nodes, mp = _body()
    results = _checkpoint_on_two(tmp_path, nodes, mp, 1.25e-6, 7)
    assert results == [tmp_path / MANIFEST] * 2
    assert find_checkpoint(tmp_path) == tmp_path / MANIFEST
    _assert_same_state(load_checkpoint(tmp_path), nodes, mp, 1.25e-6, 7)
    recorded = set((tmp_path / rundir.MANIFEST).read_text().split("\n"))
    assert {MANIFEST, "checkpoint/", "checkpoint/0/", "checkpoint/0/nodes.npz",
            "checkpoint/0/rank0000.npz", "checkpoint/0/rank0001.npz"} <= recorded


@pytest.mark.parametrize("size", [1, 2, 3])
def test_ranks_read_the_pieces_in_shares_that_make_the_whole_body(tmp_path, size, monkeypatch):
    """load_checkpoint_share on 1, 2 and 3 thread ranks of the pieces of two: rank r reads
    pieces r, r + R, ... (on 3 ranks the third reads none); the shares, in the order of their
    global ids, are bitwise the whole body at those ids, and each rank has the nodes."""
    nodes, mp = _body()
    _checkpoint_on_two(tmp_path, nodes, mp, 1.25e-6, 7)
    read = []
    real = checkpoint._read
    monkeypatch.setattr(checkpoint, "_read",
                        lambda path: read.append(Path(path).name) or real(path))
    results = on_threads(size, lambda ranks: load_checkpoint_share(tmp_path / MANIFEST, ranks))
    assert sorted(read) == sorted(["nodes.npz"] * size + ["rank0000.npz", "rank0001.npz"])
    for rank, result in enumerate(results):
        assert not isinstance(result, BaseException), result
        nodes2, share, t, step, extra = result
        expected_ids = np.sort(np.concatenate([_OWNED[p] for p in range(rank, 2, size)]
                                              or [np.zeros(0, int)]))
        assert share.n_points == len(mp) and np.array_equal(share.ids, expected_ids)
        _assert_same_state((nodes2, share.material_points, t, step, extra), nodes,
                           _own(mp, share.ids), 1.25e-6, 7)


def test_a_bad_piece_read_by_one_rank_stops_every_rank(tmp_path):
    """A truncated piece (read by rank 1 alone) and pieces that hold a point twice: the same
    CheckpointError on every rank, none waits for another."""
    nodes, mp = _body()
    _checkpoint_on_two(tmp_path, nodes, mp, 1.25e-6, 7)
    piece = tmp_path / "checkpoint" / "0" / "rank0001.npz"
    whole = piece.read_bytes()
    piece.write_bytes(whole[:len(whole) // 2])
    results = on_threads(2, lambda ranks: load_checkpoint_share(tmp_path / MANIFEST, ranks))
    assert all(isinstance(r, UserError) for r in results), results
    assert "rank0001.npz" in str(results[0]) and str(results[1]) == str(results[0])
    piece.write_bytes(whole)
    (tmp_path / "checkpoint" / "0" / "rank0000.npz").write_bytes(whole)  # rank 1's, twice
    results = on_threads(2, lambda ranks: load_checkpoint_share(tmp_path / MANIFEST, ranks))
    assert all(isinstance(r, UserError) and "each of its 40 material points once" in str(r)
               for r in results), results


def test_a_crash_between_the_pieces_and_the_manifest_keeps_the_previous_checkpoint(
        tmp_path, monkeypatch):
    """The second checkpoint's pieces are all written (into the other slot), then the manifest
    cannot be: every rank stops with one error, and the first checkpoint loads bit for bit."""
    nodes, mp = _body()
    _checkpoint_on_two(tmp_path, nodes, mp, 1.0e-6, 5)
    later_nodes, later = _body(seed=1)

    def crash(path, manifest):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(checkpoint, "write_manifest", crash)
    results = _checkpoint_on_two(tmp_path, later_nodes, later, 2.0e-6, 9)
    assert all(isinstance(r, UserError) for r in results), results
    assert "No space left on device" in str(results[0]) and str(results[1]) == str(results[0])
    for r in (0, 1):  # the new pieces are there, in the slot the manifest does not name
        assert np.load(tmp_path / "checkpoint" / "1" / f"rank000{r}.npz")["global_ids"].size
    _assert_same_state(load_checkpoint(tmp_path), nodes, mp, 1.0e-6, 5)
    monkeypatch.undo()
    _checkpoint_on_two(tmp_path, later_nodes, later, 2.0e-6, 9)  # the next one goes on
    _assert_same_state(load_checkpoint(tmp_path), later_nodes, later, 2.0e-6, 9)
    assert json.loads((tmp_path / MANIFEST).read_text())["slot"] == "1"


def test_a_piece_that_cannot_be_written_stops_every_rank_and_keeps_the_checkpoint(
        tmp_path, monkeypatch):
    nodes, mp = _body()
    _checkpoint_on_two(tmp_path, nodes, mp, 1.0e-6, 5)
    manifest = (tmp_path / MANIFEST).read_bytes()
    original = checkpoint._save

    def full_on_rank_1(path, arrays, meta):
        if meta.get("rank") == 1:
            with rundir.atomic_write(path):  # as np.savez would fail, in the temporary file
                raise OSError(28, "No space left on device")
        return original(path, arrays, meta)

    monkeypatch.setattr(checkpoint, "_save", full_on_rank_1)
    results = _checkpoint_on_two(tmp_path, *_body(seed=1), 2.0e-6, 9)
    assert all(isinstance(r, UserError) for r in results), results
    assert str(results[0]) == str(results[1]) and "rank0001.npz" in str(results[1])
    assert (tmp_path / MANIFEST).read_bytes() == manifest
    _assert_same_state(load_checkpoint(tmp_path), nodes, mp, 1.0e-6, 5)


def test_a_piece_of_another_checkpoint_is_named_not_loaded(tmp_path):
    """A manifest whose piece belongs to another step (a file copied over, a race with a
    writer) is refused in one line naming the piece."""
    nodes, mp = _body()
    _checkpoint_on_two(tmp_path, nodes, mp, 1.0e-6, 5)
    _checkpoint_on_two(tmp_path, nodes, mp, 2.0e-6, 6)  # slot 1
    shutil.copy(tmp_path / "checkpoint" / "0" / "rank0001.npz",
                tmp_path / "checkpoint" / "1" / "rank0001.npz")
    with pytest.raises(checkpoint.CheckpointError, match=r"rank0001.npz' is not a piece of the "
                                                         r"checkpoint .* step 5"):
        load_checkpoint(tmp_path)


def test_each_form_replaces_the_other_and_the_later_step_is_the_checkpoint(tmp_path):
    """A run that goes from one process to two ranks and back: the pieces remove the recorded
    checkpoint.npz once their manifest is written, checkpoint.npz removes the manifest and the
    pieces. Where both are there (a kill between the two), the later step is read; a
    checkpoint.npz pyotm has no record of writing is never removed."""
    nodes, mp = _body()

    def one_process(time, step):  # as pyotm.run checkpoints on one process
        with rundir.RunDirectory(tmp_path):
            save_checkpoint(tmp_path / "checkpoint.npz", nodes=nodes, material_points=mp,
                            time=time, step=step, extra={"dt": 1e-9, "h": np.ones(3)})
            remove_distributed_checkpoint(tmp_path)

    one_process(1.0e-6, 5)
    assert find_checkpoint(tmp_path) == tmp_path / "checkpoint.npz"
    _checkpoint_on_two(tmp_path, nodes, mp, 2.0e-6, 8)
    assert not (tmp_path / "checkpoint.npz").exists()
    assert load_checkpoint(tmp_path)[3] == 8
    one_process(3.0e-6, 11)
    assert not (tmp_path / MANIFEST).exists()
    assert not list((tmp_path / "checkpoint").glob("*/*.npz"))
    _assert_same_state(load_checkpoint(tmp_path), nodes, mp, 3.0e-6, 11)
    _checkpoint_on_two(tmp_path, nodes, mp, 4.0e-6, 12)
    for step, expected in ((13, "checkpoint.npz"), (3, MANIFEST)):
        (tmp_path / "checkpoint.npz").unlink(missing_ok=True)
        save_checkpoint(tmp_path / "checkpoint.npz", nodes=nodes, material_points=mp,
                        time=1e-6 * step, step=step, extra={"dt": 1e-9})
        assert find_checkpoint(tmp_path) == tmp_path / expected
    record = tmp_path / rundir.MANIFEST  # checkpoint.npz no longer recorded as pyotm's
    record.write_text("".join(f"{line}\n" for line in record.read_text().splitlines()
                              if line != "checkpoint.npz"))
    _checkpoint_on_two(tmp_path, nodes, mp, 5.0e-6, 14)
    assert (tmp_path / "checkpoint.npz").is_file() and load_checkpoint(tmp_path)[3] == 14


def test_frames_of_two_thread_ranks_read_back_as_the_whole_body(tmp_path):
    """FrameWriter on two ranks: the pieces of each rank's points, the .pvtu that names them
    (read by vtkXMLPUnstructuredGridReader) and a .pvd that lists it; pyotm's read_frame gives
    the whole body's arrays in its order, in each of two frames."""
    nodes, mp = _body()
    fields = {"mass": mp.mass, "failed": mp.failed, "F": mp.F, "flag": mp.internal["flag"]}

    def write(ranks):
        with rundir.RunDirectory(tmp_path) if ranks.is_root else contextlib.nullcontext():
            frames = FrameWriter(tmp_path, "cap", ranks=ranks)
            ids = _OWNED[ranks.rank]
            for time in (1e-6, 2e-6):
                frames.write(time, _own(mp, ids), {k: v[ids] for k, v in fields.items()}, nodes,
                             global_ids=ids)
            return frames.frame

    assert on_threads(2, write) == [2, 2]
    entries = read_pvd(tmp_path / "cap.pvd")
    assert [(t, name, f) for t, name, f in entries] == [
        (1e-6, "material_points", "frames/cap_mp_000000.pvtu"),
        (1e-6, "nodes", "frames/cap_nodes_000000.vtu"),
        (2e-6, "material_points", "frames/cap_mp_000001.pvtu"),
        (2e-6, "nodes", "frames/cap_nodes_000001.vtu")]
    for frame in ("000000", "000001"):
        path = tmp_path / "frames" / f"cap_mp_{frame}.pvtu"
        x, data = _read(path, vtkXMLPUnstructuredGridReader())
        assert np.array_equal(data[GLOBAL_ID], np.concatenate(_OWNED))
        assert np.array_equal(x, mp.x[np.concatenate(_OWNED)])
        x, data = read_frame(path)
        assert np.array_equal(x, mp.x) and np.array_equal(data[GLOBAL_ID], np.arange(len(mp)))
        assert np.array_equal(data["F"], mp.F.reshape(-1, 9))
        assert np.array_equal(data["failed"], mp.failed.view(np.uint8))
        assert np.array_equal(data["flag"], mp.internal["flag"])
        generic = vtkXMLGenericDataObjectReader()
        generic.SetFileName(str(path))
        generic.Update()
        assert generic.GetOutput().GetFieldData().GetArray("TimeValue").GetValue(0) == \
            float(frame[-1]) * 1e-6 + 1e-6
    recorded = set((tmp_path / rundir.MANIFEST).read_text().split("\n"))
    assert {"frames/cap_mp_000000.pvtu", "frames/cap_mp_000000_rank0000.vtu",
            "frames/cap_mp_000000_rank0001.vtu", "frames/cap_nodes_000000.vtu"} <= recorded


def test_a_piece_of_a_frame_that_cannot_be_written_stops_every_rank(tmp_path, monkeypatch):
    """Rank 1's piece hits a full disk: both ranks stop with its one-line error, and the .pvd
    does not list the frame."""
    from pyotm.output import vtk

    nodes, mp = _body()
    original = vtk.write_material_points

    def full(path, *args, **kwargs):
        if path.name.endswith("_rank0001.vtu"):
            raise OSError(28, "No space left on device", str(path))
        return original(path, *args, **kwargs)

    monkeypatch.setattr(vtk, "write_material_points", full)

    def write(ranks):
        with rundir.RunDirectory(tmp_path) if ranks.is_root else contextlib.nullcontext():
            ids = _OWNED[ranks.rank]
            FrameWriter(tmp_path, "cap", ranks=ranks).write(
                1e-6, _own(mp, ids), {"mass": mp.mass[ids]}, nodes, global_ids=ids)

    results = on_threads(2, write)
    assert all(isinstance(r, UserError) for r in results), results
    assert str(results[0]) == str(results[1]) and "_rank0001.vtu" in str(results[0])
    assert "No space left on device" in str(results[0])
    assert read_pvd(tmp_path / "cap.pvd") == []


def test_read_frame_names_a_missing_piece(tmp_path):
    nodes, mp = _body()

    def write(ranks):
        ids = _OWNED[ranks.rank]
        FrameWriter(tmp_path, "cap", ranks=ranks).write(1e-6, _own(mp, ids), {"mass": mp.mass[ids]},
                                                        global_ids=ids)

    on_threads(2, write)
    (tmp_path / "frames" / "cap_mp_000000_rank0001.vtu").unlink()
    with pytest.raises(UserError, match="cap_mp_000000_rank0001.vtu' does not exist"):
        read_frame(tmp_path / "frames" / "cap_mp_000000.pvtu")

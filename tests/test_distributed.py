"""The distributed run (pyotm.distributed): the points split between MPI ranks, the nodes whole
on every rank. R = 2 and R = 4 (oversubscribed) reproduce R = 1 to round-off on the tiny cap,
a checkpoint of R ranks resumes on another number, bad input and a failing rank end every rank.

The MPI tests start ``mpiexec`` (the mpich wheel's, beside this Python, or the PATH's) on this
Python; they are skipped where mpi4py is not installed (``pip install ".[mpi]"``).

The tolerance: the ranks differ from one rank only in the order in which the nodal mass and
forces of their points are added (one rank adds them in chunks of point ids, R ranks add their
sums), 1 ulp of a nodal force a step. That perturbation grows like any other in a fracturing
body; on the tiny cap to 40 us it reaches 1e-14 of the witness velocity and the energies (the
measurement of docs/parallel.md), so ``RTOL`` = 1e-9 leaves five orders of magnitude, and an
erosion decision taken within round-off of G_c, which would change the answer by a point, has
not happened in these runs: the steps, the fragment count and the eroded points are equal.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyotm import cli
from pyotm.distributed import Partition, Ranks
from pyotm.errors import UserError
from pyotm.output.rundir import MANIFEST

RTOL = 1e-9
#: the tiny cap to this end time [us]: erosion starts at about 5 us
T_END_US = 10
HAS_MPI = importlib.util.find_spec("mpi4py") is not None


def _mpiexec() -> str | None:
    beside = Path(sys.executable).parent / "mpiexec"
    return str(beside) if beside.is_file() else shutil.which("mpiexec")


needs_mpi = pytest.mark.skipif(not HAS_MPI or _mpiexec() is None,
                               reason="mpi4py and mpiexec (pip install '.[mpi]') are not installed")


def _run(ranks: int, *args, timeout: float = 600) -> subprocess.CompletedProcess:
    """``pyotm`` on ``ranks`` MPI ranks (1: without mpiexec), one thread each."""
    command = [sys.executable, "-m", "pyotm.cli", *args]
    if ranks > 1:
        command = [_mpiexec(), "-n", str(ranks), *command]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env)


def _run_script(ranks: int, script: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """The Python ``script`` on ``ranks`` MPI ranks, one thread each."""
    return subprocess.run([_mpiexec(), "-n", str(ranks), sys.executable, str(script)],
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})


def _table(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return {name: np.array([float(r[k]) for r in rows[1:]])
            for k, name in enumerate(rows[0]) if name not in ("fragment",)}


def _assert_same_run(a: Path, b: Path,
                     names=("velocity.csv", "erosion.csv", "energies.csv", "fragments.csv")):
    for name in names:
        ta, tb = _table(a / name), _table(b / name)
        assert ta.keys() == tb.keys()
        for column in ta:
            assert len(ta[column]) == len(tb[column]), (name, column)
            scale = np.max(np.abs(ta[column][np.isfinite(ta[column])]), initial=0.0)
            np.testing.assert_allclose(tb[column], ta[column], rtol=RTOL, atol=RTOL * scale,
                                       err_msg=f"{name}: {column}")


@pytest.fixture(scope="module")
def one_rank(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("r1") / "run"
    done = _run(1, "run", "cap", "--resolution", "tiny", "--t-end", str(T_END_US), "--quiet",
                "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


@needs_mpi
@pytest.mark.parametrize("ranks", [2, 4])
def test_ranks_reproduce_one_rank_on_the_tiny_cap(one_rank, tmp_path, ranks):
    """mpiexec -n R pyotm run cap: the witness, erosion, energies and fragment tables of R = 1
    to RTOL (the steps and fragments equal), written once, by rank 0; the frames of the one
    rank, the points' as a piece per rank and a .pvtu (their contents:
    tests/test_distributed_output.py); the summary says R."""
    import json

    out = tmp_path / "run"
    done = _run(ranks, "run", "cap", "--resolution", "tiny", "--t-end", str(T_END_US), "--quiet",
                "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("done:") == 1 and done.stderr == ""  # rank 0 reports
    _assert_same_run(one_rank, out)
    summary, reference = (json.loads((d / "summary.json").read_text()) for d in (out, one_rank))
    assert summary["mpi_ranks"] == ranks and reference["mpi_ranks"] == 1
    for key in ("n_steps", "n_fragments", "n_material_points", "n_nodes"):
        assert summary[key] == reference[key], key
    # every rank's own phase times and counters; the run's are the largest of them
    own = summary["per_mpi_rank"]
    assert reference["per_mpi_rank"] is None and own["since_s"] == 0.0
    keys = ("wall_time_s", "neighbour_list_builds", "neighbour_list_checks",
            "epsilon_list_builds", "mpi_payload_bytes_per_step", "mpi_ghost_nodes_per_step",
            "mpi_ghost_points_per_step")
    for key in keys:
        assert len(own[key]) == ranks, key
    assert len(summary["peak_rss_mb_per_rank"]) == ranks
    for key in keys:
        assert summary[key] == max(own[key]), key
    assert min(own["neighbour_list_builds"]) >= 1 and min(own["mpi_payload_bytes_per_step"]) > 0
    # the halos: some nodes and points of other ranks, far fewer nodes than the mesh's
    assert 0 < min(own["mpi_ghost_nodes_per_step"]) < summary["n_nodes"] / 2
    assert min(own["mpi_ghost_points_per_step"]) > 0
    assert summary["phase_seconds"].keys() == own["phase_seconds"].keys()
    for phase, seconds in summary["phase_seconds"].items():
        assert seconds == max(own["phase_seconds"][phase]) > 0, phase
    import re
    pieces = [re.sub(r"_mp_(\d+)\.vtu$", rf"_mp_\1{suffix}", p.name)
              for p in (one_rank / "frames").iterdir() for suffix in
              ((".pvtu", *(f"_rank{r:04d}.vtu" for r in range(ranks))) if "_mp_" in p.name
               else (".vtu",))]  # the points' frames as a piece per rank and a .pvtu
    assert sorted(p.name for p in (out / "frames").iterdir()) == sorted(pieces)
    files, times = ([re.findall(pattern, (d / "cap.pvd").read_text()) for d in (out, one_rank)]
                    for pattern in (r'file="([^"]+)"', r'timestep="([^"]+)"'))
    assert files[0] == [re.sub(r"_mp_(\d+)\.vtu$", r"_mp_\1.pvtu", f) for f in files[1]]
    # the frames' times: the run's, to round-off
    np.testing.assert_allclose(np.array(times[0], float), np.array(times[1], float), rtol=RTOL)
    # the last frame, a piece from every rank with the fragments of its points: one rank's
    from pyotm.output.vtk import read_frame

    (x, data), (x1, data1) = (read_frame(d / [n for n in f if "_mp_" in n][-1])
                              for d, f in ((out, files[0]), (one_rank, files[1])))
    assert np.array_equal(data["fragment_id"], data1["fragment_id"])
    assert len(np.unique(data1["fragment_id"][data1["fragment_id"] >= 0])) == \
        summary["n_fragments"] + summary["n_single_point_fragments"]
    np.testing.assert_allclose(x, x1, rtol=RTOL, atol=RTOL * np.abs(x1).max())
    velocity, velocity1 = data["velocity"], data1["velocity"]
    np.testing.assert_allclose(velocity, velocity1, rtol=RTOL, atol=RTOL * np.abs(velocity1).max())


def _on_one_and_two_ranks(tmp_path: Path, tables, case: str, *args) -> tuple[dict, dict]:
    """``pyotm run CASE --resolution tiny ARGS`` on 1 and on 2 ranks (in tmp_path/r1, r2): the
    ``tables`` of the two to RTOL, row for row; their summaries."""
    for ranks in (1, 2):
        done = _run(ranks, "run", case, "--resolution", "tiny", *args, "--quiet",
                    "--out", str(tmp_path / f"r{ranks}"))
        assert done.returncode == 0, done.stderr
    _assert_same_run(tmp_path / "r1", tmp_path / "r2", tables)
    return tuple(json.loads((tmp_path / f"r{r}" / "summary.json").read_text()) for r in (1, 2))


@needs_mpi
def test_the_example_script_runs_on_two_ranks(tmp_path):
    """``mpiexec -n 2 python examples/run_cap.py ...``, as the README says: a run on 2 ranks."""
    script = Path(__file__).resolve().parent.parent / "examples" / "run_cap.py"
    out = tmp_path / "run"
    done = subprocess.run([_mpiexec(), "-n", "2", sys.executable, str(script), "--resolution",
                           "tiny", "--t-end", "1", "--quiet", "--out", str(out)],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "summary.json").read_text())["mpi_ranks"] == 2


@needs_mpi
def test_a_sector_of_the_cap_on_two_ranks_is_one_rank_s(tmp_path):
    """A 120-degree sector of the tiny cap (its cut faces on symmetry planes, whose nodes each
    rank constrains and books for the nodes it owns) to 10 us on 2 ranks: the witness, erosion,
    energy and fragment tables of one rank to RTOL, the steps equal."""
    config = tmp_path / "sector.toml"
    config.write_text("[geometry]\nsector_deg = 120.0\n")
    one, two = _on_one_and_two_ranks(tmp_path, ("velocity.csv", "erosion.csv", "energies.csv",
                                                "fragments.csv"),
                                     "cap", "--t-end", "10", "--config", str(config))
    assert one["n_steps"] == two["n_steps"] and two["mpi_ranks"] == 2


@needs_mpi
def test_the_taylor_bar_on_two_ranks_is_one_rank_s(tmp_path):
    """The Taylor bar (the averaged nodal pressure of Bonet & Burton: nodal volumes lumped from
    the points of every rank) to 5 us on 2 ranks: the shape, wall-force and energy tables of
    one rank to RTOL, the steps equal. With each rank's volumes alone (the pressure averaged at
    the nodes its points reach from its own points only) the tables were 4e-7 off at 5 us, and
    to 80 us the bar took 13,865 steps against 13,818, its final length 0.19 % off."""
    one, two = _on_one_and_two_ranks(tmp_path, ("shape.csv", "wall_force.csv", "energies.csv"),
                                     "taylor", "--t-end", "5")
    assert len(_table(tmp_path / "r1" / "shape.csv")["t_s"]) > 100
    assert one["n_steps"] == two["n_steps"] and two["mpi_ranks"] == 2
    for key in ("final_length_mm", "impact_face_radius_mm", "max_plastic_strain"):
        np.testing.assert_allclose(two[key], one[key], rtol=RTOL, err_msg=key)


@needs_mpi
def test_kalthoffs_plate_on_two_ranks_is_one_rank_s(tmp_path):
    """Kalthoff's plate to 40 us (its crack starts at about 22 us) on 2 ranks: the crack path,
    erosion and energy tables of one rank to RTOL, the same points failed at the same steps."""
    one, two = _on_one_and_two_ranks(tmp_path, ("crack.csv", "erosion.csv", "energies.csv"),
                                     "kalthoff", "--t-end", "40")
    assert one["n_steps"] == two["n_steps"] and one["n_crack_points"] == two["n_crack_points"] > 0
    np.testing.assert_allclose(two["crack_initiation_time_us"], one["crack_initiation_time_us"],
                               rtol=RTOL)


@needs_mpi
def test_no_rank_keeps_the_whole_body_once_it_has_its_share(tmp_path):
    """The body the case builds is let go on every rank once the rank holds its own points:
    no reference to it outlives the split (the paper cap on 2 ranks: 145 MB a rank)."""
    script = tmp_path / "body.py"
    script.write_text(
        "import gc, sys, weakref\n"
        "from pyotm import cli, run, solver\n"
        "bodies = []\n"
        "split = solver.Simulation._distribute\n"
        "def distribute(self, body):\n"
        "    bodies.append(weakref.ref(body))\n"
        "    split(self, body)\n"
        "solver.Simulation._distribute = distribute\n"
        "loop = run._time_loop\n"
        "def time_loop(sim, *args, **kwargs):\n"
        "    gc.collect()\n"
        "    print(f'rank {sim.ranks.rank}: body alive {bodies[0]() is not None}', flush=True)\n"
        "    return loop(sim, *args, **kwargs)\n"
        "run._time_loop = time_loop\n"
        f"sys.exit(cli.main(['run', 'cap', '--resolution', 'tiny', '--t-end', '0.2', '--quiet',\n"
        f"                   '--out', {str(tmp_path / 'run')!r}]))\n")
    done = _run_script(2, script)
    assert done.returncode == 0, done.stderr
    # the ranks share one pipe, so their lines may interleave: each rank's report, wherever it is
    reports = re.findall(r"rank (\d+): body alive (True|False)", done.stdout)
    assert sorted(reports) == [("0", "False"), ("1", "False")], done.stdout


@needs_mpi
def test_a_checkpoint_of_two_ranks_resumes_on_one_and_on_four(one_rank, tmp_path):
    """The checkpoint holds the whole body (gathered by rank 0), so any number of ranks resumes
    it: R = 2 to 5 us, then R = 4 (and, from a copy, R = 1) to 10 us give the uninterrupted
    run's tables to RTOL."""
    first = tmp_path / "run"
    done = _run(2, "run", "cap", "--resolution", "tiny", "--t-end", "5", "--quiet",
                "--out", str(first))
    assert done.returncode == 0, done.stderr
    copy = tmp_path / "copy"
    shutil.copytree(first, copy)
    for ranks, out in ((4, first), (1, copy)):
        done = _run(ranks, "run", "--resume", str(out), "--t-end", str(T_END_US), "--quiet")
        assert done.returncode == 0, done.stderr
        _assert_same_run(one_rank, out)


@needs_mpi
def test_re_balancing_during_the_run_keeps_the_answer(one_rank, tmp_path):
    """``[run] rebalance_imbalance = 0``: the points are split again at every frame where the
    ranks' live points differ at all (on the tiny cap to 10 us: once, at 1 us, where the first
    split's cut had left the ranks one point apart); the tables of one rank to RTOL all the
    same."""
    import json

    config = tmp_path / "rebalance.toml"
    config.write_text("[run]\nrebalance_imbalance = 0.0\nframes = 10\n")
    out = tmp_path / "run"
    done = _run(2, "run", "cap", "--resolution", "tiny", "--t-end", str(T_END_US), "--quiet",
                "--config", str(config), "--out", str(out))
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mpi_rebalances"] >= 1, summary["mpi_rebalances"]
    # only the points that changed rank moved
    moved = summary["mpi_rebalanced_points"]
    assert 0 < moved < summary["mpi_rebalances"] * summary["n_material_points"], moved
    _assert_same_run(one_rank, out)


@needs_mpi
def test_bad_input_on_two_ranks_is_one_line_from_rank_0_and_exit_2_everywhere(tmp_path):
    out = tmp_path / "run"
    done = _run(2, "run", "cap", "--resolution", "nonsense", "--quiet", "--out", str(out))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pyotm: error:") and "nonsense" in lines[0]
    assert not out.exists()


#: the step at which the failing-rank tests raise, after erosion has started (tiny cap, 8 us)
FAIL_AT_STEP = 50


def _failing_run(tmp_path: Path, name: str, rank: int) -> Path:
    """A script that runs the tiny cap to 8 us with a SimulationError raised on ``rank`` alone
    (the others wait for it in the next collective) at step FAIL_AT_STEP; its run directory."""
    script = tmp_path / f"{name}.py"
    script.write_text(
        "import sys\n"
        "from pyotm import cli, solver\n"
        "from pyotm.errors import SimulationError\n"
        "original = solver.Simulation.constitutive_update\n"
        "def broken(self, dt):\n"
        "    original(self, dt)\n"
        f"    if self.ranks.rank == {rank} and self.step_count == {FAIL_AT_STEP}:\n"
        "        raise SimulationError('constitutive update of material point 7 gave NaN',\n"
        "                              step=self.step_count, time=self.time, point=7)\n"
        "solver.Simulation.constitutive_update = broken\n"
        f"sys.exit(cli.main(['run', 'cap', '--resolution', 'tiny', '--t-end', '8', '--quiet',\n"
        f"                   '--out', {str(tmp_path / name)!r}]))\n")
    return script


@needs_mpi
@pytest.mark.parametrize("failing", [1, 0])
def test_a_rank_that_fails_ends_every_rank_without_a_hang(tmp_path, failing):
    """A SimulationError on one rank alone: the failing rank says so in one line and MPI_Abort
    ends every rank with a non-zero status. Before, it writes the summary and the report as
    one process that fails at the same step does: its observers' entries from the last good
    checkpoint (the whole body read from the pieces) and the tables of the run directory;
    summary entries and tables those of the one process to RTOL, the counts equal."""
    done = _run_script(2, _failing_run(tmp_path, "run", rank=failing))
    assert done.returncode != 0
    assert f"the simulation stopped on MPI rank {failing}: constitutive update of material point 7" \
        in done.stderr
    one = subprocess.run([sys.executable, str(_failing_run(tmp_path, "one", rank=0))],
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert one.returncode != 0 and "material point 7" in one.stderr
    # the failing rank wrote the summary, and recorded it as pyotm's in the run directory
    summary, reference = (json.loads((tmp_path / d / "summary.json").read_text())
                          for d in ("run", "one"))
    assert summary["status"] == "failed" and summary["failed_on_mpi_rank"] == failing, summary
    assert "material point 7" in summary["error"] and summary["mpi_ranks"] == 2
    assert summary["n_steps"] == FAIL_AT_STEP == reference["n_steps"]
    assert summary["parameters"]["config"]["case"]["name"] == "cap"
    entries = ("v_mid_final_m_per_s", "eroded_mass_fraction", "discarded_mass_fraction",
               "drive_work_J", "fragment_radius_mean_mm", "fragment_radius_volume_weighted_mm")
    for key in entries:
        np.testing.assert_allclose(summary[key], reference[key], rtol=RTOL, err_msg=key)
    assert 0 < reference["eroded_mass_fraction"] < 1 and reference["n_fragments"] >= 1
    for key in ("n_fragments", "n_single_point_fragments", "witness_eroded"):
        assert summary[key] == reference[key], key
    _assert_same_run(tmp_path / "one", tmp_path / "run")
    recorded = (tmp_path / "run" / MANIFEST).read_text().splitlines()
    for name in ("summary.json", "fragments.csv", "velocity.csv"):
        assert name in recorded, name
    assert "status: failed" in (tmp_path / "run" / "report.txt").read_text()  # the rank's


@needs_mpi
def test_a_defect_on_one_rank_ends_every_rank_without_a_hang(tmp_path):
    """An exception that no code expects (a defect: here a RuntimeError) on rank 1 alone, the
    other rank waiting in the next collective: rank 1 says so in one line, with its traceback,
    and MPI_Abort ends both ranks with a non-zero status, at once."""
    script = tmp_path / "defect.py"
    script.write_text(
        "import sys\n"
        "from pyotm import cli, solver\n"
        "original = solver.Simulation.erode\n"
        "def broken(self):\n"
        "    if self.ranks.rank == 1 and self.step_count == 20:\n"
        "        raise RuntimeError('a defect')\n"
        "    original(self)\n"
        "solver.Simulation.erode = broken\n"
        f"sys.exit(cli.main(['run', 'cap', '--resolution', 'tiny', '--t-end', '8', '--quiet',\n"
        f"                   '--out', {str(tmp_path / 'run')!r}]))\n")
    done = _run_script(2, script, timeout=120)
    assert done.returncode != 0
    assert "pyotm: internal error on MPI rank 1: RuntimeError: a defect; ending every rank" \
        in done.stderr
    assert "Traceback" in done.stderr


@needs_mpi
@pytest.mark.parametrize("ranks", [2, 3])
def test_the_ghosts_are_every_intact_point_within_reach_with_current_values(tmp_path, ranks):
    """PointHalo.exchange on R ranks, random points in a curved slab (a shell's part), a third
    of them failed: every intact point within ``reach`` of a rank's intact points (brute force
    over the whole body) is current on it, with its exact position and W, and no failed or own
    point is a ghost."""
    script = tmp_path / "halo.py"
    script.write_text(
        "import numpy as np\n"
        "from scipy.spatial import cKDTree\n"
        "from mpi4py import MPI\n"
        "from pyotm.distributed import GlobalPoints, Partition, PointHalo, Ranks\n"
        "rng = np.random.default_rng(11)\n"
        "m, reach = 3000, 0.04\n"
        "u = rng.random((m, 3))\n"
        "x = np.column_stack([u[:, 0], u[:, 1], 0.3 * (u[:, 0] - 0.5) ** 2 + 0.02 * u[:, 2]])\n"
        "w = rng.random(m)\n"
        "intact = rng.random(m) > 0.33\n"
        "ranks = Ranks(MPI.COMM_WORLD)\n"
        "part = Partition(ranks, x, np.ones(m, dtype=bool))\n"
        "body = GlobalPoints(x=np.zeros((m, 3)), mass=np.ones(m), energy_density=np.zeros(m),\n"
        "                    failed=~intact)\n"
        "own = part.owned\n"
        "current = PointHalo(part, reach).exchange(x[own], w[own], intact[own], body)\n"
        "mine = own[intact[own]]\n"
        "near = np.zeros(m, dtype=bool)\n"
        "for row in cKDTree(x).query_ball_point(x[mine], reach):\n"
        "    near[row] = True\n"
        "near &= intact\n"
        "assert np.all(current[near]), np.count_nonzero(near & ~current)\n"
        "assert np.array_equal(body.x[current], x[current])\n"
        "assert np.array_equal(body.energy_density[current], w[current])\n"
        "ghosts = current & ~part.owned_mask\n"
        "assert np.all(intact[ghosts]) and np.any(ghosts)\n"
        "print('halo ok', ranks.rank, np.count_nonzero(ghosts), flush=True)\n")
    done = _run_script(ranks, script)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("halo ok") == ranks, done.stdout


@needs_mpi
@pytest.mark.parametrize("ranks", [2, 3])
def test_a_point_held_stale_lies_beyond_reach_where_it_is_and_where_it_is_held(tmp_path, ranks):
    """PointHalo.exchange over steps of random motion (every step a fifth of the points jump by
    up to 0.3, a few fail): on every rank, every intact point whose true position or the
    position the rank holds lies within ``reach`` of the box of its intact points is current,
    bitwise, and every other point is held where it was last sent (or at the split)."""
    script = tmp_path / "held.py"
    script.write_text(
        "import numpy as np\n"
        "from mpi4py import MPI\n"
        "from pyotm.distributed import GlobalPoints, Partition, PointHalo, Ranks\n"
        "rng = np.random.default_rng(5)\n"
        "m, reach, steps = 2000, 0.05, 8\n"
        "x = rng.random((m, 3)) * [1.0, 1.0, 0.1]\n"
        "w = rng.random(m)\n"
        "failed = np.zeros(m, dtype=bool)\n"
        "ranks = Ranks(MPI.COMM_WORLD)\n"
        "part = Partition(ranks, x, np.ones(m, dtype=bool))\n"
        "own = part.owned\n"
        "body = GlobalPoints(x=x.copy(), mass=np.ones(m), energy_density=np.zeros(m), failed=failed.copy())\n"
        "halo = PointHalo(part, reach)\n"
        "last = x.copy()\n"
        "for k in range(steps):\n"
        "    jump = rng.random(m) < 0.2\n"
        "    x = x + jump[:, None] * rng.uniform(-0.3, 0.3, (m, 3)) + 0.01\n"
        "    w = rng.random(m)\n"
        "    failed |= rng.random(m) < 0.02\n"
        "    body.failed[...] = failed\n"
        "    current = halo.exchange(x[own], w[own], ~failed[own], body)\n"
        "    mine = x[own][~failed[own]]\n"
        "    low, high = mine.min(axis=0) - reach, mine.max(axis=0) + reach\n"
        "    held = body.x.copy()\n"
        "    near = np.zeros(m, dtype=bool)\n"
        "    for where in (x, held):\n"
        "        near |= np.all((where >= low) & (where <= high), axis=1)\n"
        "    near &= ~failed\n"
        "    assert np.all(current[near]), (k, np.count_nonzero(near & ~current))\n"
        "    assert np.array_equal(held[current], x[current])\n"
        "    assert np.array_equal(body.energy_density[current], w[current])\n"
        "    last[current] = x[current]\n"
        "    assert np.array_equal(held, last), k\n"
        "print('held ok', ranks.rank, flush=True)\n")
    done = _run_script(ranks, script)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("held ok") == ranks, done.stdout


@needs_mpi
@pytest.mark.parametrize("ranks", [2, 3])
def test_a_rank_holds_current_every_node_its_lists_can_reach_and_not_every_node(tmp_path, ranks):
    """The ghost nodes of the tiny cap's steps on R ranks, against the owners' nodes after every
    step: every node within a Verlet radius of one of a rank's live points, where it is or where
    the rank holds it, is current there, bitwise (so no stale node can enter a support or a
    search of the lists); and the ranks do hold some nodes stale (they are not whole)."""
    script = tmp_path / "ghosts.py"
    script.write_text(
        "import sys\n"
        "import numpy as np\n"
        "from scipy.spatial import cKDTree\n"
        "from pyotm import cli, run\n"
        "loop = run._time_loop\n"
        "def time_loop(sim, *args, **kwargs):\n"
        "    step, counts = sim.step, []\n"
        "    def checked_step(*a, **k):\n"
        "        dt = step(*a, **k)\n"
        "        held = sim.nodes.x\n"
        "        true = held.copy()\n"
        "        sim.node_halo.gather_owned(true)  # the owners' (no reset: a probe)\n"
        "        stale = np.any(held != true, axis=1)\n"
        "        live = ~sim.discarded\n"
        "        x, radius = sim.material_points.x[live], (1 + sim.problem.skin) * sim.support_radius()[live]\n"
        "        for nodes in (true, held):\n"
        "            near = np.zeros(len(nodes), dtype=bool)\n"
        "            for row in cKDTree(nodes).query_ball_point(x, radius):\n"
        "                near[row] = True\n"
        "            assert not np.any(stale & near), (sim.step_count, np.count_nonzero(stale & near))\n"
        "        counts.append(np.count_nonzero(stale))\n"
        "        return dt\n"
        "    sim.step = checked_step\n"
        "    result = loop(sim, *args, **kwargs)\n"
        "    print(f'ghosts ok {sim.ranks.rank} steps {len(counts)} stale {max(counts)}', flush=True)\n"
        "    return result\n"
        "run._time_loop = time_loop\n"
        f"sys.exit(cli.main(['run', 'cap', '--resolution', 'tiny', '--t-end', '4', '--quiet',\n"
        f"                   '--out', {str(tmp_path / 'run')!r}]))\n")
    done = _run_script(ranks, script)
    assert done.returncode == 0, done.stderr
    reports = re.findall(r"ghosts ok (\d+) steps (\d+) stale (\d+)", done.stdout)
    assert sorted(int(r[0]) for r in reports) == list(range(ranks)), done.stdout
    assert all(int(steps) > 20 and int(stale) > 0 for _, steps, stale in reports), reports


def test_a_launch_on_several_ranks_without_mpi4py_is_refused_in_one_line(tmp_path, capsys,
                                                                         monkeypatch):
    """Started by mpiexec without mpi4py: rank 0 names the extra that brings it, every rank
    exits 2, nothing is written."""
    monkeypatch.setitem(sys.modules, "mpi4py", None)  # import mpi4py fails
    out = tmp_path / "run"
    monkeypatch.setenv("PMI_SIZE", "2")
    for rank in ("0", "1"):
        monkeypatch.setenv("PMI_RANK", rank)
        assert cli.main(["run", "cap", "--resolution", "tiny", "--quiet", "--out", str(out)]) == 2
        lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        if rank == "0":
            assert len(lines) == 1 and "mpi4py is not installed" in lines[0], lines
            assert 'pip install "pyotm[mpi]"' in lines[0]
        else:
            assert lines == []
    assert not out.exists()


class _RankView(Ranks):
    """The ranks as rank ``rank`` of ``size`` sees them, without MPI (what the partition
    computes needs no communication)."""

    def __init__(self, size: int, rank: int):
        super().__init__()
        self.size, self.rank = size, rank


def test_the_partition_gives_each_point_to_one_rank_with_equal_live_shares():
    rng = np.random.default_rng(3)
    x = rng.random((1000, 3)) * [1.0, 0.2, 0.01]
    live = rng.random(1000) > 0.3
    owned = [Partition(_RankView(5, r), x, live).owned for r in range(5)]
    every = np.concatenate(owned)
    assert np.array_equal(np.sort(every), np.arange(1000))  # each point once
    shares = [np.count_nonzero(live[o]) for o in owned]
    assert max(shares) - min(shares) <= 3, shares  # within one point per level of the tree
    part = Partition(_RankView(5, 2), x, live)
    assert np.array_equal(part.owned_by(2), owned[2])
    assert np.array_equal(part.order[part.starts[2]:part.starts[3]], owned[2])
    assert np.all(np.diff(owned[2]) > 0)
    assert np.array_equal(part.local_of(owned[2][[0, 5, 9]]), [0, 5, 9])


def test_more_ranks_than_live_points_is_a_user_error():
    x = np.random.default_rng(0).random((10, 3))
    live = np.zeros(10, dtype=bool)
    live[:3] = True
    with pytest.raises(UserError, match="4 MPI ranks but only 3 live material points"):
        Partition(_RankView(4, 0), x, live)


def test_one_rank_is_the_identity():
    ranks = Ranks()
    a = np.arange(4.0)
    ranks.sum_to_all(a)
    flags = np.array([0, 1], dtype=np.intc)
    ranks.any_to_all(flags)
    assert a.tolist() == [0, 1, 2, 3] and flags.tolist() == [0, 1]
    assert ranks.sums(1.5, 2.0) == (1.5, 2.0) and ranks.min(3.0) == 3.0
    assert ranks.concatenate(a) is a and ranks.bcast("x") == "x" and ranks.is_root

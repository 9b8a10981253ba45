"""The cap case end to end at the `tiny` resolution: outputs, VTK read back, energy and mass
bookkeeping, resume after a kill, and the command line's handling of bad input."""

import json
import shutil
import time

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

from pyotm import cli, config as configuration, run as pyotm_run
from pyotm.cases import get_case
from pyotm.cases.cap.problem import build, cap_drive_parameters
from pyotm.drive import CALIBRATED_C, CALIBRATED_C_FITTED_AT
from pyotm.cases.cap.zones import (ZONE_EDGES_M, erosion_by_zone, failure_strain_by_frame,
                                   fragments_by_zone, plastic_stretches, point_data,
                                   reference_positions, reference_radius, sphere_centre,
                                   strain_path_by_zone)
from pyotm.errors import UserError
from pyotm.output.checkpoint import load_checkpoint
from pyotm.output.vtk import read_pvd
from pyotm.output.series import read_csv_series
from pyotm import report
from pyotm.report import energy_balance_error
from pyotm.solver import Simulation

TINY = ["run", "cap", "--resolution", "tiny", "--quiet", "--threads", "2"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    assert cli.main([*TINY, "--out", str(out), "--frames", "4"]) == 0
    return out


def test_tiny_run_writes_every_output(tiny_run):
    summary = json.loads((tiny_run / "summary.json").read_text())
    for key in ("v_mid_final_m_per_s", "fragment_radius_mean_mm", "fragment_radius_std_mm",
                "n_fragments", "eroded_mass_fraction", "discarded_mass_fraction", "drive_work_J",
                "explosive_energy_J", "n_nodes", "n_material_points", "n_steps", "t_end_s",
                "wall_time_s", "mp_steps_per_s", "threads", "pyotm_version",
                "kernel_compiler", "kernel_compiler_options", "parameters"):
        assert key in summary, key
    # the flags meson.build gives every kernel, as the compiler recorded them
    assert {"-fopenmp", "-fno-math-errno"} <= set(summary["kernel_compiler_options"].split())
    assert summary["status"] == "finished" and summary["t_end_s"] >= 40e-6
    assert summary["n_material_points"] < 5000
    assert summary["neighbour_list_builds"] >= 1 and summary["epsilon_list_builds"] >= 1
    by_size = summary["fragment_statistics_by_min_points"]
    assert by_size["2"]["fragments"] == summary["n_fragments"]
    assert by_size["2"]["disk_radius_mean_mm"] == summary["fragment_radius_mean_mm"]
    assert by_size["2"]["fragments"] >= by_size["10"]["fragments"] >= by_size["100"]["fragments"]
    assert "fragments of >= 10 points" in (tiny_run / "report.txt").read_text()
    for name in ("velocity.csv", "energies.csv", "erosion.csv", "fragments.csv", "run.log",
                 "config.toml", "checkpoint.npz", "velocity.png", "fragments.png", "energies.png",
                 "erosion.png", "fragments_3d.png", "report.txt", "cap.pvd"):
        assert (tiny_run / name).is_file(), name
    assert set(summary["parameters"]["config"]) >= {"material", "drive", "erosion", "resolution"}


#: summary.json of `pyotm run cap --resolution tiny` (1 thread) at ce1d6d8, before the run layer
#: became case-generic (issue 13): the move of the cap into the case registry changes no number
CAP_TINY_AT_CE1D6D8 = {"n_steps": 325, "t_end_s": 4.004470155430793e-05,
                       "v_mid_final_m_per_s": 1874.1944404541136, "n_fragments": 85,
                       "fragment_radius_mean_mm": 4.212963672094208,
                       "eroded_mass_fraction": 0.7798683397710438,
                       "discarded_mass_fraction": 0.3591834014977718,
                       "drive_work_J": 1127358.9455130254, "explosive_energy_J": 5049000.0}


def test_the_cap_gives_the_numbers_it_gave_before_the_case_registry(tmp_path):
    """Same steps and counts, the same numbers to round-off (the kernels sum in one order
    whatever the thread count), with the drive constant of ce1d6d8 (c = 261.44, since refitted
    at the paper's resolution)."""
    config = tmp_path / "c.toml"
    config.write_text("[drive]\nc = 261.44\n")
    out = tmp_path / "run"
    assert cli.main([*TINY, "--config", str(config), "--frames", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key, value in CAP_TINY_AT_CE1D6D8.items():
        assert summary[key] == pytest.approx(value, rel=1e-12, abs=0), key


def test_zones_of_the_cap_add_up_to_the_whole(tiny_run):
    """cap_zones: the zones' eroded fractions, weighted by their mass, give the cap's at every
    frame (the last one is summary.json's), and the fragments of each size, counted by zone of
    origin, are all the fragments of that size."""
    summary = json.loads((tiny_run / "summary.json").read_text())
    r0 = reference_radius(tiny_run)
    assert len(r0) == summary["n_material_points"] and r0.max() <= ZONE_EDGES_M[-1]
    _, mp, _, _, _ = load_checkpoint(tiny_run / "checkpoint.npz")
    zone_mass = np.histogram(r0, bins=ZONE_EDGES_M, weights=mp.mass)[0]
    rows = erosion_by_zone(tiny_run, r0)
    assert len(rows) == 5 and rows[0]["t_s"] == 0.0
    for row in rows:
        assert np.dot(row["zones"], zone_mass) / zone_mass.sum() == pytest.approx(
            row["eroded_mass_fraction"], rel=1e-12)
    assert rows[-1]["eroded_mass_fraction"] == pytest.approx(summary["eroded_mass_fraction"],
                                                             rel=1e-12)
    fragments = read_csv_series(tiny_run / "fragments.csv")
    for n, by_zone in fragments_by_zone(tiny_run, r0).items():
        assert sum(z["fragments"] for z in by_zone) == np.count_nonzero(fragments["n_points"] >= n)
    with pytest.raises(UserError, match="config.toml"):
        reference_radius(tiny_run / "frames")


def test_plastic_stretches_of_a_known_shell_deformation():
    """Fp stretching the meridional, hoop and normal fibres of a spherical shell by known
    factors (and any rotation after it) is read back as their logs, at random points and on the
    axis."""
    rng = np.random.default_rng(3)
    R, centre = 0.2, np.array([0.0, 0.0, -0.2])
    theta, phi = rng.uniform(0, 0.5, 50), rng.uniform(0, 2 * np.pi, 50)
    theta[0] = 0.0                                             # the pole
    normal = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                       np.cos(theta)], axis=1)
    x0 = centre + R * normal
    hoop = np.stack([-np.sin(phi), np.cos(phi), np.zeros(50)], axis=1)
    hoop[0] = (1.0, 0.0, 0.0)
    meridian = np.cross(hoop, normal)
    logs = rng.uniform(-0.5, 0.5, (50, 3))
    Fp = sum(np.exp(logs[:, i])[:, None, None] * np.einsum("pi,pj->pij", e, e)
             for i, e in enumerate((meridian, hoop, normal)))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    np.testing.assert_allclose(plastic_stretches(x0, centre, Fp), logs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plastic_stretches(x0, centre, q @ Fp), logs, rtol=0, atol=1e-12)


def test_strain_path_of_the_tiny_cap(tiny_run):
    """strain_path_by_zone: one row per frame, zero at t = 0, and the zones' mean plastic strains
    are those of plastic_stretches over their intact points."""
    x0 = reference_positions(tiny_run)
    rows = strain_path_by_zone(tiny_run, x0)
    assert len(rows) == 5 and all(abs(z["hoop"]) < 1e-15 for z in rows[0]["zones"])
    time, _, file = [f for f in read_pvd(tiny_run / "cap.pvd") if f[1] == "material_points"][-1]
    data = point_data(tiny_run / file)
    strain = plastic_stretches(x0, sphere_centre(tiny_run), data["Fp"].reshape(-1, 3, 3))
    r0 = np.hypot(x0[:, 0], x0[:, 1])
    sel = ~data["failed"].astype(bool) & (r0 >= ZONE_EDGES_M[-2])
    last = rows[-1]["zones"][-1]
    assert rows[-1]["t_s"] == time and last["n_intact"] == sel.sum() > 0
    assert last["hoop"] == pytest.approx(strain[sel, 1].mean(), rel=1e-12)
    assert last["hoop"] > 0 and last["normal"] < 0 and -1 <= last["path_ratio"] <= 1


def test_frames_read_back_with_vtk(tiny_run):
    entries = read_pvd(tiny_run / "cap.pvd")
    times = sorted({t for t, _, _ in entries})
    assert len(times) == 5  # t = 0 and 4 frames, the last one with the fragment ids
    last = [f for t, name, f in entries if t == times[-1] and name == "material_points"][0]
    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tiny_run / last))
    reader.Update()
    grid = reader.GetOutput()
    data = grid.GetPointData()
    _, mp, _, _, _ = load_checkpoint(tiny_run / "checkpoint.npz")
    assert grid.GetNumberOfPoints() == len(mp)
    for name in ("velocity", "von_mises_stress", "plastic_strain", "temperature", "failed", "fragment_id"):
        assert data.GetArray(name) is not None, name
    failed = vtk_to_numpy(data.GetArray("failed")).astype(bool)
    fragment = vtk_to_numpy(data.GetArray("fragment_id"))
    assert np.array_equal(fragment < 0, failed)
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()), mp.x)


def test_energy_budget_closes_and_mass_is_booked_exactly(tiny_run):
    energies = read_csv_series(tiny_run / "energies.csv")
    assert energies["drive_work_J"][-1] > 0
    assert np.max(np.abs(energy_balance_error(energies))) < 0.02
    nodes, mp, _, _, extra = load_checkpoint(tiny_run / "checkpoint.npz")
    discarded = mp.discarded
    assert not np.any(discarded & ~mp.failed)
    total = mp.mass.sum()
    booked = mp.mass[~mp.failed].sum() + mp.mass[mp.failed & ~discarded].sum() + mp.mass[discarded].sum()
    assert booked == pytest.approx(total, rel=1e-15)
    # the checkpoint's nodal mass was lumped at the start of the last step, before that step's
    # discards: lump it again from the checkpointed state (partition of unity)
    config = configuration.validate(configuration.load_toml(tiny_run / "config.toml"))
    sim = Simulation(build(config).problem, threads=1)
    _, _, t, step, _ = load_checkpoint(tiny_run / "checkpoint.npz")
    sim.restore(nodes, mp, t, step, extra)
    sim.compute_nodal_mass_and_forces()
    assert sim.nodes.mass.sum() + mp.mass[sim.discarded].sum() == pytest.approx(total, rel=1e-12)


def test_erosion_history_ends_at_the_final_mass_fractions(tiny_run):
    """erosion.csv: one row at t = 0 and one per step; failure and discarding are irreversible,
    so both fractions never decrease, and the last row is the final state of summary.json."""
    erosion = read_csv_series(tiny_run / "erosion.csv")
    summary = json.loads((tiny_run / "summary.json").read_text())
    eroded, discarded = erosion["eroded_mass_fraction"], erosion["discarded_mass_fraction"]
    assert erosion["t_s"][0] == 0.0 and len(erosion["t_s"]) == summary["n_steps"] + 1
    assert np.all(np.diff(eroded) >= 0) and np.all(np.diff(discarded) >= 0)
    assert np.all(discarded <= eroded)
    assert eroded[-1] == summary["eroded_mass_fraction"] > 0
    assert discarded[-1] == summary["discarded_mass_fraction"]
    assert "eroded mass fraction: " in (tiny_run / "report.txt").read_text()
    assert (tiny_run / "erosion.png").is_file()


@pytest.fixture(scope="module")
def whole_8us(tmp_path_factory):
    """An uninterrupted tiny run to 8 us with 4 frames."""
    out = tmp_path_factory.mktemp("whole") / "run"
    assert cli.main([*TINY, "--t-end", "8", "--frames", "4", "--out", str(out)]) == 0
    return out


def same_results(a, b, names=("velocity.csv", "energies.csv", "erosion.csv", "fragments.csv")):
    """Two run directories hold the same state and series, bit for bit."""
    x, y = load_checkpoint(a / "checkpoint.npz"), load_checkpoint(b / "checkpoint.npz")
    assert x[2] == y[2] and x[3] == y[3]  # time, step
    for field in ("x", "v", "mass"):
        np.testing.assert_array_equal(getattr(x[0], field), getattr(y[0], field))
    for field in ("x", "F", "stress", "failed", "volume"):
        np.testing.assert_array_equal(getattr(x[1], field), getattr(y[1], field))
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_a_checkpoint_of_another_numbering_of_the_points_is_refused(tmp_path, capsys):
    """A checkpoint holds its points by number: one whose points the case numbers otherwise
    (as a pyotm that ordered its mesh differently would have) is refused on resume, in one
    line, before any output changes (the run's log and its list of files aside), instead of
    resuming each point's state on another."""
    from pyotm.distributed import owned_points
    from pyotm.output.checkpoint import save_checkpoint

    out = tmp_path / "run"
    assert cli.main([*TINY, "--t-end", "1", "--frames", "1", "--out", str(out)]) == 0
    nodes, body, time_s, step, extra = load_checkpoint(out / "checkpoint.npz")
    reordered = owned_points(body, np.arange(len(body))[::-1])
    save_checkpoint(out / "checkpoint.npz", nodes=nodes, material_points=reordered,
                    time=time_s, step=step, extra=extra)
    before = {path: path.read_bytes() for path in out.rglob("*") if path.is_file()}
    capsys.readouterr()
    assert cli.main(["run", "--resume", str(out), "--t-end", "2", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "numbers its material points otherwise" in err[0], err
    kept = {"run.log", ".pyotm-files"}
    after = {path: path.read_bytes() for path in out.rglob("*")
             if path.is_file() and path.name not in kept}
    assert after == {p: b for p, b in before.items() if p.name not in kept}


def test_the_tiny_cap_does_not_depend_on_the_verlet_skin(tmp_path):
    """The nodal lists hold candidates, and a row's shape functions are those of its exact
    support whatever else it holds (docs/maxent.md): two skins, whose lists hold different
    candidates and are rebuilt (in part) at different steps, give the same run bit for bit,
    fracture included."""
    runs = []
    for skin in (0.05, 0.3):
        config = tmp_path / f"skin{skin}.toml"
        config.write_text(f"[solver]\nskin = {skin}\n")
        out = tmp_path / f"skin{skin}"
        assert cli.main([*TINY, "--config", str(config), "--t-end", "16", "--frames", "1",
                         "--out", str(out)]) == 0
        runs.append(out)
    thin, thick = (json.loads((out / "summary.json").read_text()) for out in runs)
    assert thin["neighbour_list_builds"] > thick["neighbour_list_builds"] > 1
    assert thin["eroded_mass_fraction"] > 0.01
    same_results(*runs)


def test_resume_after_a_kill_gives_the_uninterrupted_result(tmp_path, monkeypatch, whole_8us):
    args = [*TINY, "--t-end", "8", "--frames", "4"]
    whole, killed = whole_8us, tmp_path / "killed"
    step = Simulation.step

    def dies_at_step_30(self, dt=None):
        if self.step_count == 30:
            raise KeyboardInterrupt
        return step(self, dt)

    monkeypatch.setattr(Simulation, "step", dies_at_step_30)
    assert cli.main([*args, "--out", str(killed)]) == 130
    monkeypatch.setattr(Simulation, "step", step)
    assert not (killed / "summary.json").exists()
    record = load_checkpoint(killed / "checkpoint.npz")[4]["run_record"]
    assert cli.main(["run", "--resume", str(killed), "--quiet"]) == 0
    same_results(whole, killed)
    # the accounting covers the whole run, as n_steps does: the part before the checkpoint too
    a, b = (json.loads((d / "summary.json").read_text()) for d in (whole, killed))
    assert a["n_steps"] == b["n_steps"] and a["drive_work_J"] == b["drive_work_J"]
    assert b["wall_time_s"] > record["wall_time_s"] > 0
    assert b["neighbour_list_builds"] >= a["neighbour_list_builds"]
    assert b["epsilon_list_builds"] >= a["epsilon_list_builds"]
    for phase, seconds in record["phase_seconds"].items():
        assert b["phase_seconds"][phase] > seconds
    assert b["mp_steps_per_s"] == pytest.approx(b["n_material_points"] * b["n_steps"]
                                                / b["wall_time_s"])


def test_resume_to_a_later_end_continues_the_run(tmp_path, whole_8us, capsys):
    """A finished run at 4 us resumed with --t-end 8 is the 8 us run: same steps, series and
    frame times (the frame interval is kept); --frames alone on a finished run, or options that
    the run's config.toml records, are refused in one line."""
    out = tmp_path / "run"
    assert cli.main([*TINY, "--t-end", "4", "--frames", "2", "--out", str(out)]) == 0
    for argv, message in ((["--frames", "30"], "frames still to come"),
                          (["--drive", "paper-literal"], "--drive cannot be used with --resume"),
                          (["--t-end", "1"], "--t-end 1 µs is not valid: it must be at least the "
                                             "time of the checkpoint")):
        capsys.readouterr()
        assert cli.main(["run", "--resume", str(out), "--quiet", *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert cli.main(["run", "--resume", str(out), "--quiet", "--t-end", "8"]) == 0
    same_results(whole_8us, out)
    times = lambda d: sorted({t for t, _, _ in read_pvd(d / "cap.pvd")})  # noqa: E731
    assert times(out) == times(whole_8us)
    assert configuration.load_toml(out / "config.toml")["run"]["t_end_s"] == 8e-6
    a, b = (json.loads((d / "summary.json").read_text()) for d in (whole_8us, out))
    assert a["n_steps"] == b["n_steps"] and a["drive_work_J"] == b["drive_work_J"]


def test_resume_of_a_finished_run_changes_nothing(tiny_run, capsys):
    """Not a rewritten summary.json (drive work 0, wall time ~0), not a second last frame."""
    before = {p: p.read_bytes() for p in tiny_run.rglob("*")
              if p.is_file() and p.name not in ("run.log", ".pyotm-files")}
    assert cli.main(["run", "--resume", str(tiny_run), "--quiet"]) == 0
    assert "already finished" in capsys.readouterr().out
    assert {p: p.read_bytes() for p in tiny_run.rglob("*")
            if p.is_file() and p.name not in ("run.log", ".pyotm-files")} == before


def test_resume_finishes_a_run_killed_after_its_last_step(tmp_path, whole_8us):
    """Killed while writing its fragments and summary: the resume writes them, and the last
    frame once."""
    out = tmp_path / "run"
    shutil.copytree(whole_8us, out)
    (out / "summary.json").unlink()
    assert cli.main(["run", "--resume", str(out), "--quiet"]) == 0
    assert read_pvd(out / "cap.pvd") == read_pvd(whole_8us / "cap.pvd")
    a, b = (json.loads((d / "summary.json").read_text()) for d in (whole_8us, out))
    assert a["drive_work_J"] == b["drive_work_J"] > 0 and a["n_steps"] == b["n_steps"]
    assert b["wall_time_s"] >= a["wall_time_s"] * 0.9 and b["mp_steps_per_s"] < 2 * a["mp_steps_per_s"]


@pytest.mark.parametrize("argv, message", [
    (["--t-end", "-5"], "--t-end -5 µs is not valid: it must be > 0 µs"),
    (["--t-end", "inf"], "--t-end inf µs is not valid: it must be a finite number"),
    (["--t-end", "nan"], "--t-end nan µs is not valid: it must be a finite number"),
    (["--spacing", "inf", "--layers", "1"], "--spacing inf mm is not valid"),
    (["--frames", "0"], "--frames 0 is not valid: it must be an integer in [1, 100000]"),
    (["--spacing", "0", "--layers", "1"], "--spacing 0 mm is not valid"),
    (["--spacing", "3"], "give --spacing and --layers together"),
    (["--threads", "0"], "--threads 0 is not valid"),
])
def test_bad_options_give_one_line_and_exit_2(argv, message, tmp_path, capsys):
    assert cli.main([*TINY, "--out", str(tmp_path / "run"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "run").exists()


def test_bad_config_files_give_one_line_and_exit_2(tmp_path, capsys):
    cases = {"broken.toml": ("[run\nt_end_s=", "does not parse"),
             "unknown.toml": ("[material]\nyield = 3e8\n", "unknown parameter"),
             "negative.toml": ("[material]\nE = -1.0\n", "E = -1.0")}
    for name, (text, message) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        assert cli.main([*TINY, "--out", str(tmp_path / name[:-5]), "--config", str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err


def test_an_existing_run_directory_is_not_overwritten_without_asking(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("precious")
    assert cli.main([*TINY, "--out", str(out), "--t-end", "0.5"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == "precious"


def test_unknown_option_exits_2():
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*TINY, "--no-such-option"])
    assert exit_info.value.code == 2


def test_report_regenerates_plots_of_a_finished_or_partial_run(tiny_run, tmp_path, capsys):
    for name in ("velocity.png", "report.txt"):
        (tiny_run / name).unlink()
    assert cli.main(["report", str(tiny_run)]) == 0
    assert "energy balance error" in capsys.readouterr().out
    assert (tiny_run / "velocity.png").is_file() and (tiny_run / "report.txt").is_file()
    partial = tmp_path / "partial"
    partial.mkdir()
    for name in ("velocity.csv", "energies.csv"):
        (partial / name).write_text((tiny_run / name).read_text())
    assert cli.main(["report", str(partial)]) == 0
    assert "partial" in (partial / "report.txt").read_text()
    assert cli.main(["report", str(tmp_path / "nowhere")]) == 2


def test_the_report_draws_the_body_the_finished_run_hands_it(tmp_path, monkeypatch):
    """A finished run hands the report the body at its end (``report.BodyView``): the last
    checkpoint's positions, volumes, flags and fragment labels, bit for bit, at its time, so
    that the report reads no checkpoint back (reading one fails here)."""
    handed = []
    make_report = report.make_report

    def recorded(run_dir, body=None):
        handed.append(body)
        return make_report(run_dir, body)

    def no_checkpoint(run_dir):
        raise AssertionError("the report read the checkpoint back")

    monkeypatch.setattr(report, "make_report", recorded)
    monkeypatch.setattr(report, "last_checkpoint_body", no_checkpoint)
    out = tmp_path / "run"
    assert cli.main([*TINY, "--out", str(out), "--t-end", "8"]) == 0
    monkeypatch.undo()
    assert len(handed) == 1 and handed[0] is not None
    body, saved = handed[0], report.last_checkpoint_body(out)
    assert body.time_s == saved.time_s == json.loads((out / "summary.json").read_text())["t_end_s"]
    for name in ("x", "volume", "labels", "failed", "discarded"):
        np.testing.assert_array_equal(getattr(body, name), getattr(saved, name), err_msg=name)
    assert np.any(body.failed) and body.labels.max() > 0
    assert "fragments_3d.png: the cap at t = 8.02 us" in (out / "report.txt").read_text()


@pytest.mark.parametrize("resolution", ["tiny", "default", "fine", "paper"])
def test_every_resolution_has_the_one_c_of_the_calibrated_drive(resolution):
    """One drive constant for every resolution: what differs between them is a result."""
    config = configuration.merge(configuration.defaults(), {"resolution": {"preset": resolution}},
                                 "test")
    assert cap_drive_parameters(configuration.validate(config)) == (CALIBRATED_C, CALIBRATED_C_FITTED_AT)


def test_the_cap_takes_the_calibrated_c_unless_c_is_given():
    """The calibrated drive of the built case has the fitted c; an explicit [drive] c wins;
    paper-literal keeps the printed c = 120 (and its audit warns)."""
    def drive(overrides):
        config = configuration.merge(configuration.defaults(),
                                     {"resolution": {"preset": "tiny"}, **overrides}, "test")
        parameters = build(configuration.validate(config)).parameters["drive"]
        return parameters["c"], parameters["c_fitted_at"]

    assert drive({}) == (CALIBRATED_C, CALIBRATED_C_FITTED_AT)
    assert drive({"drive": {"c": 300.0}}) == (300.0, "given")
    with pytest.warns(UserWarning, match="EXCEEDS THE CHARGE'S ENERGY"):
        assert drive({"drive": {"mode": "paper-literal"}}) == (120.0, None)


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_overwrite_keeps_the_users_own_files(tmp_path, capsys):
    """--overwrite deletes what pyotm wrote, not the user's *.csv, *.png, *.vtu, *.pvd; and
    `--out . --overwrite` in a folder of the user's files deletes none of them."""
    out = tmp_path / "run"
    assert cli.main([*TINY, "--t-end", "0.3", "--frames", "1", "--out", str(out)]) == 0
    mine = {"my_measurements.csv": "t,v\n", "photo_of_setup.png": "png", "scan.vtu": "vtu",
            "scan.pvd": "pvd", "frames/my_movie.mp4": "mp4", "notes.txt": "n"}
    for name, text in mine.items():
        (out / name).write_text(text)
    assert cli.main([*TINY, "--t-end", "0.3", "--frames", "1", "--out", str(out), "--overwrite"]) == 0
    for name, text in mine.items():
        assert (out / name).read_text() == text, name
    folder = tmp_path / "folder"
    folder.mkdir()
    for name in ("a.csv", "b.png"):
        (folder / name).write_text(name)
    (folder / "velocity.csv").write_text("my own velocity.csv")
    capsys.readouterr()
    assert cli.main([*TINY, "--t-end", "0.3", "--out", str(folder), "--overwrite"]) == 2
    assert "velocity.csv, which pyotm has no record of writing" in one_line(capsys)
    (folder / "velocity.csv").unlink()
    assert cli.main([*TINY, "--t-end", "0.3", "--frames", "1", "--out", str(folder),
                     "--overwrite"]) == 0
    assert (folder / "a.csv").read_text() == "a.csv" and (folder / "b.png").read_text() == "b.png"


@pytest.mark.parametrize("config_text, message", [
    ("[material]\nE = -1.0\n", "E = -1.0"),
    ("[material]\nsigma_y = 0.0\n", "sigma_y"),
    ("[geometry]\nin_plane_radius_m = 0.5\n", "in_plane_radius"),
    ("[resolution]\npreset = \"huge\"\n", "huge"),
    ("[drive]\nsurface = \"front\"\n", "front"),
    ("[drive]\nT_p = -1.0\n", "T_p"),
    ("[solver]\ncfl = 2.0\n", "cfl"),
])
def test_bad_input_leaves_nothing_in_the_run_directory(config_text, message, tmp_path, capsys):
    """The case is built before the run directory is touched: a bad material, geometry, preset,
    drive or solver value leaves no config.toml or run.log, so the corrected rerun needs no
    --overwrite."""
    config = tmp_path / "c.toml"
    config.write_text(f"[resolution]\npreset = \"tiny\"\n{config_text}".replace(
        "[resolution]\npreset = \"tiny\"\n[resolution]\n", "[resolution]\n"))
    (tmp_path / "empty").mkdir()
    for out in (tmp_path / "new", tmp_path / "empty"):
        assert cli.main(["run", "cap", "--quiet", "--config", str(config), "--out", str(out)]) == 2
        assert message in one_line(capsys)
    assert not (tmp_path / "new").exists() and not any((tmp_path / "empty").iterdir())


def test_one_line_for_paths_that_cannot_be_run_directories(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert cli.main([*TINY, "--out", str(tmp_path / "file" / "run")]) == 2
    assert "is a file, not a directory" in one_line(capsys)
    assert cli.main([*TINY, "--out", str(tmp_path / "file")]) == 2
    assert "not a directory" in one_line(capsys)
    assert cli.main([*TINY, "--config", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "Is a directory" in one_line(capsys)
    assert (tmp_path / "file").read_text() == "x" and not (tmp_path / "r").exists()


def test_config_edited_after_the_checkpoint_is_refused_on_resume(tmp_path, capsys):
    """A config.toml that no longer matches the checkpoint: one line naming the parameter, also
    written to run.log; nothing else changes."""
    out = tmp_path / "run"
    assert cli.main([*TINY, "--t-end", "0.3", "--frames", "1", "--out", str(out)]) == 0
    (out / "summary.json").unlink()  # as if killed at the end
    text = (out / "config.toml").read_text()
    for edited, message in ((text.replace('[material]\n', '[material]\nsigma_y = 3e8\n'),
                             "[material] sigma_y = 300000000.0 but the checkpoint was computed "
                             "with None"),
                            (text.replace('preset = "tiny"', 'preset = "default"'),
                             "[resolution] preset = 'default'")):
        (out / "config.toml").write_text(edited)
        checkpoint = (out / "checkpoint.npz").read_bytes()
        assert cli.main(["run", "--resume", str(out), "--quiet"]) == 2
        assert message in one_line(capsys)
        assert message in (out / "run.log").read_text()
        assert (out / "checkpoint.npz").read_bytes() == checkpoint
    assert not (out / "summary.json").exists()


def test_failure_strain_by_frame_counts_every_failure_once(tiny_run):
    """The points failing between frames add up to the failures of the run's frames (failure
    is final), and a row's strains are the means over the points it names."""
    r0 = reference_radius(tiny_run)
    frames = [(t, f) for t, name, f in read_pvd(tiny_run / "cap.pvd") if name == "material_points"]
    first, last = (point_data(tiny_run / f)["failed"].astype(bool) for _, f in (frames[0], frames[-1]))
    rows = failure_strain_by_frame(tiny_run, r0)
    assert rows and sum(r["n_failed"] for r in rows) == np.count_nonzero(last & ~first)
    row = max(rows, key=lambda r: r["n_failed"])
    k = [t for t, _ in frames].index(row["t0_s"])
    before, after = (point_data(tiny_run / frames[i][1]) for i in (k, k + 1))
    new = after["failed"].astype(bool) & ~before["failed"].astype(bool)
    assert row["n_failed"] == new.sum() and row["t1_s"] == frames[k + 1][0]
    assert row["failing_plastic_strain"] == pytest.approx(before["plastic_strain"][new].mean(),
                                                          rel=1e-12)
    low, high = row["r0_m"]
    band = ~after["failed"].astype(bool) & (r0 >= low) & (r0 <= high)
    assert row["n_intact"] == band.sum() and low <= high


def test_checkpoint_of_a_pyotm_without_a_newer_key_resumes(tmp_path):
    """A checkpoint whose recorded configuration predates a key (here [geometry] sector_deg)
    ran as that key's default: config.toml holding the default resumes it."""
    from pyotm.output.checkpoint import save_checkpoint
    out = tmp_path / "run"
    assert cli.main([*TINY, "--t-end", "0.3", "--frames", "1", "--out", str(out)]) == 0
    (out / "summary.json").unlink()  # as if killed at the end
    nodes, mp, t, step, extra = load_checkpoint(out / "checkpoint.npz")
    del extra[pyotm_run.RUN_RECORD]["config"]["geometry"]["sector_deg"]
    save_checkpoint(out / "checkpoint.npz", nodes=nodes, material_points=mp, time=t, step=step,
                    extra=extra)
    assert "sector_deg = 360.0" in (out / "config.toml").read_text()
    assert cli.main(["run", "--resume", str(out), "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "finished"


def test_report_of_a_corrupt_run_directory_gives_one_line(tiny_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (run / "summary.json").write_text('{"status": "finished", "n_ste')
    assert cli.main(["report", str(run)]) == 2
    assert "summary.json" in one_line(capsys)
    (run / "summary.json").unlink()
    with open(run / "velocity.csv", "a") as f:
        f.write("4.1e-05,17")  # a row cut short: left out
    assert cli.main(["report", str(run)]) == 0
    capsys.readouterr()
    text = (run / "velocity.csv").read_bytes().replace(b"\r\n", b"\r\n1.0\r\n", 1)
    (run / "velocity.csv").write_bytes(text)  # a malformed row in the middle
    assert cli.main(["report", str(run)]) == 2
    assert "velocity.csv', line 2" in one_line(capsys)


def test_report_of_empty_fragment_classes_and_whole_counts(tmp_path, monkeypatch):
    """No "nan +- nan mm" for a class without fragments; the histogram's count axis has whole
    numbers."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "velocity.csv").write_text("t_s,v_mid_m_per_s\r\n0.0,0.0\r\n1e-6,10.0\r\n")
    (run / "fragments.csv").write_text(
        "fragment,n_points,volume_m3,thickness_m,disk_radius_m,centroid_x_m,centroid_y_m,"
        "centroid_z_m\n0,3,1e-9,1e-3,1e-3,0,0,0\n1,4,2e-9,1e-3,1.5e-3,0,0,0\n")
    figures = []
    monkeypatch.setattr(report, "_save", lambda fig, path: figures.append((path.name, fig)))
    text = report.make_report(run).read_text()
    assert "nan" not in text
    assert "fragments of >= 10 points: 0\n" in text and "fragments of >= 100 points: 0\n" in text
    assert "fragments of >= 2 points: 2, disk radius 1.25 +- 0.25 mm" in text
    fig = dict(figures)["fragments.png"]
    ticks = fig.axes[0].get_yticks()
    assert len(ticks) >= 2 and np.all(ticks == np.round(ticks))


def test_a_run_too_big_for_the_memory_is_refused_before_it_is_built(tmp_path, capsys, monkeypatch):
    """--spacing 0.05 mm: about 8e7 points; refused at once, with the estimate, instead of a
    69-line QhullError after minutes."""
    started = time.perf_counter()
    assert cli.main(["run", "cap", "--quiet", "--spacing", "0.05", "--layers", "1",
                     "--out", str(tmp_path / "big")]) == 2
    err = one_line(capsys)
    assert time.perf_counter() - started < 10
    assert "7.96e+07 material points" in err and "GB of memory" in err and "available" in err
    assert not (tmp_path / "big").exists()
    monkeypatch.setattr(pyotm_run, "available_memory", lambda: 0.3e9)
    assert cli.main([*TINY, "--out", str(tmp_path / "small")]) == 2
    assert "need about 0.414 GB of memory; this machine has 0.3 GB" in one_line(capsys)
    monkeypatch.setattr(pyotm_run, "available_memory", lambda: None)  # not known: not refused
    pyotm_run.check_memory((1e9, 1e10), "test")


@pytest.mark.parametrize("resolution", [{"preset": "tiny"}, {"preset": "default"},
                                        {"spacing_m": 5e-3, "layers": 3},
                                        {"spacing_m": 2.5e-3, "layers": 1}])
def test_the_size_estimate_is_the_size_of_the_built_cap(resolution):
    from pyotm.cases.cap.spherical_cap import CapGeometry

    config = configuration.validate(configuration.merge(
        configuration.defaults(), {"resolution": resolution}, "test"))
    nodes, points = get_case("cap").estimate_size(config)
    g = config["geometry"]
    disc = CapGeometry(radius_of_curvature=g["radius_of_curvature_m"],
                       in_plane_radius=g["in_plane_radius_m"], thickness=g["thickness_m"],
                       surface=g["surface"]).build(
        resolution.get("preset"), spacing=resolution.get("spacing_m"), layers=resolution.get("layers"))
    assert nodes == pytest.approx(len(disc.nodes), rel=0.03)
    assert points == pytest.approx(len(disc.material_points), rel=0.03)

"""The cap case end to end at the `tiny` resolution: outputs, VTK read back, energy and mass
bookkeeping, resume after a kill, and the command line's handling of bad input."""

import json

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

from pyotm import cli, config as configuration
from pyotm.cases.cap_problem import build, cap_drive_parameters
from pyotm.drive import CALIBRATED_C, CALIBRATED_C_FITTED_AT
from pyotm.cases.cap_zones import ZONE_EDGES_M, erosion_by_zone, fragments_by_zone, reference_radius
from pyotm.errors import UserError
from pyotm.output.checkpoint import load_checkpoint
from pyotm.output.vtk import read_pvd
from pyotm.output.series import read_csv_series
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
                "wall_time_s", "mp_steps_per_s", "threads", "pyotm_version", "parameters"):
        assert key in summary, key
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
    discarded = extra["discarded"]
    assert not np.any(discarded & ~mp.failed)
    total = mp.mass.sum()
    booked = mp.mass[~mp.failed].sum() + mp.mass[mp.failed & ~discarded].sum() + mp.mass[discarded].sum()
    assert booked == pytest.approx(total, rel=1e-15)
    assert nodes.mass.sum() + mp.mass[discarded].sum() == pytest.approx(total, rel=1e-12)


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


def test_resume_after_a_kill_gives_the_uninterrupted_result(tmp_path, monkeypatch):
    args = [*TINY, "--t-end", "8", "--frames", "4"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert cli.main([*args, "--out", str(whole)]) == 0
    step = Simulation.step

    def dies_at_step_30(self, dt=None):
        if self.step_count == 30:
            raise KeyboardInterrupt
        return step(self, dt)

    monkeypatch.setattr(Simulation, "step", dies_at_step_30)
    assert cli.main([*args, "--out", str(killed)]) == 130
    monkeypatch.setattr(Simulation, "step", step)
    assert not (killed / "summary.json").exists()
    assert cli.main(["run", "--resume", str(killed), "--quiet"]) == 0
    a, b = load_checkpoint(whole / "checkpoint.npz"), load_checkpoint(killed / "checkpoint.npz")
    assert a[2] == b[2] and a[3] == b[3]  # time, step
    np.testing.assert_array_equal(a[0].x, b[0].x)
    np.testing.assert_array_equal(a[1].F, b[1].F)
    np.testing.assert_array_equal(a[1].failed, b[1].failed)
    for name in ("velocity.csv", "energies.csv", "fragments.csv"):
        assert (whole / name).read_text() == (killed / name).read_text(), name


@pytest.mark.parametrize("argv, message", [
    (["--t-end", "-5"], "--t-end -5 µs is not valid: it must be > 0"),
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

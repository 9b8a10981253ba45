"""The Kalthoff–Winkler plate end to end at the `tiny` resolution: the run directory, the eroded
notch at t = 0, causality of the crack (no failure anywhere before the first wave from the
struck edge reaches the notch tip; with all of W, compression included, the struck edge fails
first), the struck edge driven at v0, the crack measurement on known point sets, and the case's
options."""

import json

import numpy as np
import pytest

from pyotm import cli, config as configuration
from pyotm.cases import get_case
from pyotm.cases.kalthoff import MARAGING_STEEL, build
from pyotm.cases.kalthoff.observers import CrackPath
from pyotm.output.series import read_csv_series

E, NU, RHO = MARAGING_STEEL["E"], MARAGING_STEEL["nu"], MARAGING_STEEL["density"]
#: longitudinal wave speed, the fastest signal: 5,680 m/s
C_L = np.sqrt(E * (1 - NU) / ((1 + NU) * (1 - 2 * NU)) / RHO)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("kalthoff")
    assert cli.main(["run", "kalthoff", "--resolution", "tiny", "--frames", "2", "--quiet",
                     "--threads", "1", "--out", str(out)]) == 0
    return out


def test_the_run_directory_of_the_kalthoff_plate(tiny_run):
    summary = json.loads((tiny_run / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["t_end_s"] >= 80e-6
    for key in ("crack_initiation_time_us", "first_failure_time_us", "crack_angle_deg",
                "crack_angle_near_tip_deg", "crack_chord_angle_deg", "crack_length_mm",
                "crack_end_x_mm", "crack_end_y_mm", "n_crack_points", "n_failed_upper",
                "n_failed_lower", "n_failed_flanks", "eroded_mass_fraction"):
        assert isinstance(summary[key], (int, float)), key
    assert summary["parameters"]["material"]["erosion_energy"] == "tensile"
    assert summary["parameters"]["points_per_ball"] == pytest.approx(20, abs=1)
    for name in ("erosion.csv", "crack.csv", "crack_path.png", "energies.csv", "kalthoff.pvd",
                 "report.txt"):
        assert (tiny_run / name).is_file(), name


def test_the_notch_is_eroded_from_the_start_and_the_crack_waits_for_the_wave(tiny_run):
    """The notch (a row of cells, x < 50 mm) is failed at t = 0: 1/18 of the rows over half the
    length; no point anywhere fails before the longitudinal wave from the struck edge has
    crossed the 50 mm to the notch tip, 50 mm / sqrt((lambda + 2 mu) / rho) = 8.8 µs, and the
    first failure is at the notch tip, from where a crack runs into the unstruck side."""
    erosion = read_csv_series(tiny_run / "erosion.csv")
    assert erosion["eroded_mass_fraction"][0] == pytest.approx(0.5 / 18, rel=1e-12)
    crack = read_csv_series(tiny_run / "crack.csv")
    assert len(crack["t_s"]) and crack["t_s"].min() > 0.05 / C_L
    summary = json.loads((tiny_run / "summary.json").read_text())
    assert summary["first_failure_time_us"] == summary["crack_initiation_time_us"]
    assert summary["n_crack_points"] > 10 and summary["crack_length_mm"] > 20


def test_with_all_of_W_the_struck_edge_fails_in_compression(tmp_path):
    """The blocker the tensile energy removes: with ``erosion_energy = "total"`` the points at
    the struck edge fail within 3 µs, before any wave can reach the notch tip (8.8 µs)."""
    (tmp_path / "c.toml").write_text('[material]\nerosion_energy = "total"\n')
    out = tmp_path / "run"
    assert cli.main(["run", "kalthoff", "--resolution", "tiny", "--config",
                     str(tmp_path / "c.toml"), "--t-end", "3", "--frames", "1", "--quiet",
                     "--threads", "1", "--out", str(out)]) == 0
    crack = read_csv_series(out / "crack.csv")
    assert len(crack["t_s"]) > 0 and crack["t_s"].max() < 0.05 / C_L
    assert np.all(crack["x_m"] < 0.01)  # within 10 mm of the struck edge


def crack_observer(h=0.002):
    return CrackPath([0.05, 0.025], 0.1, h, np.zeros((0, 2)), link=1.06 * h)


@pytest.mark.parametrize("angle", [70.0, 35.0, 90.0])
def test_the_crack_measure_on_a_known_path(angle):
    """Points every 0.5 h along a straight line from the tip at ``angle`` to +x, h to 40 mm, plus
    points that are not the crack: along the notch's flank, below the notch row, and a cluster
    above it far from the line (at 90 mm, 90 mm): the fit returns the angle to round-off, the
    length 40 mm, the cluster is left out, each side counted."""
    obs, h = crack_observer(), 0.002
    r = np.arange(2, 41) * 0.5 * h  # from h (out of the notch row) to 40 mm
    a = np.radians(angle)
    line = obs.tip + np.column_stack([r * np.cos(a), r * np.sin(a)])
    flank = np.column_stack([np.linspace(0.01, 0.045, 8), np.full(8, 0.025 + 0.8 * h)])
    lower = np.column_stack([np.linspace(0.06, 0.09, 6), np.full(6, 0.002)])
    away = np.array([0.09, 0.09]) + 0.3 * h * np.arange(5)[:, None]
    xy = np.concatenate([line, flank, lower, away])
    crack = obs.crack(xy)
    assert np.array_equal(np.flatnonzero(crack), np.arange(len(line)))
    assert obs.fit_angle(xy[crack] - obs.tip) == pytest.approx(angle, abs=1e-9)
    assert np.hypot(*(xy[crack] - obs.tip).T).max() == pytest.approx(0.04, rel=1e-12)
    sides = obs.sides(xy)
    assert [int(sides[k].sum()) for k in ("flanks", "lower", "upper")] == [8, 6, 44]


def test_the_fit_is_the_least_squares_line_through_the_tip():
    """Two points at (2, 1) and (2, -1) relative to the tip fit the direction +x (0°); (1, 0),
    (0, 1), (1, 1) fit 45°; a single point gives no angle."""
    fit = CrackPath.fit_angle
    assert fit(np.array([[2.0, 1.0], [2.0, -1.0]])) == pytest.approx(0.0, abs=1e-12)
    assert fit(np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])) == pytest.approx(45.0, abs=1e-12)
    assert fit(np.array([[1.0, 0.0]])) is None


def test_the_struck_edge_moves_at_the_impact_velocity():
    c = configuration.validate(configuration.merge(configuration.defaults("kalthoff"),
                                                   {"resolution": {"preset": "tiny"}}, "test"))
    case = build(c)
    nodes = case.problem.nodes
    struck = nodes.fixed[:, 0]
    assert struck.sum() == 2 * 5  # nodes of the edge x = 0 below the notch (y < 25 mm), 2 faces
    assert np.all(nodes.x[struck, 0] == 0) and np.all(nodes.x[struck, 1] < 0.025)
    assert np.all(nodes.prescribed_velocity[struck, 0] == 16.5)
    assert np.all(nodes.fixed[nodes.x[:, 1] == 0, 1])
    assert get_case("kalthoff").estimate_size(c) == (len(nodes), len(case.problem.material_points))


@pytest.mark.parametrize("toml, message", [
    ("[resolution]\ncells = 20\n", "[resolution] cells = 20 is not valid"),
    ("[material]\nsigma_y = 1.0\n", "[material] of this case takes exactly"),
    ("[erosion]\nC = 0.0\n", "[erosion] C = 0.0 is not valid"),
    ('[material]\nerosion_energy = "compressive"\n',
     "[material] NeoHookean: erosion_energy = 'compressive' is not valid; it must be one of "
     "total, tensile"),
])
def test_bad_parameters_of_the_kalthoff_plate_are_one_line(tmp_path, capsys, toml, message):
    (tmp_path / "c.toml").write_text(toml)
    assert cli.main(["run", "kalthoff", "--config", str(tmp_path / "c.toml"),
                     "--out", str(tmp_path / "run")]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "run").exists()

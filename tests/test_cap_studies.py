"""The cap's study tools on a `tiny` run and on data with known answers: the convergence table
and observed order (pyotm.cases.cap.convergence), the circumferential profiles and their
dominant mode (pyotm.cases.cap.necks), and the fragments figure (pyotm.output.fragments_figure)."""

import json
import math

import numpy as np
import pytest

from pyotm import cli
from pyotm.cases.cap.convergence import markdown_table, observed_order, plot, run_metrics
from pyotm.cases.cap.necks import circumference_profiles, dominant_mode, plot_profiles
from pyotm.errors import UserError
from pyotm.output.checkpoint import load_checkpoint
from pyotm.output.fragments_figure import plot_fragments
from pyotm.fragments import find_fragments

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_study")
    assert cli.main(["run", "cap", "--resolution", "tiny", "--quiet", "--threads", "2",
                     "--out", str(out), "--frames", "8"]) == 0
    return out


@pytest.mark.parametrize("p", [1.0, 1.58, 2.0])
def test_observed_order_recovers_the_exponent_for_any_ratios(p):
    h = np.array([3e-3, 1.7e-3, 1.1e-3])
    v = 1800 + 2.5e5 * h**p
    assert observed_order(h, v) == pytest.approx(p, rel=1e-9)
    assert observed_order(h[::-1], v[::-1]) == pytest.approx(p, rel=1e-9)   # any order given


def test_observed_order_is_nan_without_a_monotone_range():
    assert math.isnan(observed_order([3, 2, 1], [1800, 1900, 1850]))
    with pytest.raises(ValueError):
        observed_order([1, 2], [3, 4])


@pytest.mark.parametrize("n", [1, 7, 24])
def test_dominant_mode_finds_the_number_of_necks(n):
    theta = (np.arange(360) + 0.5) * 2 * np.pi / 360
    rng = np.random.default_rng(n)
    signal = 0.3 * (1 + 0.05 * np.cos(n * theta + 0.4)) + 0.002 * rng.normal(size=360)
    mode, amplitude = dominant_mode(signal)
    assert mode == n and amplitude == pytest.approx(0.05, abs=0.002)


def test_convergence_metrics_of_a_run(tiny, tmp_path):
    m = run_metrics(tiny)
    assert m["n_material_points"] == 4074
    erosion = json.loads((tiny / "summary.json").read_text())["parameters"]["erosion"]
    assert erosion["epsilon_rule"] == "geometric-mean" and 2 < erosion["points_per_ball_mean"] < 4
    assert m["epsilon_m"] == pytest.approx(math.sqrt(m["spacing_m"] * 3e-3), rel=1e-12)
    eroded = list(m["eroded_at"].values())
    assert all(0 <= a <= b <= 1 for a, b in zip(eroded, eroded[1:]))
    assert m["eroded_30_to_40"] == pytest.approx(eroded[3] - eroded[2], abs=1e-12)
    assert m["energy_balance_error_max"] < 0.02
    assert m["uniform_strain"] == pytest.approx(m["through_thickness_strain"] / 2)
    table = markdown_table([m, dict(m, run="copy", spacing_m=m["spacing_m"] / 2)])
    assert table.count("\n") == 3 and "tiny_study" in table.splitlines()[2]   # coarse first
    assert plot([m], tmp_path / "c.png").read_bytes().startswith(PNG)
    with pytest.raises(UserError, match="summary"):
        run_metrics(tmp_path)


def test_circumference_profiles_of_a_run(tiny, tmp_path):
    profiles = circumference_profiles(tiny, band_m=(0.060, 0.092), bins=36, t_range_s=(15e-6, 35e-6))
    assert len(profiles) >= 2 and all(15e-6 <= p.t_s <= 35e-6 for p in profiles)
    for p in profiles:
        assert p.plastic_strain.shape == (36,) and np.all(p.plastic_strain >= 0)
        assert np.all(p.thickness_m <= 3e-3 * (1 + 1e-12)) and np.all(p.thickness_m > 0)
        assert np.all((0 <= p.failed_fraction) & (p.failed_fraction <= 1))
    # the plastic strain grows with time in the ring
    assert profiles[-1].plastic_strain.mean() > profiles[0].plastic_strain.mean()
    assert plot_profiles(profiles, tmp_path / "n.png").read_bytes().startswith(PNG)
    with pytest.raises(UserError, match="bins"):
        circumference_profiles(tiny, band_m=(0.060, 0.061), bins=360)


def test_fragments_figure(tiny, tmp_path):
    _, mp, t, _, extra = load_checkpoint(tiny / "checkpoint.npz")
    labels = find_fragments(mp.x, mp.volume, mp.failed).labels
    path = plot_fragments(tmp_path / "f.png", mp.x, mp.volume, labels, mp.failed,
                          mp.discarded, t)
    assert path.read_bytes().startswith(PNG) and path.stat().st_size > 20_000
    assert not list(tmp_path.glob(".*.tmp"))

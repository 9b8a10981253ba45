"""The Marciniak–Kuczynski analysis (pyotm.material.necking): its known answers."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from pyotm.material import J2LinearHardening, Steel304L
from pyotm.material.membrane import equibiaxial_membrane
from pyotm.material.necking import marciniak_kuczynski

SIGMA_Y, H = 100e6, 500e6


def _plane_strain_force(e):
    """Force per unit width / t0 of a rigid-plastic linear-hardening Mises sheet in plane strain
    at major log strain e: sigma_1 = (2/sqrt3) (sigma_y + H (2/sqrt3) e), t = t0 exp(-e)."""
    return 2 / math.sqrt(3) * (SIGMA_Y + H * 2 / math.sqrt(3) * e) * math.exp(-e)


@pytest.mark.parametrize("f0", [0.99, 0.999])
def test_rate_independent_plane_strain_localises_where_the_bulk_force_is_f0_times_the_maximum(f0):
    """Rate independent, plane strain (rho = 0): the groove carries f0 times the homogeneous
    force curve N(e), so it localises when it passes the maximum N(e_H) (Hill's e_H: dN/de = 0,
    h = (sqrt3/2) sigma_eq), with the bulk at N(e*) = f0 N(e_H). Elasticity (sigma/E ~ 3e-3)
    and the step (2.5e-3) bound the difference."""
    mat = J2LinearHardening(density=8000, E=200e9, nu=0.3, sigma_y=SIGMA_Y, H=H)
    e_hill = math.sqrt(3) / 2 * (2 / math.sqrt(3) - SIGMA_Y / H)
    expected = brentq(lambda e: _plane_strain_force(e) - f0 * _plane_strain_force(e_hill),
                      0, e_hill)
    h = marciniak_kuczynski(mat, 1.0, 1.5, f0, path_ratio=0.0, steps=600)
    assert abs(h.limit_strain - expected) < 5e-3
    assert h.limit_strain < e_hill
    # the groove localises at its own maximum force, to within its last increment (<= 10 steps)
    assert abs(h.groove_strain[-1] - e_hill) < 10 * 1.5 / 600


def test_without_a_groove_the_two_zones_are_one_membrane():
    """f0 = 1: the groove follows the bulk to round-off, never localises, and the bulk is the
    equibiaxial membrane of pyotm.material.membrane, step for step."""
    mat = Steel304L()
    h = marciniak_kuczynski(mat, 1e4, 0.3, 1.0, steps=100)
    m = equibiaxial_membrane(mat, 1e4, 0.3, 100)
    assert math.isnan(h.limit_strain) and len(h.strain) == 100
    np.testing.assert_allclose(h.groove_strain, h.strain, rtol=0, atol=1e-10)
    np.testing.assert_allclose(h.thickness_ratio, 1.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(h.bulk_energy_density, m.energy_density, rtol=1e-12)
    np.testing.assert_allclose(h.bulk_thickness_strain, m.thickness_strain, rtol=0, atol=1e-12)
    np.testing.assert_allclose(h.groove_energy_density, h.bulk_energy_density, rtol=1e-6)


def test_304L_shell_necks_earlier_with_a_deeper_groove_and_later_at_a_higher_rate():
    """Equibiaxial 304L: the limit strain falls as the groove deepens and rises with the rate
    (the high-rate branch of eq. 10 is more rate sensitive, which stabilises the sheet); the
    groove is hotter and holds more W than the bulk when it localises."""
    mat = Steel304L()
    limit = {(rate, f0): marciniak_kuczynski(mat, rate, 1.0, f0, steps=250)
             for rate in (1e4, 1e5) for f0 in (0.98, 0.99)}
    for rate in (1e4, 1e5):
        assert limit[rate, 0.98].limit_strain < limit[rate, 0.99].limit_strain
    for f0 in (0.98, 0.99):
        assert limit[1e4, f0].limit_strain < limit[1e5, f0].limit_strain
    h = limit[1e4, 0.99]
    assert h.groove_energy_density[-1] > h.bulk_energy_density[-1]
    assert h.groove_plastic_strain[-1] > h.bulk_plastic_strain[-1]
    assert h.groove_temperature[-1] > mat.T0


@pytest.mark.parametrize("kwargs, name", [({"f0": 0.0}, "f0"), ({"f0": 1.2}, "f0"),
                                          ({"path_ratio": 2.0}, "path_ratio"),
                                          ({"rate": -1.0}, "rate"), ({"steps": 0}, "steps")])
def test_invalid_arguments_are_named(kwargs, name):
    args = {"rate": 1e4, "strain": 0.5, "f0": 0.99} | kwargs
    with pytest.raises(ValueError, match=name):
        marciniak_kuczynski(Steel304L(), **args)


# --- the strip study of benchmarks/necking_strip.py -------------------------------------------
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import necking_strip  # noqa: E402


def test_localisation_is_a_runaway_of_the_centre_not_a_passing_wave():
    """localisation_strain: a centre that runs away from e* = 0.2 while the bulk stops is found
    at e* to one window; an oscillation of the centre about the bulk (a stress wave) is not."""
    t = np.linspace(0.0, 40e-6, 8001)
    nominal = necking_strip.RATE * t
    bulk = np.minimum(nominal, 0.2)
    centre = bulk + 20 * np.maximum(nominal - 0.2, 0.0)
    assert abs(necking_strip.localisation_strain(t, bulk, centre) - 0.2) <= 0.005
    wave = nominal + 0.01 * np.sin(2 * np.pi * t / 0.4e-6)
    assert math.isnan(necking_strip.localisation_strain(t, nominal, wave))


def test_strip_without_a_groove_stretches_uniformly():
    """The strip's set-up: without a groove its centre and its ends strain alike (no stress
    gradient is needed by the uniform solution), and nothing localises."""
    r = necking_strip.run(4, 0.0, strain_max=0.1, aspect=1.0)
    assert r["bulk_strain_end"] >= 0.1
    assert abs(r["centre_strain_end"] - r["bulk_strain_end"]) < 0.005
    assert math.isnan(r["limit_strain"])

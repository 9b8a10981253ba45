"""Known answers for the seeded thickness imperfection (pyotm/imperfection.py) and the imperfect
spherical cap built from it (pyotm/cases/cap/spherical_cap.py, pyotm/cases/cap/problem.py)."""

import numpy as np
import pytest

from pyotm import config
from pyotm.cases.cap import problem as cap_problem
from pyotm.cases.cap.observers import WitnessVelocity
from pyotm.cases.cap.spherical_cap import CapGeometry
from pyotm.imperfection import ThicknessImperfection


def witness(case):
    """The witness nodes of eq. (14) of a cap case (its witness observer's)."""
    return next(o for o in case.observers if isinstance(o, WitnessVelocity)).nodes


def test_field_has_zero_mean_and_the_stated_rms():
    # over a domain much larger than the longest wavelength the cross terms of the plane waves
    # average out and the spatial variance is rms^2 exactly (each cos^2 averages to 1/2)
    field = ThicknessImperfection(0.005, 6e-3, 92e-3, seed=3)
    s = np.linspace(-1.0, 1.0, 801)
    xy = np.stack(np.meshgrid(s, s), axis=-1).reshape(-1, 2)
    delta = field(xy)
    assert abs(delta.mean()) < 0.02 * 0.005
    assert delta.std() == pytest.approx(0.005, rel=0.03)


def test_single_wavelength_field_solves_helmholtz():
    # with wavelength_min = wavelength_max = lambda every wave has |k| = 2 pi / lambda, so
    # laplacian(delta) = -k^2 delta; the 5-point stencil has error (k h)^2 / 12
    lam, h = 0.02, 1e-4
    field = ThicknessImperfection(0.01, lam, lam, seed=7, modes=40)
    x = np.random.default_rng(0).uniform(-0.05, 0.05, (200, 2))
    shifts = [(0, 0), (h, 0), (-h, 0), (0, h), (0, -h)]
    d0, *ds = (field(x + np.array(s)) for s in shifts)
    laplacian = (sum(ds) - 4 * d0) / h**2
    k2 = (2 * np.pi / lam) ** 2
    scale = np.abs(k2 * d0).max()
    np.testing.assert_allclose(laplacian, -k2 * d0, atol=2 * k2 * h**2 / 12 * scale + 1e-6 * scale)


def test_seed_fixes_the_plate_and_zero_rms_is_the_perfect_cap():
    xy = np.random.default_rng(1).uniform(-0.09, 0.09, (50, 2))
    a, b = (ThicknessImperfection(0.01, 6e-3, 92e-3, seed=5)(xy) for _ in range(2))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, ThicknessImperfection(0.01, 6e-3, 92e-3, seed=6)(xy))
    perfect = CapGeometry().mesh(7e-3, 1)
    zero = CapGeometry(imperfection=ThicknessImperfection(0.0, 6e-3, 92e-3)).mesh(7e-3, 1)
    for p, z in zip(perfect, zero):
        np.testing.assert_array_equal(p, z)


@pytest.mark.parametrize("spacing, layers", [(7e-3, 1), (3e-3, 2)])
def test_mesh_carries_the_local_thickness_about_a_fixed_mid_surface(spacing, layers):
    field = ThicknessImperfection(0.02, 6e-3, 92e-3, seed=2)
    geometry = CapGeometry(imperfection=field)
    x, _ = geometry.mesh(spacing, layers)
    n = len(x) // (layers + 1)
    bottom, top = x[:n], x[layers * n:]
    thickness = np.linalg.norm(top - bottom, axis=1)
    # the same field at every resolution: the thickness on each normal is t0 (1 + delta)
    np.testing.assert_allclose(thickness, geometry.local_thickness(bottom), rtol=1e-12)
    np.testing.assert_allclose(thickness, geometry.local_thickness(top), rtol=1e-12)
    assert np.ptp(thickness) > 0.05 * 0.003  # the scatter is there, of the order of 4 rms
    mid = 0.5 * (np.linalg.norm(bottom - geometry.centre, axis=1)
                 + np.linalg.norm(top - geometry.centre, axis=1))
    np.testing.assert_allclose(mid, geometry.radius_of_curvature, rtol=1e-14)


def test_imperfect_cap_keeps_its_surfaces_and_records_the_imperfection():
    c = config.merge(config.defaults(), {"resolution": {"preset": "tiny"},
                                         "geometry": {"thickness_imperfection_rms": 0.02}}, "test")
    perfect = cap_problem.build(config.merge(config.defaults(),
                                             {"resolution": {"preset": "tiny"}}, "test"))
    case = cap_problem.build(config.validate(c))
    assert case.parameters["imperfection"] == {"thickness_rms": 0.02, "wavelength_min_m": 6e-3,
                                               "wavelength_max_m": 0.092, "seed": 0,
                                               "modes": 256}
    assert perfect.parameters["imperfection"] is None
    np.testing.assert_array_equal(witness(case), witness(perfect))
    drive, drive0 = case.problem.tractions[0], perfect.problem.tractions[0]
    assert drive.loaded_boundary.sum() == drive0.loaded_boundary.sum() > 0


@pytest.mark.parametrize("key, value", [("thickness_imperfection_rms", 0.3),
                                        ("thickness_imperfection_rms", -0.01),
                                        ("imperfection_wavelength_min_m", 0.0),
                                        ("imperfection_seed", -1)])
def test_bad_imperfection_parameters_are_named(key, value):
    c = config.merge(config.defaults(), {"geometry": {key: value}}, "test")
    with pytest.raises(config.ParameterError, match=rf"\[geometry\] {key} = "):
        config.validate(c)

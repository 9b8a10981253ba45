"""Known answers for the pressure drive (pyotm/drive.py) and the paper's law, eqs. (6)-(8)."""

import warnings

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from pyotm import drive as D
from pyotm.cases.cap.spherical_cap import CapGeometry, disk_triangulation
from pyotm.discretisation import box_mesh, from_tetrahedra

LITERAL = D.friedlander("paper-literal")
AREAL_DENSITY = 8000.0 * 0.003  # rho * thickness of the cap [kg/m^2]


def uniform(pressure=2.0e9, t=0.0):
    """Eq. (8) with f = T_max = 0: the same pressure everywhere, P_max (T_p - t)/T_p e^{-ct/T_p}."""
    law = D.friedlander("paper-literal", f=0.0, T_max=0.0, P_max=pressure)
    return law, float(law.pressure(0.0, t))


# --- eqs. (6)-(8) -----------------------------------------------------------------------------
def test_law_values_at_known_points():
    P, f, Tm, Tp, c, Rl = (LITERAL.P_max, LITERAL.f, LITERAL.T_max, LITERAL.T_p, LITERAL.c,
                           LITERAL.R_l)
    assert LITERAL.pressure(0.0, 0.0) == pytest.approx(P, rel=1e-15)
    assert LITERAL.arrival_time(Rl) == pytest.approx(10.4e-6, rel=1e-15)
    assert LITERAL.peak_pressure(Rl) == pytest.approx(P * np.exp(-1.745), rel=1e-15)
    # at the edge, t = 2 T_max: the Friedlander factor is 1 (T_p - t + t0 = T_p - t0)
    assert LITERAL.pressure(Rl, 2 * Tm) == pytest.approx(P * np.exp(-f) * np.exp(-2 * c * Tm / Tp),
                                                        rel=1e-14)
    # the Friedlander factor vanishes at t = T_p + t0 and is negative after it
    assert abs(LITERAL.pressure(Rl / 2, Tp + Tm / 2)) < 1e-12 * P
    assert LITERAL.pressure(Rl / 2, Tp + Tm) < 0
    # a hand-evaluated interior value: r = R_l / 2, t = 20 us
    t0, t = 5.2e-6, 20e-6
    expected = 33.3e9 * np.exp(-0.8725) * (Tp - t + t0) / (Tp - t0) * np.exp(-120 * t / Tp)
    assert LITERAL.pressure(Rl / 2, t) == pytest.approx(expected, rel=1e-14)


def test_zero_before_arrival_and_jump_on_arrival():
    r = np.linspace(0.0, LITERAL.R_l, 7)[1:]
    t0 = LITERAL.arrival_time(r)
    assert np.all(LITERAL.pressure(r, t0 * (1 - 1e-9)) == 0.0)
    # on arrival, as printed: p_peak T_p / (T_p - t0) exp(-c t0 / T_p)
    jump = LITERAL.pressure(r, t0)
    Tp = LITERAL.T_p
    np.testing.assert_allclose(jump, LITERAL.peak_pressure(r) * Tp / (Tp - t0)
                               * np.exp(-LITERAL.c * t0 / Tp), rtol=1e-14)
    # behind the front the history is continuous in time and in r
    t = 30e-6
    assert LITERAL.pressure(r, t + 1e-15) == pytest.approx(LITERAL.pressure(r, t), rel=1e-9)
    assert LITERAL.pressure(0.05 + 1e-12, t) == pytest.approx(LITERAL.pressure(0.05, t), rel=1e-9)


@pytest.mark.parametrize("mode", ["paper-literal", "calibrated"])
@pytest.mark.parametrize("r, t", [(0.0, 40e-6), (0.046, 5.0e-6), (0.046, 5.3e-6), (0.046, 40e-6),
                                  (0.092, 1e-3), (0.03, 3.0e-3)])
def test_impulse_closed_form_matches_quadrature(mode, r, t):
    law = D.friedlander(mode)
    t0 = float(law.arrival_time(r))
    numeric = quad(lambda s: float(law.pressure(r, s)), t0, max(t, t0), epsabs=0, epsrel=1e-13,
                   limit=200)[0]
    assert float(law.impulse(r, t)) == pytest.approx(numeric, rel=1e-11, abs=1e-12)


def test_parameters_are_configurable_and_validated():
    law = D.friedlander("paper-literal", P_max=1e9, c=50.0, R_l=0.05)
    assert (law.P_max, law.c, law.R_l, law.f) == (1e9, 50.0, 0.05, 1.745)
    assert D.friedlander("calibrated").c == D.CALIBRATED_C
    assert D.friedlander("calibrated", c=200.0).c == 200.0
    with pytest.raises(ValueError, match="mode"):
        D.friedlander("paper")
    with pytest.raises(ValueError, match="unknown"):
        D.friedlander("paper-literal", Pmax=1.0)
    with pytest.raises(ValueError, match="T_p"):
        D.friedlander("paper-literal", T_p=-1.0)
    with pytest.raises(ValueError, match="T_max r / R_l < T_p"):
        LITERAL.pressure(LITERAL.R_l * 300, 0.0)


# --- rigid-impulse audit, VALIDATION.md §2 ----------------------------------------------------
def test_rigid_impulse_velocities_of_the_printed_drive():
    v = D.rigid_impulse_velocity(LITERAL, np.array([0.0, 0.046, 0.092]), 40e-6, AREAL_DENSITY)
    np.testing.assert_allclose(v, [24.5e3, 7.6e3, 2.3e3], atol=50.0)  # the rounding of §2


def flat_disk_drive(law, spacing=1.5e-3):
    """The back face (outward normal -z) of a flat plate of in-plane radius R_l at z = 0."""
    points, triangles, _ = disk_triangulation(0.092, spacing)
    x = np.column_stack([points, np.zeros(len(points))])
    a, b, c = (x[triangles[:, i]] for i in range(3))
    down = np.cross(b - a, c - a)[:, 2] < 0
    facets = np.where(down[:, None], triangles, triangles[:, [0, 2, 1]])
    return D.FacetPressure(facets, law, reference_x=x), x


def test_audit_of_the_printed_drive_warns_with_the_known_energy():
    drive, x = flat_disk_drive(LITERAL)
    with pytest.warns(UserWarning, match="EXCEEDS"):
        audit = D.audit_drive(drive, x, 8000.0, 0.003, t_end=40e-6)
    continuum = quad(lambda r: np.pi * AREAL_DENSITY * r
                     * float(D.rigid_impulse_velocity(LITERAL, r, 40e-6, AREAL_DENSITY)) ** 2,
                     0.0, 0.092, epsrel=1e-12)[0]
    assert audit.kinetic_energy == pytest.approx(continuum, rel=2e-3)   # quadrature on facets
    assert continuum == pytest.approx(16.6e6, abs=0.05e6)               # VALIDATION.md §2
    assert audit.mass == pytest.approx(0.64, abs=0.005)
    assert audit.energy_ratio == pytest.approx(3.3, abs=0.05)
    assert audit.exceeds_explosive_energy
    # a flat plate: axial impulse = total impulse = sum of int p dt over the facet areas
    assert audit.axial_impulse == pytest.approx(audit.total_impulse, rel=1e-12)
    assert audit.total_impulse == pytest.approx(audit.mass * np.average(
        audit.facet_velocity, weights=np.linalg.norm(drive.area_vectors(x), axis=1)), rel=1e-12)


def test_rigid_impulse_estimate_and_the_fitted_drive_is_energy_consistent():
    """The rigid-impulse estimate of c gives 1.8 km/s at mid-radius for a free patch; the fitted
    CALIBRATED_C (a longer drive, as the shell's membrane forces and erosion take momentum from
    the witness) stays below the charge's energy."""
    estimate = D.rigid_impulse_estimate_of_c()
    assert estimate == pytest.approx(370.38, abs=0.01)
    assert D.CALIBRATED_C < estimate
    law = D.friedlander("calibrated", c=estimate)
    assert float(D.rigid_impulse_velocity(law, 0.046, 40e-6, AREAL_DENSITY)) == pytest.approx(
        1800.0, abs=0.1)
    drive, x = flat_disk_drive(D.friedlander("calibrated"), spacing=3e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        audit = D.audit_drive(drive, x, 8000.0, 0.003)
    assert not audit.exceeds_explosive_energy and audit.energy_ratio < 1


def test_fit_parameter_needs_a_bracket():
    assert D.fit_parameter(lambda c: 100.0 / c, 4.0, (1.0, 100.0), xtol=1e-10) == pytest.approx(25.0)
    with pytest.raises(ValueError, match="bracket"):
        D.fit_parameter(lambda c: 100.0 / c, 4.0, (30.0, 100.0))


# --- FacetPressure --------------------------------------------------------------------------------
def closed_surface():
    vertices, tets = box_mesh([0.02, 0.01, 0.015], [4, 3, 3])
    vertices = vertices + np.random.default_rng(0).uniform(-5e-4, 5e-4, vertices.shape)
    disc = from_tetrahedra(vertices, tets, 1.0)
    return disc.nodes.x, disc.facets


def test_uniform_pressure_on_a_closed_surface_has_no_net_force_or_moment():
    x, facets = closed_surface()
    law, p = uniform(t=1e-6)
    f = np.zeros_like(x)
    D.FacetPressure(facets, law, reference_x=x).add_nodal_forces(1e-6, x, f)
    scale = p * 0.02 * 0.015
    assert np.abs(f.sum(axis=0)).max() < 1e-13 * scale
    assert np.abs(np.cross(x, f).sum(axis=0)).max() < 1e-13 * scale * 0.02
    assert np.abs(f).max() > 1e-3 * scale  # the forces themselves are not zero


def test_forces_add_and_split_equally():
    x = np.array([[0.0, 0, 0], [2.0, 0, 0], [0, 1.0, 0], [5.0, 5.0, 5.0]])
    law, p = uniform(t=0.0)
    f = np.ones((4, 3))
    D.FacetPressure([[0, 1, 2]], law).add_nodal_forces(0.0, x, f)
    # area vector (0, 0, 1): force -p (0, 0, 1), a third on each vertex
    np.testing.assert_allclose(f[:3], np.ones((3, 3)) - [0, 0, p / 3], rtol=1e-15)
    np.testing.assert_array_equal(f[3], np.ones(3))


def test_back_surface_force_is_pressure_times_projected_area():
    geometry = CapGeometry()
    spacing = 8e-3
    disc = geometry.build(spacing=spacing, layers=1)
    law, p = uniform(t=3e-6)
    drive = geometry.pressure_drive(disc, "paper-literal", f=0.0, T_max=0.0, P_max=law.P_max)
    f = np.zeros_like(disc.nodes.x)
    drive.add_nodal_forces(3e-6, disc.nodes.x, f)
    # the back surface is bounded by a regular n-gon of radius R_i sin(alpha) in a plane z = const
    n = int(np.ceil(2 * np.pi * geometry.radius_of_curvature * geometry.half_angle / spacing))
    rho = geometry.inner_radius * np.sin(geometry.half_angle)
    projected = 0.5 * n * rho**2 * np.sin(2 * np.pi / n)
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0, p * projected], rtol=1e-13,
                               atol=1e-13 * p * projected)
    assert projected == pytest.approx(np.pi * rho**2, rel=0.01)


def test_force_follows_the_rotated_facets():
    x, facets = closed_surface()
    law = D.friedlander("paper-literal", R_l=0.02)
    drive = D.FacetPressure(facets[::2], law, reference_x=x)
    Q = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    t = 1.5e-6
    f, f_rot = np.zeros_like(x), np.zeros_like(x)
    drive.add_nodal_forces(t, x, f)
    drive.add_nodal_forces(t, (x - 0.01) @ Q.T + [1.0, 2.0, 3.0], f_rot)
    np.testing.assert_allclose(f_rot, f @ Q.T, rtol=0, atol=1e-12 * np.abs(f).max())
    assert np.abs(f).max() > 0


def test_pressure_is_zero_before_arrival_on_each_facet():
    geometry = CapGeometry()
    disc = geometry.build("tiny")
    drive = geometry.pressure_drive(disc, "paper-literal")
    t = 0.5 * LITERAL.T_max
    p = drive.facet_pressure(t, disc.nodes.x)
    reached = drive.reference_radius <= 0.5 * LITERAL.R_l
    assert np.all(p[~reached] == 0.0) and np.all(p[reached] > 0) and reached.any() and (~reached).any()
    f = np.zeros_like(disc.nodes.x)
    drive.add_nodal_forces(-1e-9, disc.nodes.x, f)
    assert not f.any()


def test_current_radius_mode_measures_r_in_the_moved_configuration():
    x, facets = closed_surface()
    law = D.friedlander("paper-literal", R_l=0.02)
    current = D.FacetPressure(facets, law)
    reference = D.FacetPressure(facets, law, reference_x=x)
    t = 2e-6
    np.testing.assert_array_equal(current.facet_forces(t, x), reference.facet_forces(t, x))
    moved = x + [0.01, 0.0, 0.0]   # away from the axis: the front arrives later, p differs
    assert not np.allclose(current.facet_pressure(t, moved), reference.facet_pressure(t, moved))
    np.testing.assert_allclose(current.radius(moved), reference.radius(moved))


def test_power_of_a_rigid_translation_is_force_dot_velocity():
    x, facets = closed_surface()
    drive = D.FacetPressure(facets[:40], D.friedlander("paper-literal", R_l=0.02), reference_x=x)
    f = np.zeros_like(x)
    drive.add_nodal_forces(1e-6, x, f)
    u = np.array([300.0, -20.0, 1000.0])
    assert drive.power(1e-6, x, np.tile(u, (len(x), 1))) == pytest.approx(f.sum(axis=0) @ u,
                                                                           rel=1e-13)


def test_invalid_arguments_raise():
    x, facets = closed_surface()
    law, _ = uniform()
    with pytest.raises(ValueError, match="facets"):
        D.FacetPressure(facets[:, :2], law)
    with pytest.raises(ValueError, match="pressure"):
        D.FacetPressure(facets, object())
    with pytest.raises(ValueError, match="axis_direction"):
        D.FacetPressure(facets, law, axis_direction=(0, 0, 0))
    drive = D.FacetPressure(facets, law)
    with pytest.raises(ValueError, match="f must"):
        drive.add_nodal_forces(0.0, x, np.zeros((len(x), 2)))
    with pytest.raises(ValueError, match="x must"):
        drive.add_nodal_forces(0.0, x[:5], np.zeros((5, 3)))


def test_facets_of_failed_points_carry_no_load():
    d = from_tetrahedra(*box_mesh((1.0, 1.0, 1.0), (2, 2, 2)), density=1.0)
    bottom = np.all(np.isclose(d.nodes.x[d.facets][:, :, 2], 0.0), axis=1)

    class Uniform:
        def pressure(self, r, t):
            return np.full(np.shape(r), 5.0)

    drive = D.FacetPressure(d.facets[bottom], Uniform(), owners=d.facet_owner[bottom])
    failed = np.zeros(len(d.material_points), dtype=bool)
    f = np.zeros_like(d.nodes.x)
    drive.add_nodal_forces(0.0, d.nodes.x, f, failed)
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0, 5.0], rtol=1e-14, atol=1e-14)  # p A, +z
    failed[d.facet_owner[bottom][:3]] = True  # the points under three of the 8 bottom facets fail
    g = np.zeros_like(d.nodes.x)
    drive.add_nodal_forces(0.0, d.nodes.x, g, failed)
    area = np.linalg.norm(drive.area_vectors(d.nodes.x), axis=1)
    lost = area[failed[d.facet_owner[bottom]]].sum()
    assert lost > 0
    np.testing.assert_allclose(g.sum(axis=0), [0.0, 0.0, 5.0 * (1.0 - lost)], rtol=1e-14, atol=1e-14)


def test_nodal_shares_are_the_sparse_share_matrix_product_to_the_bit():
    """Each vertex takes 1/3 of its facets' forces, summed in facet order: bitwise the product
    of the (node, facet) matrix of 1/3 entries that scipy's CSR makes (the sum of the same
    terms in the same order), also for facets that share nodes and for nodes of no facet."""
    from scipy.sparse import csr_matrix

    rng = np.random.default_rng(4)
    n, k = 50, 400
    facets = np.array([rng.choice(n - 5, 3, replace=False) for _ in range(k)])
    law, _ = uniform(t=0.0)
    pressure = D.FacetPressure(facets, law)
    forces = rng.normal(size=(k, 3)) * 10.0 ** rng.integers(-8, 8, size=(k, 1))
    share = csr_matrix((np.full(3 * k, 1.0 / 3.0), (facets.ravel(), np.repeat(np.arange(k), 3))),
                       shape=(n, k))
    expected = share @ forces
    got = pressure.nodal_shares(forces, n)
    assert np.array_equal(got, expected) and np.all(got[n - 5:] == 0.0)

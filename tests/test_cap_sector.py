"""Known answers for a sector model of the cap: the 60- and 120-degree sector meshes
(pyotm/cases/cap/spherical_cap.py) and the symmetry planes of their cut faces (pyotm/symmetry.py)."""

import numpy as np
import pytest

from pyotm import config
from pyotm.cases.cap import problem as cap_problem
from pyotm.cases.cap.observers import WitnessVelocity
from pyotm.cases.cap.necks import full_circle
from pyotm.cases.cap.spherical_cap import CapGeometry, sector_triangulation, tet_quality
from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.fragments import find_fragments
from pyotm.material import NeoHookean
from pyotm.solver import Problem, Simulation
from pyotm.symmetry import SymmetryPlane


def witness(case):
    """The witness nodes of eq. (14) of a cap case (its witness observer's)."""
    return next(o for o in case.observers if isinstance(o, WitnessVelocity)).nodes


@pytest.mark.parametrize("sector", [60.0, 120.0])
def test_sector_mesh_is_the_sector_of_the_cap(sector):
    geometry = CapGeometry(sector_deg=sector)
    d = geometry.build("default")
    whole = CapGeometry().build("default")
    # the analytic sector volume, to the chord-sagitta error of the whole cap's mesh
    assert d.material_points.volume0.sum() == pytest.approx(geometry.volume(), rel=5e-4)
    assert geometry.volume() == pytest.approx(CapGeometry().volume() * sector / 360, rel=1e-14)
    assert len(d.material_points) == pytest.approx(len(whole.material_points) * sector / 360,
                                                   rel=0.01)
    quality = tet_quality(d.nodes.x, d.tets)
    assert quality["min_dihedral_deg"] > 10 and quality["max_dihedral_deg"] < 150
    assert quality["max_aspect_ratio"] < 3.5
    mp = d.material_points
    assert len(find_fragments(mp.x, mp.volume, mp.failed)) == 1
    # every node on or inside the two cut planes, and those on them found as the symmetry sets
    angle = np.radians(sector)
    planes = geometry.symmetry_planes(d)
    assert len(planes) == 2
    for plane, normal in zip(planes, ([0, 1, 0], [np.sin(angle), -np.cos(angle), 0])):
        distance = d.nodes.x @ np.array(normal)
        assert distance.min() > -1e-12
        np.testing.assert_array_equal(plane.nodes, np.flatnonzero(np.abs(distance) < 3e-5))
        assert np.abs(distance[plane.nodes]).max() < 1e-15
        assert len(plane.nodes) > 0
    assert CapGeometry().symmetry_planes(whole) == []


def test_sector_triangulation_keeps_its_cut_edges_on_lattice_rows():
    points, triangles, on_circle, on_edge = sector_triangulation(0.05, 0.004, 60.0)
    angle = np.radians(60.0)
    for e, direction in enumerate(([1.0, 0.0], [np.cos(angle), np.sin(angle)])):
        along = points[on_edge[:, e]] @ np.array(direction)
        across = points[on_edge[:, e]] @ np.array([-direction[1], direction[0]])
        assert np.abs(across).max() < 1e-15
        gaps = np.diff(np.sort(along))
        assert gaps.min() > 0.5 * 0.004 and gaps.max() < 1.5 * 0.004  # no sliver on the edge
    assert on_edge[:, 0].sum() == on_edge[:, 1].sum()
    assert np.all(np.abs(np.hypot(*points[on_circle].T) - 0.05) < 1e-15)
    a, b = (points[triangles[:, i]] - points[triangles[:, 0]] for i in (1, 2))
    area = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum()
    n_ring = on_circle.sum() - 1  # the polygon inscribed in the arc
    polygon = 0.5 * 0.05**2 * n_ring * np.sin(angle / n_ring)
    assert area == pytest.approx(polygon, rel=1e-12)
    with pytest.raises(ValueError, match="sector_deg"):
        sector_triangulation(0.05, 0.004, 90.0)


def test_bar_held_by_a_symmetry_plane_rings_between_plus_and_minus_v0():
    """A bar (nu = 0: the 1-D wave speed c = sqrt(E / rho) at any cross-section) moving at -v0
    onto a plane of symmetry at its end: the plane holds it both ways (a mirror image moving
    the other way), so its mean velocity goes -v0 -> 0 (t = L/c) -> +v0 (2L/c, where a rigid
    wall would release it) -> 0 (3L/c, in tension) -> -v0 (4L/c), linearly in between; the
    plane's nodes stay on it and the energy is conserved (the plane does no work)."""
    material = NeoHookean(E=1e9, nu=0.0, density=1000.0)
    L, v0 = 1.0, 1.0  # small strain v0 / c = 1e-3
    d = from_tetrahedra(*box_mesh((0.1, 0.1, L), (3, 3, 30)), density=material.density)
    plane = SymmetryPlane(np.flatnonzero(d.nodes.x[:, 2] == 0.0), [0.0, 0.0, 1.0])
    d.nodes.v[:, 2] = -v0
    d.nodes.v[plane.nodes] = 0.0
    sim = Simulation(Problem(d.nodes, d.material_points, material, constraints=[plane]),
                     threads=1)
    c = np.sqrt(material.E / material.density)
    mass = d.material_points.mass.sum()
    history = []
    while sim.time < 4.2 * L / c:
        sim.step()
        history.append((sim.time, sim.linear_momentum()[2] / mass))
    t, v = np.array(history).T
    expected = np.interp((t * c / L) % 4, [0, 1, 2, 3, 4], [-v0, 0, v0, 0, -v0])
    errors = {}
    for tau in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0):
        k = np.argmin(np.abs(t * c / L - tau))
        errors[tau] = abs(v[k] - expected[k]) / v0
    # the max-ent dispersion rounds the corners of the triangle wave (tau = 2, 4); a rigid
    # wall, which holds no tension, would give +v0 at tau = 3 and 4: an error of 1 and 2
    assert max(errors[tau] for tau in (0.5, 1.0, 1.5, 2.5, 3.0, 3.5)) < 0.03, errors
    assert max(errors[2.0], errors[4.0]) < 0.1, errors
    assert np.abs(sim.nodes.x[plane.nodes, 2]).max() == 0.0
    e = sim.energies
    energy0 = 0.5 * mass * v0**2
    assert abs(e["kinetic"] + e["internal"] - energy0) < 0.02 * energy0


def test_symmetry_plane_removes_the_normal_velocity_only_and_books_its_impulse():
    rng = np.random.default_rng(4)
    x, v, m = rng.normal(size=(20, 3)), rng.normal(size=(20, 3)), rng.uniform(1, 2, 20)
    normal = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    plane = SymmetryPlane([2, 5, 11], 3 * normal)
    before = v.copy()
    plane.constrain(x, v, m, 1e-3)
    others = np.setdiff1d(np.arange(20), plane.nodes)
    np.testing.assert_array_equal(v[others], before[others])
    np.testing.assert_allclose(v[plane.nodes] @ normal, 0.0, atol=1e-15)
    tangential = before[plane.nodes] - np.outer(before[plane.nodes] @ normal, normal)
    np.testing.assert_allclose(v[plane.nodes], tangential, atol=1e-15)
    np.testing.assert_allclose(plane.impulse, (m[plane.nodes, None] * (v - before)[plane.nodes]).sum(0),
                               atol=1e-14)
    with pytest.raises(ValueError, match="normal"):
        SymmetryPlane([0], [0.0, 0.0, 0.0])


def test_sector_cap_case_has_its_planes_and_records_the_sector():
    c = config.merge(config.defaults(), {"resolution": {"preset": "tiny"},
                                         "geometry": {"sector_deg": 60.0}}, "test")
    case = cap_problem.build(config.validate(c))
    assert case.parameters["sector_deg"] == 60.0
    assert [type(p) for p in case.problem.constraints] == [SymmetryPlane, SymmetryPlane]
    assert len(witness(case)) > 0
    with pytest.raises(config.ParameterError, match=r"\[geometry\] sector_deg = 90.0"):
        config.validate(config.merge(config.defaults(), {"geometry": {"sector_deg": 90.0}},
                                     "test"))


def test_unfolded_sector_profile_has_the_modes_of_the_whole_cap():
    # a profile with 12 necks around the cap, seen in a 60-degree sector (mirror planes at
    # 0 and 60 degrees hold the cosine modes n = 3 k)
    bins = 60
    theta = (np.arange(bins) + 0.5) * np.radians(60.0) / bins
    whole = full_circle(1.0 + 0.1 * np.cos(12 * theta), 60.0)
    assert len(whole) == 6 * bins
    spectrum = 2 * np.abs(np.fft.rfft(whole)) / len(whole)
    assert int(np.argmax(spectrum[1:])) + 1 == 12
    assert spectrum[12] == pytest.approx(0.1, rel=1e-12)

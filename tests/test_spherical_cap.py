"""Known answers for the spherical-cap geometry (pyotm/cases/cap/spherical_cap.py)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pyotm.cases.cap.spherical_cap import (PRESETS, CapGeometry, disk_triangulation, prism_tetrahedra,
                                       tet_quality)
from pyotm.discretisation import tet_volumes
from pyotm.fragments import find_fragments

GEOMETRY = CapGeometry()


@pytest.fixture(scope="module")
def tiny():
    return GEOMETRY.build("tiny")


@pytest.fixture(scope="module")
def default():
    return GEOMETRY.build("default")


def test_analytic_volume_is_sector_difference():
    # sector of half-angle alpha = spherical cap of height R (1 - cos a) + cone of height R cos a
    def sector(R, a):
        H = R * (1 - np.cos(a))
        return np.pi * H**2 * (3 * R - H) / 3 + np.pi * (R * np.sin(a)) ** 2 * R * np.cos(a) / 3
    g, a = GEOMETRY, GEOMETRY.half_angle
    assert a == pytest.approx(np.arcsin(0.46), rel=1e-15)
    assert g.volume() == pytest.approx(sector(g.outer_radius, a) - sector(g.inner_radius, a),
                                       rel=1e-12)
    # thin-shell limit: mid-surface area x thickness, to O((t / R)^2)
    assert g.volume() == pytest.approx(2 * np.pi * 0.2**2 * (1 - np.cos(a)) * 0.003, rel=1e-4)


@pytest.mark.parametrize("surface, inner, outer", [("mid", 0.1985, 0.2015), ("inner", 0.2, 0.203),
                                                   ("outer", 0.197, 0.2)])
def test_the_surface_that_carries_the_radius(surface, inner, outer):
    g = CapGeometry(surface=surface)
    assert (g.inner_radius, g.outer_radius) == (pytest.approx(inner), pytest.approx(outer))
    disc = g.build("tiny")
    r = np.linalg.norm(disc.nodes.x - g.centre, axis=1)
    assert r.min() == pytest.approx(inner, rel=1e-14) and r.max() == pytest.approx(outer, rel=1e-14)
    # the reference surface passes through the origin at the pole; front faces +z
    assert np.abs(disc.nodes.x[np.argmax(disc.nodes.x[:, 2])]) == pytest.approx(
        [0, 0, outer - 0.2], abs=1e-15)
    assert disc.material_points.volume.sum() == pytest.approx(g.volume(), rel=5e-3)


@pytest.mark.parametrize("resolution", ["tiny", "default", "fine"])
def test_preset_volume_counts_and_shape(resolution):
    disc = GEOMETRY.build(resolution)
    assert disc.material_points.volume.sum() == pytest.approx(GEOMETRY.volume(), rel=5e-3)
    assert np.all(tet_volumes(disc.nodes.x, disc.tets) > 0)
    q = tet_quality(disc.nodes.x, disc.tets)
    assert q["min_dihedral_deg"] > 10 and q["max_dihedral_deg"] < 150 and q["max_aspect_ratio"] < 3.5
    m = len(disc.material_points)
    if resolution == "tiny":
        assert m < 5000
    if resolution == "default":
        assert 30_000 <= m <= 60_000 and PRESETS["default"]["layers"] == 2


@pytest.mark.parametrize("resolution", ["tiny", "default"])
def test_an_intact_cap_is_one_fragment(resolution):
    """Fragments are clusters of overlapping spheres of the points' own volumes (paper §4): a
    preset whose cells are too flat would split an uneroded cap into columns of points."""
    mp = GEOMETRY.build(resolution).material_points
    fragments = find_fragments(mp.x, mp.volume, mp.failed)
    assert len(fragments) == 1 and fragments.n_points[0] == len(mp)


def test_mesh_is_conforming(default):
    # only the back, front and lateral faces are unmatched: 2 T + 2 n_ring layers boundary facets
    layers = PRESETS["default"]["layers"]
    n_tri = len(disk_triangulation(GEOMETRY.radius_of_curvature * GEOMETRY.half_angle,
                                   PRESETS["default"]["spacing"])[1])
    n_ring = int(np.ceil(2 * np.pi * GEOMETRY.radius_of_curvature * GEOMETRY.half_angle
                         / PRESETS["default"]["spacing"]))
    assert len(default.facets) == 2 * n_tri + 2 * n_ring * layers
    assert len(default.tets) == 3 * n_tri * layers


def test_prism_split_with_any_vertex_numbering_is_conforming():
    rng = np.random.default_rng(1)
    points, triangles, _ = disk_triangulation(1.0, 0.25)
    perm = rng.permutation(len(points))
    triangles = np.argsort(perm)[triangles]   # renumber the vertices at random
    tets = prism_tetrahedra(len(points), triangles, 2)
    x = np.vstack([np.column_stack([points[perm], np.full(len(points), z)]) for z in (0, .2, .4)])
    vol = np.abs(tet_volumes(x, tets))
    assert vol.min() > 0
    area = 0.5 * np.abs(np.cross(*(np.column_stack([points[perm][triangles[:, i]]
                                                   - points[perm][triangles[:, 0]],
                                                   np.zeros(len(triangles))]) for i in (1, 2)))[:, 2])
    assert vol.sum() == pytest.approx(0.4 * area.sum(), rel=1e-12)
    faces = np.sort(tets[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3), axis=1)
    _, counts = np.unique(faces, axis=0, return_counts=True)
    n_ring = int(np.ceil(2 * np.pi / 0.25))
    assert counts.max() == 2 and np.count_nonzero(counts == 1) == 2 * len(triangles) + 2 * n_ring * 2


def test_disk_triangulation_is_well_shaped():
    points, triangles, ring = disk_triangulation(0.0956, 1.5e-3)
    assert np.hypot(*points[ring].T) == pytest.approx(0.0956, rel=1e-15)
    assert np.all(np.hypot(*points[~ring].T) < 0.0956)
    a, b, c = (points[triangles[:, i]] for i in range(3))

    def angle(p, q, r):
        u, v = q - p, r - p
        return np.degrees(np.arccos(np.sum(u * v, 1) / np.linalg.norm(u, axis=1)
                                    / np.linalg.norm(v, axis=1)))
    angles = np.stack([angle(a, b, c), angle(b, c, a), angle(c, a, b)])
    assert angles.min() > 30 and angles.max() < 110
    assert np.any(np.all(points == 0.0, axis=1))   # a lattice point at the pole


def test_no_pole_singularity(default):
    h = PRESETS["default"]["spacing"]
    x = default.nodes.x[GEOMETRY.front_nodes(default)]
    dist, _ = cKDTree(x).query(x, k=7)
    R, R_o = GEOMETRY.radius_of_curvature, GEOMETRY.outer_radius
    pole = np.argmin(np.hypot(x[:, 0], x[:, 1]))
    # the pole is an ordinary lattice node with 6 neighbours one arc length h (on the reference
    # surface) away: chord 2 R_o sin(h / 2R) on the front surface
    np.testing.assert_allclose(dist[pole, 1:], 2 * R_o * np.sin(h / (2 * R)), rtol=1e-12)
    assert dist[:, 1].min() > 0.7 * h and dist[:, 1].max() < 1.01 * h * R_o / R


def test_back_facets(default):
    back = GEOMETRY.back_facets(default)
    x = default.nodes.x
    normal = np.cross(x[back[:, 1]] - x[back[:, 0]], x[back[:, 2]] - x[back[:, 0]])
    radial = x[back].mean(axis=1) - GEOMETRY.centre
    cos = np.einsum("ij,ij->i", normal, radial) / np.linalg.norm(normal, axis=1) / np.linalg.norm(
        radial, axis=1)
    assert cos.max() < -0.999   # outward = towards the centre, into the explosive
    area = 0.5 * np.linalg.norm(normal, axis=1).sum()
    analytic = 2 * np.pi * GEOMETRY.inner_radius**2 * (1 - np.cos(GEOMETRY.half_angle))
    assert area == pytest.approx(analytic, rel=5e-3)
    assert len(back) == len(default.facets) - len(back) - 2 * PRESETS["default"]["layers"] * int(
        np.ceil(2 * np.pi * 0.2 * GEOMETRY.half_angle / PRESETS["default"]["spacing"]))


def test_front_and_witness_nodes(default):
    front = GEOMETRY.front_nodes(default)
    x = default.nodes.x
    assert np.linalg.norm(x[front] - GEOMETRY.centre, axis=1) == pytest.approx(GEOMETRY.outer_radius,
                                                                               rel=1e-14)
    assert len(front) == len(x) // (PRESETS["default"]["layers"] + 1)
    witness = GEOMETRY.witness_nodes(default)
    assert np.isin(witness, front).all()
    r = np.hypot(x[witness, 0], x[witness, 1])
    h = PRESETS["default"]["spacing"] * GEOMETRY.outer_radius / GEOMETRY.radius_of_curvature
    assert np.all(np.abs(r - 0.046) <= 0.5 * h * (1 + 1e-9))
    # a ring around the axis: about 2 pi R_l / 2 x one spacing / (area per node sqrt(3)/2 h^2)
    expected = 2 * np.pi * 0.046 * h / (np.sqrt(3) / 2 * h**2)
    assert 0.7 * expected < len(witness) < 1.3 * expected
    assert np.abs(x[witness, :2].mean(axis=0)).max() < 1e-3 * 0.046
    narrow = GEOMETRY.witness_nodes(default, radius=0.03, band=0.5 * h)
    assert np.all(np.abs(np.hypot(*x[narrow, :2].T) - 0.03) <= 0.25 * h) and len(narrow) > 0


def test_pressure_drive_pushes_the_cap_forward(tiny):
    drive = GEOMETRY.pressure_drive(tiny, "paper-literal")
    np.testing.assert_array_equal(drive.facets, GEOMETRY.back_facets(tiny))
    assert drive.law.R_l == GEOMETRY.in_plane_radius
    f = np.zeros_like(tiny.nodes.x)
    drive.add_nodal_forces(12e-6, tiny.nodes.x, f)
    total = f.sum(axis=0)
    assert total[2] > 0 and np.abs(total[:2]).max() < 1e-10 * total[2]


def test_invalid_arguments_raise():
    with pytest.raises(ValueError, match="surface"):
        CapGeometry(surface="middle")
    with pytest.raises(ValueError, match="in_plane_radius"):
        CapGeometry(in_plane_radius=0.3)
    with pytest.raises(ValueError, match="thickness"):
        CapGeometry(thickness=-1.0)
    with pytest.raises(ValueError, match="resolution"):
        GEOMETRY.build("coarse")
    with pytest.raises(ValueError, match="spacing and layers"):
        GEOMETRY.build(spacing=0.01)
    with pytest.raises(ValueError, match="layers"):
        GEOMETRY.build(spacing=0.01, layers=0)
    with pytest.raises(ValueError, match="spacing"):
        disk_triangulation(0.1, 0.05)

"""The pressure of the products follows the intact surface they reach through eroded material."""

import numpy as np
import pytest

from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.exposed_surface import ExposedSurfacePressure

P = 5.0  # Pa


class Uniform:
    def pressure(self, r, t):
        return np.full(np.shape(r), P)


@pytest.fixture(scope="module")
def slab():
    """A 1 x 1 x 0.5 slab of 4 x 4 x 2 Kuhn cells loaded on its bottom face z = 0."""
    d = from_tetrahedra(*box_mesh((1.0, 1.0, 0.5), (4, 4, 2)), density=1.0)
    bottom = np.all(np.isclose(d.nodes.x[d.facets][:, :, 2], 0.0), axis=1)
    drive = ExposedSurfacePressure(d.tets, d.facets[bottom], d.facet_owner[bottom], Uniform())
    return d, drive


def net_force(drive, d, failed):
    f = np.zeros_like(d.nodes.x)
    drive.add_nodal_forces(0.0, d.nodes.x, f, failed)
    moment = np.cross(d.nodes.x - 0.5, f).sum(axis=0)
    return f.sum(axis=0), moment


def cells_of(d, lo, hi):
    """Material points whose barycentre lies in the box [lo, hi]."""
    x = d.material_points.x
    return np.all((x >= lo) & (x <= hi), axis=1)


def test_intact_slab_is_loaded_on_its_bottom(slab):
    d, drive = slab
    force, _ = net_force(drive, d, np.zeros(len(d.material_points), bool))
    np.testing.assert_allclose(force, [0.0, 0.0, P], atol=1e-13)
    assert len(drive.facets) == 2 * 16


def test_a_pocket_eroded_from_the_bottom_moves_the_load_but_not_the_net_force(slab):
    """The products fill a pocket (a cell column half-way up, plus a side branch): the pressure
    acts on its walls and roof, a closed surface with the rest of the bottom, so the net force
    stays p A along +z and the walls' forces cancel."""
    d, drive = slab
    failed = cells_of(d, [0.25, 0.25, 0.0], [0.5, 0.5, 0.25]) | cells_of(d, [0.5, 0.25, 0.0],
                                                                          [0.75, 0.5, 0.25])
    assert failed.sum() == 12
    force, _ = net_force(drive, d, failed)
    np.testing.assert_allclose(force, [0.0, 0.0, P], atol=1e-13)
    assert len(drive.facets) > 2 * 16  # walls and roof joined the loaded bottom


def test_cracks_the_products_cannot_reach_are_not_loaded(slab):
    d, drive = slab
    inside = cells_of(d, [0.25, 0.25, 0.25], [0.5, 0.5, 0.5])  # top layer: not connected
    assert inside.any()
    net_force(drive, d, inside)
    assert not drive.products_region(inside).any()
    assert len(drive.facets) == 2 * 16


def test_a_perforation_loses_the_pressure_of_its_cross_section(slab):
    """A column eroded through the whole thickness: its walls are vertical (no axial force), so
    the net force is p (A - a) with a = 1/16 the column's cross-section."""
    d, drive = slab
    column = cells_of(d, [0.25, 0.25, 0.0], [0.5, 0.5, 0.5])
    assert column.sum() == 12
    force, _ = net_force(drive, d, column)
    np.testing.assert_allclose(force, [0.0, 0.0, P * (1 - 1 / 16)], atol=1e-13)


def test_load_follows_the_erosion_mask_both_ways_and_power_is_consistent(slab):
    """The loaded set is a function of the mask (recomputed when it changes, also back: a
    restarted run rebuilds it from the mask alone), and the power is F . v of the load."""
    d, drive = slab
    intact = np.zeros(len(d.material_points), bool)
    pocket = cells_of(d, [0.0, 0.0, 0.0], [0.25, 0.25, 0.25])
    before = net_force(drive, d, intact)
    net_force(drive, d, pocket)
    pocket_faces = drive.facets.copy()
    fresh = ExposedSurfacePressure(d.tets, *_bottom(d), Uniform())
    net_force(fresh, d, pocket)
    assert np.array_equal(fresh.facets, pocket_faces)
    np.testing.assert_allclose(net_force(drive, d, intact)[0], before[0], atol=1e-15)
    v = np.tile([0.1, -0.2, 0.3], (len(d.nodes.x), 1))
    assert drive.power(0.0, d.nodes.x, v) == pytest.approx(P * 0.3, rel=1e-12)


def _bottom(d):
    bottom = np.all(np.isclose(d.nodes.x[d.facets][:, :, 2], 0.0), axis=1)
    return d.facets[bottom], d.facet_owner[bottom]


def test_bad_input_is_rejected(slab):
    d, _ = slab
    facets, owners = _bottom(d)
    with pytest.raises(ValueError, match="owner"):
        ExposedSurfacePressure(d.tets, facets, (owners + 1) % len(d.tets), Uniform())
    with pytest.raises(ValueError, match="tets"):
        ExposedSurfacePressure(d.tets[:, :3], facets, owners, Uniform())
    drive = ExposedSurfacePressure(d.tets, facets, owners, Uniform())
    with pytest.raises(ValueError, match="failed"):
        drive.add_nodal_forces(0.0, d.nodes.x, np.zeros_like(d.nodes.x), np.zeros(3, bool))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grown_region_is_the_whole_region_of_every_growing_mask(seed):
    """Failure grows the mask step by step (pockets that start cut off from the bottom and are
    bridged later included): the region grown from the last call's is, at every step, the set
    that connected components give for the whole mask; a mask that shrinks is found whole."""
    d = from_tetrahedra(*box_mesh((1.0, 1.0, 0.5), (6, 6, 3)), density=1.0)
    bottom = np.all(np.isclose(d.nodes.x[d.facets][:, :, 2], 0.0), axis=1)
    drive = ExposedSurfacePressure(d.tets, d.facets[bottom], d.facet_owner[bottom], Uniform())
    rng = np.random.default_rng(seed)
    m = len(d.material_points)
    failed = np.zeros(m, bool)
    grew = 0
    for _ in range(25):
        failed = failed | (rng.random(m) < 0.04)
        region = drive.products_region(failed)
        np.testing.assert_array_equal(region, drive._whole_region(failed))
        grew += int(region.sum())
    assert 0 < grew and region.sum() < failed.sum() <= m  # some failures the products reach, not all
    fewer = failed & (rng.random(m) < 0.5)
    np.testing.assert_array_equal(drive.products_region(fewer), drive._whole_region(fewer))


@pytest.mark.parametrize("seed", [0, 1])
def test_faces_updated_where_the_mask_changed_are_those_of_the_whole_mask(seed):
    """The loaded faces that a growing mask updates at the tetrahedra that changed (and the
    faces opposite them) are, at every step, those of the whole evaluation of the mask: the
    same ids in the same order, so the same nodal forces to the bit; after a mask that shrinks
    (a restart from another state) the faces are found whole again."""
    d = from_tetrahedra(*box_mesh((1.0, 1.0, 0.5), (6, 6, 3)), density=1.0)
    bottom = np.all(np.isclose(d.nodes.x[d.facets][:, :, 2], 0.0), axis=1)
    args = (d.tets, d.facets[bottom], d.facet_owner[bottom], Uniform())
    drive = ExposedSurfacePressure(*args)
    rng = np.random.default_rng(seed)
    m = len(d.material_points)
    failed = np.zeros(m, bool)
    changed = 0
    for step in range(25):
        if step != 7:  # one step without new failures
            failed = failed | (rng.random(m) < 0.03)
        whole = ExposedSurfacePressure(*args).loaded_faces(failed)
        faces = drive.loaded_faces(failed)
        np.testing.assert_array_equal(faces, whole)
        f, f_whole = np.zeros_like(d.nodes.x), np.zeros_like(d.nodes.x)
        drive.add_nodal_forces(0.0, d.nodes.x, f, failed)
        ExposedSurfacePressure(*args).add_nodal_forces(0.0, d.nodes.x, f_whole, failed)
        np.testing.assert_array_equal(f, f_whole)
        changed += int(not np.array_equal(faces, ExposedSurfacePressure(*args).loaded_faces(
            np.zeros(m, bool))))
    assert changed > 0 and drive._loaded_of is not None
    fewer = failed & (rng.random(m) < 0.5)
    np.testing.assert_array_equal(drive.loaded_faces(fewer),
                                  ExposedSurfacePressure(*args).loaded_faces(fewer))


@pytest.mark.parametrize("pocket", [False, True])
def test_the_loaded_facets_are_every_node_the_forces_read(slab, pocket):
    """``loaded_facets(failed)`` (what a distributed run makes current at the owners of their
    vertices): the forces are zero off their nodes, unchanged when every other node moves, and
    they change when one of their nodes does."""
    d, drive = slab
    failed = np.zeros(len(d.material_points), bool)
    if pocket:
        failed |= cells_of(d, [0.25, 0.25, 0.0], [0.5, 0.5, 0.25])
    facets = drive.loaded_facets(failed)
    read = np.zeros(len(d.nodes.x), dtype=bool)
    read[facets.ravel()] = True
    x = d.nodes.x.copy()
    f = np.zeros_like(x)
    drive.add_nodal_forces(0.0, x, f, failed)
    assert np.all(f[~read] == 0.0) and np.all(np.any(f[read] != 0.0, axis=1))
    moved = x.copy()
    moved[~read] += np.random.default_rng(1).uniform(-0.1, 0.1, moved[~read].shape)
    g = np.zeros_like(x)
    drive.add_nodal_forces(0.0, moved, g, failed)
    assert np.array_equal(f, g)
    moved[np.flatnonzero(read)[0]] += 0.05
    h = np.zeros_like(x)
    drive.add_nodal_forces(0.0, moved, h, failed)
    assert not np.array_equal(f, h)
    drive.loaded_facets(np.zeros(len(d.material_points), bool))  # the fixture's mask again

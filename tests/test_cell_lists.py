"""The cell-list builders of fortran/neighbours.f90 give the sets scipy's cKDTree gives.

Nodal Verlet lists (NodalNeighbourhoods, maxent.ball_neighbours) against ``query_ball_point``,
epsilon-lists (EpsilonNeighbours) against ``query_pairs``, on random clouds, a lattice whose
distances tie with the radius, cap-like point sets and the degenerate cases (no points, one
point, skin 0, targets spread over a huge box); rows sorted, independent of the thread count
and of the cell size; the transposed lists equal a stable argsort.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pyotm import _kernels, maxent
from pyotm._threads import using_threads
from pyotm.cases.cap.spherical_cap import CapGeometry
from pyotm.erosion import EpsilonNeighbours
from pyotm.neighbours import (CellList, NodalNeighbourhoods, count_missing, transposed,
                              within_radius)


def kdtree_rows(nodes, points, radius):
    """CSR of cKDTree.query_ball_point (the builder the cell lists replace), rows sorted."""
    rows = cKDTree(nodes).query_ball_point(points, radius, return_sorted=True)
    indptr = np.zeros(len(points) + 1, dtype=np.intc)
    np.cumsum([len(r) for r in rows], out=indptr[1:])
    indices = np.array([i for r in rows for i in r], dtype=np.intc)
    return indptr, indices


def kdtree_pairs(x, radius, keep=None):
    """Symmetric CSR of cKDTree.query_pairs over the points ``keep`` (default all), rows sorted."""
    keep = np.arange(len(x)) if keep is None else keep
    rows = [[] for _ in range(len(x))]
    if len(keep):
        for i, j in cKDTree(x[keep]).query_pairs(radius):
            rows[keep[i]].append(keep[j])
            rows[keep[j]].append(keep[i])
    indptr = np.zeros(len(x) + 1, dtype=np.intc)
    np.cumsum([len(r) for r in rows], out=indptr[1:])
    indices = np.array([i for r in rows for i in sorted(r)], dtype=np.intc)
    return indptr, indices


def assert_same_csr(actual, expected):
    assert np.array_equal(actual[0], expected[0])
    assert np.array_equal(actual[1], expected[1])


def cap_points(resolution="tiny"):
    d = CapGeometry().build(resolution, density=8000.0)
    return d.nodes.x, d.material_points.x, d.material_points.spacing


def random_cloud(rng, n=500, m=400):
    return rng.random((n, 3)), rng.random((m, 3)), rng.uniform(0.05, 0.2, m)


def lattice(k=8, h=0.1):
    axis = np.arange(k) * h
    return np.ascontiguousarray(np.stack(np.meshgrid(axis, axis, axis, indexing="ij"),
                                         -1).reshape(-1, 3))


# --- the kernels against cKDTree -------------------------------------------------------------

@pytest.mark.parametrize("cell_fraction", [0.25, 0.5, 1.0, 2.5])
def test_ball_search_equals_kdtree_on_a_random_cloud(cell_fraction):
    nodes, points, radius = random_cloud(np.random.default_rng(1))
    skip = np.zeros(len(points), dtype=bool)
    csr = within_radius(CellList(nodes, cell_fraction * np.median(radius)), points, radius, skip)
    assert_same_csr(csr, kdtree_rows(nodes, points, radius))


@pytest.mark.parametrize("radius", [0.12, 0.3])
def test_ball_search_equals_kdtree_for_short_and_long_rows(radius):
    """Rows of tens of targets (sorted by rank in the kernel) and of hundreds (Shell sort):
    both come out increasing, and the sets are cKDTree's."""
    rng = np.random.default_rng(7)
    nodes, points = rng.random((4000, 3)), rng.random((300, 3))
    radii = np.full(len(points), radius)
    csr = within_radius(CellList(nodes, float(radius)), points, radii)
    lengths = np.diff(csr[0])
    assert (lengths.max() > 160) == (radius > 0.2)  # the rank sort takes rows of up to 160
    assert_same_csr(csr, kdtree_rows(nodes, points, radii))


def test_ball_search_equals_kdtree_where_distances_tie_with_the_radius():
    """On a lattice the distances of neighbours equal the radius (h, h sqrt 2) up to rounding:
    the test |d|^2 <= r^2 must be decided as cKDTree decides it."""
    x = lattice()
    for r in (0.1, 0.1 * np.sqrt(2.0), 0.2):
        radius = np.full(len(x), r)
        csr = within_radius(CellList(x, 0.5 * r), x, radius)
        assert_same_csr(csr, kdtree_rows(x, x, radius))
        assert_same_csr(within_radius(CellList(x, 0.5 * r), x, radius, exclude_self=True),
                        kdtree_pairs(x, r))


def test_ball_search_equals_kdtree_on_the_cap():
    nodes, points, spacing = cap_points()
    radius = maxent.support_radius(spacing) * 1.15
    assert_same_csr(maxent.ball_neighbours(nodes, points, radius),
                    kdtree_rows(nodes, points, radius))


def test_visiting_order_does_not_change_the_lists():
    nodes, points, radius = random_cloud(np.random.default_rng(12))
    cells = CellList(nodes, 0.15)
    ids = np.arange(len(points), dtype=np.intc)
    in_cell_order = within_radius(cells, points, radius)
    for visit in (ids, ids[::-1], np.random.default_rng(13).permutation(ids)):
        assert_same_csr(within_radius(cells, points, radius, visit=visit), in_cell_order)
    assert_same_csr(in_cell_order, kdtree_rows(nodes, points, radius))


def test_skipped_points_get_empty_rows_and_the_rest_is_unchanged():
    nodes, points, radius = random_cloud(np.random.default_rng(2))
    skip = np.random.default_rng(3).random(len(points)) < 0.3
    indptr, indices = within_radius(CellList(nodes, 0.1), points, radius, skip)
    full = kdtree_rows(nodes, points, radius)
    for p in range(len(points)):
        row = indices[indptr[p]:indptr[p + 1]]
        assert len(row) == 0 if skip[p] else np.array_equal(row, full[1][full[0][p]:full[0][p + 1]])


def test_targets_spread_over_a_huge_box_and_far_points():
    """Targets 1e7 radii apart (the cell is widened until the keys fit) and points far from
    every target (their window lies outside the grid) are handled."""
    rng = np.random.default_rng(4)
    nodes = rng.random((200, 3))
    nodes[:3] += [1e6, -3e6, 2e6]
    points = np.concatenate([rng.random((100, 3)), [[-50.0, 0, 0], [0, 1e6, 0]]])
    radius = np.full(len(points), 0.2)
    cells = CellList(nodes, 0.1)
    assert cells.cell >= 0.1
    assert_same_csr(within_radius(cells, points, radius), kdtree_rows(nodes, points, radius))


def test_one_target_one_point_and_no_points():
    one = np.array([[0.5, 0.5, 0.5]])
    assert_same_csr(within_radius(CellList(one, 0.1), one, np.array([0.2])),
                    (np.array([0, 1]), np.array([0])))
    assert_same_csr(within_radius(CellList(one, 0.1), one, np.array([0.2]), exclude_self=True),
                    (np.array([0, 0]), np.array([], dtype=np.intc)))
    none = np.zeros((0, 3))
    assert_same_csr(within_radius(CellList(one, 0.1), none, np.zeros(0)),
                    (np.array([0]), np.array([], dtype=np.intc)))
    with pytest.raises(ValueError, match="at least one target"):
        CellList(none, 0.1)


def test_kernels_copy_nothing(no_array_copies):
    nodes, points, radius = random_cloud(np.random.default_rng(5), 100, 80)
    cells = CellList(nodes, 0.1)
    with no_array_copies():
        indptr, indices = within_radius(cells, points, radius)
        count_missing(cells, points, nodes, radius, indptr, indices,
                      np.arange(80, dtype=np.intc), np.zeros(100, dtype=np.intc))
        transposed(indptr, indices, len(nodes))


def test_lists_do_not_depend_on_the_thread_count():
    nodes, points, spacing = cap_points()
    radius = maxent.support_radius(spacing) * 1.3
    eps = 1.2 * float(np.median(spacing))
    intact = np.random.default_rng(14).random(len(points)) > 0.1
    results = []
    for threads in (1, 2, 3):
        with using_threads(threads):
            csr = maxent.ball_neighbours(nodes, points, radius)
            keep = np.flatnonzero(intact).astype(np.intc)
            squeezed = np.ascontiguousarray(points * [1.0, 0.85, 1.0])  # pairs come closer
            stale = EpsilonNeighbours(eps, 0.1 * eps).update(points, intact)
            missing = count_missing(CellList(squeezed[keep], eps, ids=keep), squeezed,
                                    squeezed, np.full(len(points), eps), *stale, keep, ~intact,
                                    exclude_self=True)
            results.append(csr + transposed(*csr, len(nodes))
                           + EpsilonNeighbours(eps, 0.3 * eps).update(points, intact)
                           + (missing,))
    assert np.any(results[0][-1] > 0)
    for other in results[1:]:
        for a, b in zip(results[0], other):
            assert np.array_equal(a, b)


def test_transposed_lists_equal_a_stable_argsort():
    nodes, points, radius = random_cloud(np.random.default_rng(6))
    indptr, indices = within_radius(CellList(nodes, 0.1), points, radius)
    node_ptr, entry, entry_row = transposed(indptr, indices, len(nodes) + 5)  # 5 unused nodes
    assert np.array_equal(entry, np.argsort(indices, kind="stable"))
    rows = np.repeat(np.arange(len(points)), np.diff(indptr))
    assert np.array_equal(entry_row, rows[entry])
    assert np.array_equal(node_ptr[1:], np.cumsum(np.bincount(indices, minlength=len(nodes) + 5)))
    assert node_ptr[0] == 0
    empty = transposed(np.zeros(4, dtype=np.intc), np.zeros(0, dtype=np.intc), 3)
    assert [len(a) for a in empty] == [4, 0, 0] and not np.any(empty[0])


# --- the Verlet lists --------------------------------------------------------------------------

@pytest.mark.parametrize("skin", [0.0, 0.15])
def test_nodal_build_equals_kdtree(skin):
    nodes, points, spacing = cap_points()
    radius = maxent.support_radius(spacing)
    nb = NodalNeighbourhoods(skin=skin)
    assert nb.update(nodes, points, radius)
    assert_same_csr((nb.indptr, nb.indices), kdtree_rows(nodes, points, radius * (1 + skin)))


def test_nodal_build_leaves_skipped_rows_empty_and_rebuilds_when_one_is_needed():
    nodes, points, radius = random_cloud(np.random.default_rng(7))
    skip = np.zeros(len(points), dtype=bool)
    skip[::3] = True
    nb = NodalNeighbourhoods(skin=0.1)
    nb.update(nodes, points, radius, skip=skip)
    full = kdtree_rows(nodes, points, radius * 1.1)
    counts = np.diff(nb.indptr)
    assert np.all(counts[skip] == 0)
    assert np.array_equal(counts[~skip], np.diff(full[0])[~skip])
    assert not nb.update(nodes, points, radius, skip=skip)  # nothing moved
    assert nb.update(nodes, points, radius)  # the skipped points are needed: rebuilt
    assert_same_csr((nb.indptr, nb.indices), full)


def test_nodal_lists_with_no_nodes_or_no_points():
    nb = NodalNeighbourhoods(skin=0.1)
    nb.update(np.zeros((0, 3)), np.random.default_rng(0).random((4, 3)), np.full(4, 0.1))
    assert np.array_equal(nb.indptr, np.zeros(5)) and len(nb.indices) == 0
    nb = NodalNeighbourhoods(skin=0.1)
    nb.update(np.random.default_rng(0).random((4, 3)), np.zeros((0, 3)), np.zeros(0))
    assert np.array_equal(nb.indptr, [0]) and len(nb.indices) == 0 and len(nb.node_ptr) == 5


@pytest.mark.parametrize("skin", [0.0, 0.3e-3])
def test_epsilon_build_equals_kdtree_pairs(skin):
    rng = np.random.default_rng(8)
    x = rng.uniform(0.0, 1e-2, (600, 3))
    intact = rng.random(600) > 0.25
    nb = EpsilonNeighbours(1.2e-3, skin)
    assert_same_csr(nb.update(x, intact), kdtree_pairs(x, 1.2e-3 + skin, np.flatnonzero(intact)))


def test_epsilon_build_equals_kdtree_pairs_on_the_cap():
    _, x, spacing = cap_points()
    eps = 1.2 * float(np.median(spacing))
    nb = EpsilonNeighbours(eps, 0.3 * eps)
    assert_same_csr(nb.update(x), kdtree_pairs(x, 1.3 * eps))


def test_epsilon_lists_of_one_point_no_point_and_none_intact():
    nb = EpsilonNeighbours(1.0, 0.0)
    assert_same_csr(nb.update(np.zeros((1, 3))), (np.array([0, 0]), np.zeros(0)))
    assert_same_csr(EpsilonNeighbours(1.0, 0.1).update(np.zeros((0, 3))), (np.array([0]),
                                                                             np.zeros(0)))
    x = np.random.default_rng(9).random((5, 3))
    nb = EpsilonNeighbours(1.0, 0.1)
    assert_same_csr(nb.update(x, np.zeros(5, dtype=bool)), (np.zeros(6), np.zeros(0)))
    assert nb._complete(x + 1.0, np.zeros(5, dtype=bool), 1.05)


def test_epsilon_check_finds_exactly_the_missing_pairs():
    """The exact check keeps a list that holds every intact pair within the radius and
    rejects one that lacks a single pair (a failed point's pairs do not count)."""
    rng = np.random.default_rng(10)
    x = rng.uniform(0.0, 1e-2, (400, 3))
    intact = rng.random(400) > 0.2
    nb = EpsilonNeighbours(1.0e-3, 0.4e-3)
    nb.update(x, intact)
    assert nb._complete(x, intact, 1.2e-3)
    p = int(np.flatnonzero(intact & (np.diff(nb.indptr) > 0))[0])
    q = nb.indices[nb.indptr[p]]  # drop the pair (p, q) from p's row only
    distance = np.linalg.norm(x[p] - x[q])
    nb.indices = np.delete(nb.indices, nb.indptr[p])
    nb.indptr = nb.indptr.copy()
    nb.indptr[p + 1:] -= 1
    assert not nb._complete(x, intact, distance * (1 + 1e-12))
    assert nb._complete(x, intact, distance * (1 - 1e-12))  # the pair lies outside: not missing
    failed = intact.copy()
    failed[q] = False
    assert nb._complete(x, failed, distance * (1 + 1e-12))  # q has failed: it does not count


def test_missing_count_kernel_against_numpy_for_the_epsilon_lists(no_array_copies):
    rng = np.random.default_rng(11)
    x = rng.uniform(0.0, 1e-2, (300, 3))
    nb = EpsilonNeighbours(1.0e-3, 0.5e-3)
    indptr, indices = nb.update(x)
    x = x + rng.normal(0.0, 0.3e-3, x.shape)
    failed = (rng.random(300) < 0.2).astype(np.intc)
    keep = np.flatnonzero(failed == 0)
    cells = CellList(x[keep], 0.6e-3, ids=keep)
    missing = np.empty(300, dtype=np.intc)
    with no_array_copies():
        _kernels.count_missing(x.T, cells.xs.T, cells.order, x.T, np.full(300, 1.3e-3), indptr,
                               indices, keep[::-1].astype(np.intc), failed, 1,
                               *cells.arguments(), missing)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    close = (d <= 1.3e-3) & ~np.eye(300, dtype=bool) & (failed[None] == 0) & (failed[:, None] == 0)
    rows = np.repeat(np.arange(300), np.diff(indptr))
    listed = np.zeros((300, 300), dtype=bool)
    listed[rows, indices] = True
    assert np.array_equal(missing, np.sum(close & ~listed, axis=1))  # 0 for the failed points
    assert np.any(missing > 0) and np.any((missing == 0) & (failed == 0))


@pytest.mark.parametrize("threads", [1, 2])
def test_box_kernels_equal_their_numpy_twins(no_array_copies, threads):
    """bounding_box and flagged_in_box (PointHalo's two passes) against numpy: the box of the
    flagged points, and the flagged points within a box whose faces pass through points (the
    comparisons are inclusive), a point off in each coordinate, and none flagged."""
    rng = np.random.default_rng(7)
    x = rng.random((2_000, 3))
    x[:50] = np.round(x[:50], 1)  # on the box's faces below
    flags = (rng.random(2_000) < 0.7).astype(np.intc)
    low, high = np.array([0.2, 0.1, 0.3]), np.array([0.8, 0.7, 0.9])
    inside = np.empty(2_000, dtype=np.intc)
    with using_threads(threads), no_array_copies():
        box = _kernels.bounding_box(x.T, flags)
        _kernels.flagged_in_box(x.T, flags, low, high, inside)
    on = flags.astype(bool)
    np.testing.assert_array_equal(box[0], x[on].min(axis=0))
    np.testing.assert_array_equal(box[1], x[on].max(axis=0))
    twin = on & np.all((x >= low) & (x <= high), axis=1)
    np.testing.assert_array_equal(inside.astype(bool), twin)
    assert np.any(twin & np.any((x == low) | (x == high), axis=1))  # ties on a face are in
    assert 0 < twin.sum() < on.sum()
    flags[:] = 0
    _kernels.flagged_in_box(x.T, flags, low, high, inside)
    assert not inside.any()

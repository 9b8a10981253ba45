"""The Verlet lists never miss a node within the support radius, and are not rebuilt needlessly."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from pyotm import _kernels
from pyotm._threads import using_threads
from pyotm.neighbours import (BoxWork, CellList, NodalNeighbourhoods, displacement_exceeds,
                              local_displacement_bound)


def exact_neighbours(x_nodes, x_points, radius):
    return cdist(x_points, x_nodes) <= radius[:, None]


def listed(nb, m, n):
    mask = np.zeros((m, n), dtype=bool)
    rows = np.repeat(np.arange(m), np.diff(nb.indptr))
    mask[rows, nb.indices] = True
    return mask


@pytest.mark.parametrize("skin", [0.0, 0.1, 0.5])
def test_skin_never_misses_a_neighbour_under_random_motion(skin):
    rng = np.random.default_rng(11)
    n, m = 400, 300
    x_nodes, x_points = rng.random((n, 3)), rng.random((m, 3))
    radius = np.full(m, 0.15)
    nb = NodalNeighbourhoods(skin=skin)
    for _ in range(60):
        before = nb.builds - nb.partial_builds, listed(nb, m, n) if nb.builds else None
        rows_before = nb.rows_rebuilt
        rebuilt = nb.update(x_nodes, x_points, radius)
        exact = exact_neighbours(x_nodes, x_points, radius)
        have = listed(nb, m, n)
        assert not np.any(exact & ~have), "a node within the support radius is missing"
        # what the next checks rely on: every row holds the nodes within its reference radius
        # of the reference positions, a radius no smaller than its support
        assert not np.any(exact_neighbours(nb._x_nodes, nb._x_points, nb._radius) & ~have)
        assert np.all(nb._radius >= radius)
        full = exact_neighbours(x_nodes, x_points, radius * (1 + skin))
        if rebuilt and nb.builds - nb.partial_builds > before[0]:
            assert np.array_equal(have, full)  # a build lists exactly the nodes within support + skin
        elif rebuilt:  # a partial one: its rows so, and the other rows as they were
            changed = np.flatnonzero(np.any(have != before[1], axis=1))
            assert len(changed) <= nb.rows_rebuilt - rows_before
            assert np.array_equal(have[changed], full[changed])
        # random motion of nodes and points, and slowly growing supports
        x_nodes += rng.normal(scale=0.0015, size=x_nodes.shape)
        x_points += rng.normal(scale=0.0015, size=x_points.shape)
        drift = rng.normal(scale=0.05, size=3)  # a common translation must not matter
        x_nodes += drift
        x_points += drift
        radius *= 1.002
    if skin > 0:  # the skin saved rebuilds, despite the large common translation: fewer rows
        # searched than 30 full builds would search (a partial build searches its rows only)
        assert (nb.builds - nb.partial_builds) * m + nb.rows_rebuilt < 30 * m
        # and the exact checks search only the points past their bound's slack
        assert 0 < nb.rows_checked < (nb.checks + nb.partial_builds) * m


def test_exact_checks_search_only_the_points_a_moving_part_reaches(no_array_copies):
    """Nodes and points of one block still, of another shearing fast, far apart: the checks
    search the moving block's points (and those its bound cannot clear) only, the still block's
    rows keep what their bound proves, and no node within a support is ever missing."""
    x_nodes, x_points, left = two_blocks()
    x_nodes[~left, 0] += 2.0
    x_points[~left, 0] += 2.0
    m = len(x_points)
    radius = np.full(m, 0.15)
    nb = NodalNeighbourhoods(skin=0.2)
    nb.update(x_nodes, x_points, radius)
    rng = np.random.default_rng(5)
    node_left = np.arange(len(x_nodes)) < len(x_nodes) // 2
    for _ in range(30):
        x_nodes[~node_left] += rng.normal(scale=0.004, size=(np.sum(~node_left), 3))
        x_points[~left] += rng.normal(scale=0.004, size=(np.sum(~left), 3))
        with no_array_copies():
            nb.update(x_nodes, x_points, radius)
        have = listed(nb, m, len(x_nodes))
        assert not np.any(exact_neighbours(x_nodes, x_points, radius) & ~have)
        assert not np.any(exact_neighbours(nb._x_nodes, nb._x_points, nb._radius) & ~have)
    searched = nb.checks + nb.partial_builds
    assert searched > 0 and nb.builds - nb.partial_builds == 1
    assert nb.rows_checked <= searched * np.sum(~left)  # never a still point


def two_blocks(spacing=0.1, size=5):
    """Nodes and points of two touching cubic blocks of points, side by side along x."""
    grid = np.stack(np.meshgrid(*[np.arange(size) * spacing] * 3, indexing="ij"), -1).reshape(-1, 3)
    x_nodes = np.concatenate([grid, grid + [size * spacing, 0, 0]])
    x_points = x_nodes[:, :] + 0.5 * spacing
    left = x_nodes[:, 0] < size * spacing - 1e-12
    return x_nodes, x_points, left


def test_fragments_flying_apart_keep_their_lists_without_rebuilds():
    """Two blocks separating at high speed fail the global bound at every step, but no node
    enters a support: the exact check keeps the lists (one build in all), and only while the
    other block's nodes are still within reach of a point (the local bound) is it needed."""
    x_nodes, x_points, left = two_blocks()
    radius = np.full(len(x_points), 0.15)
    nb = NodalNeighbourhoods(skin=0.2)
    nb.update(x_nodes, x_points, radius)
    for _ in range(20):
        x_nodes[left, 0] -= 0.05
        x_points[left, 0] -= 0.05
        x_nodes[~left, 0] += 0.05
        x_points[~left, 0] += 0.05
        assert not nb.update(x_nodes, x_points, radius)
        exact = exact_neighbours(x_nodes, x_points, radius)
        assert not np.any(exact & ~listed(nb, len(x_points), len(x_nodes)))
    assert nb.builds == 1 and 0 < nb.checks <= 3, (nb.builds, nb.checks)


def displacement_bound_twin(x_targets, u_targets, x, u, reach):
    """numpy twin of fortran/neighbours.f90 displacement_bound, after the cell size and grid of
    pyotm.neighbours.local_displacement_bound: per-cell displacement boxes (reduceat over the
    targets sorted by cell), merged over the 3 x 3 x 3 cells by shifts of the padded grid."""
    low = x_targets.min(axis=0)
    extent = x_targets.max(axis=0) - low
    cell = float(reach)
    while np.prod(np.floor(extent / cell) + 3) > max(2 * len(x_targets), 4096):
        cell *= 2.0
    dims = (np.floor(extent / cell) + 3).astype(np.int64)
    ijk = np.floor((x_targets - low) / cell).astype(np.int64) + 1
    key = ijk[:, 0] + dims[0] * (ijk[:, 1] + dims[1] * ijk[:, 2])
    order = np.argsort(key, kind="stable")
    key = key[order]
    first = np.flatnonzero(np.concatenate(([True], key[1:] != key[:-1])))
    lo = np.full((int(np.prod(dims)), 3), np.inf)
    hi = np.full((int(np.prod(dims)), 3), -np.inf)
    lo[key[first]] = np.minimum.reduceat(u_targets[order], first, axis=0)
    hi[key[first]] = np.maximum.reduceat(u_targets[order], first, axis=0)
    shape = (dims[2], dims[1], dims[0], 3)
    lo, hi = lo.reshape(shape), hi.reshape(shape)
    for axis in range(3):  # the padding cells are empty, so the wrap-around brings nothing
        lo = np.minimum(lo, np.minimum(np.roll(lo, 1, axis), np.roll(lo, -1, axis)))
        hi = np.maximum(hi, np.maximum(np.roll(hi, 1, axis), np.roll(hi, -1, axis)))
    lo, hi = lo.reshape(-1, 3), hi.reshape(-1, 3)
    pijk = np.clip(np.floor((x - low) / cell).astype(np.int64) + 1, 0, dims - 1)
    pk = pijk[:, 0] + dims[0] * (pijk[:, 1] + dims[1] * pijk[:, 2])
    far = np.maximum(np.abs(u - lo[pk]), np.abs(hi[pk] - u))
    far[~np.isfinite(far)] = 0.0
    return np.sqrt(np.sum(far**2, axis=1))


def moving_targets(seed):
    """300 targets (clustered or spread with the seed) and 200 points, some outside the
    targets' box, with displacements; the reach of the bounds."""
    rng = np.random.default_rng(seed)
    n, m = 300, 200
    x_targets = rng.random((n, 3)) * [1.0, 1.0, 0.2 + seed]
    x = rng.random((m, 3)) * 1.4 - 0.2
    u_targets = rng.normal(scale=0.05, size=(n, 3)) + x_targets @ rng.normal(size=(3, 3)) * 0.1
    u = rng.normal(scale=0.05, size=(m, 3))
    return rng, x_targets, u_targets, x, u, 0.12


@pytest.mark.parametrize("seed", range(4))
def test_local_displacement_bound_bounds_every_target_within_reach(seed, no_array_copies):
    """b_p >= |u_t - u_p| for every target t within reach of p (brute force over all pairs),
    for clustered and spread targets, points outside the targets' box included; a common
    translation gives b = 0."""
    rng, x_targets, u_targets, x, u, reach = moving_targets(seed)
    n, m = len(x_targets), len(x)
    with no_array_copies():
        bound = local_displacement_bound(x_targets, u_targets, x, u, reach)
    near = cdist(x, x_targets) <= reach
    gap = np.linalg.norm(u[:, None, :] - u_targets[None, :, :], axis=2)
    tight = np.where(near, gap, 0.0).max(axis=1)
    assert np.all(bound >= tight * (1 - 1e-14))  # equal, to round-off, for a lone target
    np.testing.assert_allclose(bound, displacement_bound_twin(x_targets, u_targets, x, u, reach),
                               rtol=1e-14, atol=0)
    assert np.any(near) and np.median(bound[near.any(axis=1)]) < 5 * np.median(tight[near.any(axis=1)])
    shift = np.array([0.3, -0.2, 0.1])
    np.testing.assert_array_equal(local_displacement_bound(x_targets, np.tile(shift, (n, 1)), x,
                                                           np.tile(shift, (m, 1)), reach), 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_displacement_exceeds_counts_the_points_past_their_slack(seed, no_array_copies):
    """displacement_exceeds against numpy: the points (of a mask) where the smaller of the
    global bound (max |u_t - u_mean| + |u_p - u_mean|, over the targets of a mask) and the
    twin of the local one exceeds the slack; and it is 0 for a common translation."""
    rng, x_targets, u_targets, x, u, reach = moving_targets(seed)
    n, m = len(x_targets), len(x)
    targets, points = rng.random(n) < 0.8, rng.random(m) < 0.7
    slack = rng.uniform(0.0, 0.3, m)
    xt0, x0 = x_targets - u_targets, x - u  # the references
    ut, up = x_targets - xt0, x - x0  # the displacements as the kernel takes them
    mean = ut[targets].mean(axis=0)
    glob = np.linalg.norm(ut[targets] - mean, axis=1).max() + np.linalg.norm(up - mean, axis=1)
    local = displacement_bound_twin(x_targets[targets], ut[targets], x, up, reach)
    expected = int(np.sum(points & (np.minimum(glob, local) > slack)))
    assert 0 < expected < points.sum()
    with no_array_copies():
        got = displacement_exceeds(x_targets, xt0, x, x0, reach, slack, targets, points)
    assert got == expected
    bounds = np.full(m, -1.0)  # each point's bound: the smaller of the two
    with no_array_copies():
        assert displacement_exceeds(x_targets, xt0, x, x0, reach, slack, targets, points,
                                    bounds=bounds) == expected
    np.testing.assert_allclose(bounds[points], np.minimum(glob, local)[points], rtol=1e-13,
                               atol=0)
    assert np.all(bounds[~points] == -1.0)
    with pytest.raises(ValueError, match="bounds"):
        displacement_exceeds(x_targets, xt0, x, x0, reach, slack, bounds=np.zeros(m - 1))
    for threads in (1, 3):  # the same count whatever the number of threads
        with using_threads(threads):
            assert displacement_exceeds(x_targets, xt0, x, x0, reach, slack, targets,
                                        points) == expected
    assert displacement_exceeds(x_targets, xt0, x, x0, reach, 0.2, targets, points) == int(
        np.sum(points & (np.minimum(glob, local) > 0.2)))
    shift = np.array([0.3, -0.2, 0.1])
    # (the displacements, taken from positions, equal the shift to round-off)
    assert displacement_exceeds(x_targets, x_targets - shift, x, x - shift, reach, 1e-12) == 0
    assert displacement_exceeds(x_targets, xt0, x, x0, reach, slack, np.zeros(n, bool)) == 0
    # boxes kept between calls (BoxWork): a large grid, then a smaller one in the same arrays
    work = BoxWork()
    for r in (0.5 * reach, 2.0 * reach, reach):
        fresh = displacement_exceeds(x_targets, xt0, x, x0, r, slack, targets, points)
        with no_array_copies():
            assert displacement_exceeds(x_targets, xt0, x, x0, r, slack, targets, points,
                                        work=work) == fresh
    assert len(work.lo) > 0


def test_a_node_entering_a_support_forces_a_rebuild():
    """Blocks approaching each other: as soon as a node of one comes within the exact-check radius
    of a point of the other, the lists are rebuilt, and no node is ever missing."""
    x_nodes, x_points, left = two_blocks()
    x_nodes[~left, 0] += 1.0
    x_points[~left, 0] += 1.0
    radius = np.full(len(x_points), 0.15)
    nb = NodalNeighbourhoods(skin=0.2)
    nb.update(x_nodes, x_points, radius)
    for _ in range(40):
        x_nodes[~left, 0] -= 0.03
        x_points[~left, 0] -= 0.03
        nb.update(x_nodes, x_points, radius)
        exact = exact_neighbours(x_nodes, x_points, radius)
        assert not np.any(exact & ~listed(nb, len(x_points), len(x_nodes)))
    assert nb.builds > 1 and nb.checks > 0


def test_a_node_entering_one_support_rebuilds_the_rows_that_lack_it_alone(no_array_copies):
    """A node that jumps into the supports of a few points: the exact check finds their rows
    incomplete, and only those are built again (the rows of a full build there), spliced into
    the others, which stay as they were; the bound then holds from the new positions."""
    x_nodes, x_points, left = two_blocks()
    radius = np.full(len(x_points), 0.15)
    nb = NodalNeighbourhoods(skin=0.2)
    nb.update(x_nodes, x_points, radius)
    m, n = len(x_points), len(x_nodes)
    before = listed(nb, m, n)
    x_nodes[0] = x_points[60] + [0.01, 0.0, 0.0]  # far from where it was
    with no_array_copies():
        assert nb.update(x_nodes, x_points, radius)
    have = listed(nb, m, n)
    full = exact_neighbours(x_nodes, x_points, radius * 1.2)
    lacked = np.flatnonzero(exact_neighbours(x_nodes, x_points, radius * 1.1)[:, 0] & ~before[:, 0])
    assert nb.builds == 2 and nb.partial_builds == 1 and nb.rows_rebuilt == len(lacked) > 0
    assert np.array_equal(have[lacked], full[lacked])
    others = np.setdiff1d(np.arange(m), lacked)
    assert np.array_equal(have[others], before[others])
    assert np.all(np.diff(nb.indices[nb.indptr[lacked[0]]:nb.indptr[lacked[0] + 1]]) > 0)
    assert not np.any(exact_neighbours(x_nodes, x_points, radius) & ~have)
    assert not nb.update(x_nodes, x_points, radius)  # nothing has moved since
    assert nb.builds == 2


def test_lists_incomplete_at_most_points_are_all_built_again():
    rng = np.random.default_rng(8)
    x_nodes, x_points = rng.random((400, 3)), rng.random((300, 3))
    radius = np.full(300, 0.15)
    nb = NodalNeighbourhoods(skin=0.2)
    nb.update(x_nodes, x_points, radius)
    x_nodes = rng.random((400, 3))  # every node somewhere else
    assert nb.update(x_nodes, x_points, radius)
    assert nb.builds == 2 and nb.partial_builds == 0
    assert np.array_equal(listed(nb, 300, 400), exact_neighbours(x_nodes, x_points, radius * 1.2))


def test_splice_kernel_matches_numpy_and_copies_nothing(no_array_copies):
    rng = np.random.default_rng(9)
    m = 50
    counts = rng.integers(0, 6, m)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.intc)
    indices = rng.integers(0, 1000, indptr[-1]).astype(np.intc)
    rows = np.sort(rng.choice(m, 12, replace=False)).astype(np.intc)
    new_counts = rng.integers(0, 9, len(rows))
    new_ptr = np.concatenate([[0], np.cumsum(new_counts)]).astype(np.intc)
    new_indices = rng.integers(0, 1000, new_ptr[-1]).astype(np.intc)
    expected = [indices[indptr[p]:indptr[p + 1]] for p in range(m)]
    for j, p in enumerate(rows):
        expected[p] = new_indices[new_ptr[j]:new_ptr[j + 1]]
    nout = sum(len(row) for row in expected)
    out_ptr, out_indices = np.empty(m + 1, dtype=np.intc), np.empty(nout, dtype=np.intc)
    with no_array_copies():
        _kernels.splice_rows(indptr, indices, rows, new_ptr, new_indices, out_ptr, out_indices)
    assert np.array_equal(out_ptr, np.concatenate([[0], np.cumsum([len(r) for r in expected])]))
    assert np.array_equal(out_indices, np.concatenate(expected))


def test_skipped_points_are_not_checked_until_needed_again():
    """A skipped point's list may go stale; needing it again rebuilds the lists."""
    x_nodes, x_points, left = two_blocks()
    radius = np.full(len(x_points), 0.15)
    nb = NodalNeighbourhoods(skin=0.2)
    nb.update(x_nodes, x_points, radius)
    skip = np.zeros(len(x_points), dtype=bool)
    skip[0] = True
    x_points[0] += 0.3  # far outside its list's reach, and other nodes unchanged
    x_nodes[~left, 0] += 0.3  # one block moves: the global bound fails, the local one holds
    x_points[~left, 0] += 0.3  # (each needed point's nodes moved with it), so no check runs
    assert not nb.update(x_nodes, x_points, radius, skip=skip)
    assert nb.checks == 0
    assert nb.update(x_nodes, x_points, radius)  # point 0 is needed again
    assert not np.any(exact_neighbours(x_nodes, x_points, radius) & ~listed(nb, len(x_points),
                                                                             len(x_nodes)))


@pytest.mark.parametrize("cell_factor", [0.3, 1.0, 3.7])
def test_missing_node_kernel_matches_numpy_and_copies_nothing(no_array_copies, cell_factor):
    """count_missing = nodes within radius(p) minus the listed ones there, for stale lists
    (nodes and points moved after the build), cells smaller or larger than the radii; 0 for
    the points not visited."""
    rng = np.random.default_rng(5)
    x_nodes, x_points = rng.random((300, 3)), rng.random((200, 3))
    nb = NodalNeighbourhoods(skin=0.5)
    nb.update(x_nodes, x_points, np.full(200, 0.15))
    x_nodes += rng.normal(scale=0.05, size=x_nodes.shape)
    x_points += rng.normal(scale=0.05, size=x_points.shape)
    x_nodes[:10] += 3.0  # a few nodes far away: many empty cells between
    radius = rng.uniform(0.05, 0.3, 200)
    skip = (rng.random(200) < 0.2).astype(np.intc)
    cells = CellList(x_nodes, cell_factor * np.median(radius))
    missing = np.empty(200, dtype=np.intc)
    with no_array_copies():
        _kernels.count_missing(x_points.T, cells.xs.T, cells.order, x_nodes.T, radius, nb.indptr,
                               nb.indices, np.flatnonzero(skip == 0).astype(np.intc),
                               np.zeros(300, dtype=np.intc), 0,
                               *cells.arguments(), missing)
    within = exact_neighbours(x_nodes, x_points, radius)
    expected = np.sum(within & ~listed(nb, 200, 300), axis=1)
    expected[skip != 0] = 0
    assert np.array_equal(missing, expected)
    assert np.any(expected > 0) and np.any(expected[skip == 0] == 0)  # both outcomes occur


def test_transposed_lists_are_consistent():
    rng = np.random.default_rng(2)
    nb = NodalNeighbourhoods(skin=0.2)
    nb.update(rng.random((50, 3)), rng.random((80, 3)), np.full(80, 0.3))
    rows = np.repeat(np.arange(80), np.diff(nb.indptr))
    for a in range(50):
        entries = nb.entry[nb.node_ptr[a]:nb.node_ptr[a + 1]]
        assert np.all(nb.indices[entries] == a)
        assert np.array_equal(nb.entry_row[nb.node_ptr[a]:nb.node_ptr[a + 1]], rows[entries])
        assert np.all(np.diff(rows[entries]) > 0)
    assert nb.node_ptr[-1] == len(nb.indices)


def test_negative_skin_is_rejected():
    with pytest.raises(ValueError, match="skin"):
        NodalNeighbourhoods(skin=-0.1)


@pytest.mark.parametrize("reach", [0.01, 0.15])
def test_displacement_exceeds_on_many_targets_and_points(reach, no_array_copies):
    """Many targets (several of the kernel's chunks) and points, with the grid finer than the
    points (each point reads 27 boxes) and coarser (each cell's box is widened to its 27 cells'
    first, and a point reads one): the count equals the twin's at 1, 2 and 3 threads, with
    slacks within 2 % of each point's local bound, so that a wrong box changes it."""
    rng = np.random.default_rng(7)
    n, m = 9000, 3000
    x_targets = rng.random((n, 3)) * [1.0, 1.0, 0.1]
    x = rng.random((m, 3)) * [1.1, 1.1, 0.15] - 0.05
    u_targets = rng.normal(scale=0.02, size=(n, 3)) + x_targets @ rng.normal(size=(3, 3)) * 0.1
    xt0 = x_targets - u_targets
    x0 = x - rng.normal(scale=0.02, size=(m, 3))
    targets = rng.random(n) < 0.9
    points = np.arange(m) % 3 == 0  # <= 1,000 points past the global bound: the grids have
    ut, up = x_targets - xt0, x - x0  # 3,645 cells at reach 0.01 (27 boxes), 243 at 0.15 (one)
    local = displacement_bound_twin(x_targets[targets], ut[targets], x, up, reach)
    slack = local * rng.uniform(0.98, 1.02, m)
    mean = ut[targets].mean(axis=0)
    glob = np.linalg.norm(ut[targets] - mean, axis=1).max() + np.linalg.norm(up - mean, axis=1)
    expected = int(np.sum(points & (np.minimum(glob, local) > slack)))
    assert np.mean(glob > 1.05 * local) > 0.5 and 0.1 * m < expected < 0.25 * m
    for threads in (1, 2, 3):
        with using_threads(threads), no_array_copies():
            assert displacement_exceeds(x_targets, xt0, x, x0, reach, slack, targets, points,
                                        work=BoxWork()) == expected

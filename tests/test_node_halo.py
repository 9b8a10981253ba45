"""The exchanges of ghost nodes (pyotm.node_halo), on thread ranks against brute force."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pyotm.decomposition import Bisection
from pyotm.node_halo import NodeHalo
from thread_ranks import on_threads


class _Ranks:
    """One rank without MPI, as pyotm.distributed.Ranks() is."""

    size, rank = 1, 0

    def allgather(self, value):
        return [value]

    def alltoall(self, values):
        return list(values)


def _problem(seed, size, n_nodes=300, n_points=240, owner="bisection"):
    rng = np.random.default_rng(seed)
    x_nodes = rng.random((n_nodes, 3))
    x_points = rng.random((n_points, 3))
    live = rng.random(n_points) < 0.8
    live[rng.integers(n_points)] = True
    if owner == "bisection":
        cut = Bisection(x_points, size, weights=np.maximum(live, 1e-3))
        point_rank, node_rank = cut.part, cut.parts_of(x_nodes)
    else:  # any map: the halo must not rely on the nodes lying among their owner's points
        point_rank = rng.integers(size, size=n_points).astype(np.intc)
        node_rank = rng.integers(size, size=n_nodes).astype(np.intc)
    return x_nodes, x_points, live, point_rank, node_rank


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(2, 4),
       reach=st.floats(0.0, 0.4), owner=st.sampled_from(["bisection", "random"]))
def test_forward_brings_every_node_within_reach_of_the_box_of_the_live_points(seed, size,
                                                                               reach, owner):
    x_nodes, x_points, live, point_rank, node_rank = _problem(seed, size, owner=owner)
    velocity = np.random.default_rng(seed + 1).random((len(x_nodes), 3))

    def forward(ranks):
        mine = point_rank == ranks.rank
        x_here, v_here = np.full_like(x_nodes, np.nan), np.full_like(velocity, np.nan)
        owned = node_rank == ranks.rank
        x_here[owned], v_here[owned] = x_nodes[owned], velocity[owned]
        halo = NodeHalo(ranks, node_rank, reach)
        current = halo.forward(x_points[mine], live[mine], x_here, v_here)
        return current, halo.ghosts, x_here, v_here

    for rank, (current, ghosts, x_here, v_here) in enumerate(on_threads(size, forward)):
        mine = live & (point_rank == rank)
        expected = np.zeros(len(x_nodes), dtype=bool)
        if mine.any():
            low, high = x_points[mine].min(axis=0) - reach, x_points[mine].max(axis=0) + reach
            expected = np.all((x_nodes >= low) & (x_nodes <= high), axis=1)
        expected &= node_rank != rank
        assert np.array_equal(ghosts, np.flatnonzero(expected))
        assert np.array_equal(current, expected | (node_rank == rank))
        # the values are the owners', bitwise; nothing else was written
        assert np.array_equal(x_here[current], x_nodes[current])
        assert np.array_equal(v_here[current], velocity[current])
        assert np.isnan(x_here[~current]).all() and np.isnan(v_here[~current]).all()
        # the exactness the nodal lists need: every node within reach of a live point
        if mine.any():
            distance = np.linalg.norm(x_nodes[:, None] - x_points[mine][None], axis=2).min(axis=1)
            assert current[distance <= reach].all()


def _in_box(x, points, reach):
    if not len(points):
        return np.zeros(len(x), dtype=bool)
    low, high = points.min(axis=0) - reach, points.max(axis=0) + reach
    return np.all((x >= low) & (x <= high), axis=1)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(2, 4), reach=st.floats(0.02, 0.3),
       extra=st.booleans())
def test_a_node_held_stale_lies_beyond_reach_where_it_is_and_where_it_is_held(seed, size,
                                                                             reach, extra):
    """Over steps of random motion (the points drift, each node jumps by up to 0.3): on every
    rank every node whose true position, or the position the rank holds, lies within reach of
    the box of its live points is current, bitwise; every other node is held where it was
    last sent (or whole) and moved since only on its owner; and ``extra`` nodes come too."""
    x_nodes, x_points, live, point_rank, node_rank = _problem(seed, size)
    rng = np.random.default_rng(seed + 7)
    steps = 6
    node_paths = [x_nodes]
    for _ in range(steps):
        jump = rng.random(len(x_nodes)) < 0.2
        node_paths.append(node_paths[-1] + jump[:, None] * rng.uniform(-0.3, 0.3, x_nodes.shape))
    point_paths = [x_points + k * 0.02 * np.sin(np.arange(3) + k) for k in range(steps + 1)]
    wanted = {r: np.flatnonzero(node_rank == (r + 1) % size)[:3] for r in range(size)}

    def run(ranks):
        mine = point_rank == ranks.rank
        here = node_paths[0].copy()
        halo = NodeHalo(ranks, node_rank)
        halo.reset(here)
        history = []
        for k in range(1, steps + 1):
            owned = node_rank == ranks.rank
            here[owned] = node_paths[k][owned]  # the owner moves its nodes
            asked = None
            if extra:  # this rank's nodes that rank r asks for
                asked = {r: ids for r, ids in wanted.items()
                         if r != ranks.rank and (node_rank[ids] == ranks.rank).all()}
            current = halo.forward(point_paths[k - 1][mine], live[mine], here, reach=reach,
                                   extra=asked)
            history.append((current, here.copy()))
        return history

    results = on_threads(size, run)
    for rank, history in enumerate(results):
        box_points = [p[live & (point_rank == rank)] for p in point_paths]
        last_received = node_paths[0].copy()
        for k, (current, held) in enumerate(history, start=1):
            true = node_paths[k]
            near = _in_box(true, box_points[k - 1], reach) | _in_box(held, box_points[k - 1], reach)
            assert current[near].all()
            assert np.array_equal(held[current], true[current])
            last_received[current] = true[current]
            assert np.array_equal(held, last_received)  # the stale ones: as last sent
            if extra and size > 1:
                asked = wanted[rank]
                assert current[asked].all()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(2, 4))
def test_sums_to_owners_are_every_rank_s_partials_added_in_rank_order(seed, size):
    rng = np.random.default_rng(seed)
    n = 200
    node_rank = rng.integers(size, size=n).astype(np.intc)
    touched = rng.random((size, n)) < 0.3
    mass = np.where(touched, rng.random((size, n)), 0.0)
    force = np.where(touched[..., None], rng.standard_normal((size, n, 3)), 0.0)

    def reverse(ranks):
        m, f = mass[ranks.rank].copy(), force[ranks.rank].copy()
        NodeHalo(ranks, node_rank, 0.1).sum_to_owners(touched[ranks.rank], m, f)
        return m, f

    expected_mass, expected_force = np.zeros(n), np.zeros((n, 3))
    for r in range(size):  # rank order
        expected_mass += mass[r]
        expected_force += force[r]
    for rank, (m, f) in enumerate(on_threads(size, reverse)):
        owned = node_rank == rank
        assert np.array_equal(m[owned], expected_mass[owned])
        assert np.array_equal(f[owned], expected_force[owned])
        # a node touched by its owner alone keeps the owner's partial, bit for bit
        alone = owned & touched[rank] & (touched.sum(axis=0) == 1)
        assert np.array_equal(m[alone], mass[rank][alone])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.integers(2, 4))
def test_sums_at_touched_nodes_are_the_owners_sums_on_every_rank_that_touched_them(seed, size):
    rng = np.random.default_rng(seed)
    n = 150
    node_rank = rng.integers(size, size=n).astype(np.intc)
    touched = rng.random((size, n)) < 0.4
    partial = np.where(touched, rng.random((size, n)), 0.0)

    def both_ways(ranks):
        mine = partial[ranks.rank].copy()
        NodeHalo(ranks, node_rank).sum_at_touched(touched[ranks.rank], mine)
        return mine

    results = on_threads(size, both_ways)
    owners_sums = np.array([results[node_rank[a]][a] for a in range(n)])
    expected = np.zeros(n)
    for r in range(size):
        expected += partial[r]
    assert np.array_equal(owners_sums, expected)
    for rank, mine in enumerate(results):
        known = touched[rank] | (node_rank == rank)
        assert np.array_equal(mine[known], expected[known])  # the owner's bits


def test_gather_owned_makes_every_node_current_on_every_rank():
    rng = np.random.default_rng(5)
    node_rank = rng.integers(3, size=100).astype(np.intc)
    x = rng.random((100, 3))

    def gather(ranks):
        here = np.where((node_rank == ranks.rank)[:, None], x, np.nan)
        NodeHalo(ranks, node_rank, 0.0).gather_owned(here)
        return here

    for here in on_threads(3, gather):
        assert np.array_equal(here, x)


def test_on_one_rank_every_node_is_owned_and_nothing_moves():
    x_nodes, x_points, live, _, _ = _problem(2, 1)
    halo = NodeHalo(_Ranks(), np.zeros(len(x_nodes), dtype=np.intc), 0.2)
    before = x_nodes.copy()
    assert halo.forward(x_points, live, x_nodes).all() and not len(halo.ghosts)
    mass = np.random.default_rng(3).random(len(x_nodes))
    expected = mass.copy()
    halo.sum_to_owners(np.ones(len(x_nodes), dtype=bool), mass)
    assert np.array_equal(mass, expected) and np.array_equal(x_nodes, before)


def test_a_rank_without_live_points_gets_no_ghosts_and_still_sends_its_nodes():
    x_nodes, x_points, live, point_rank, node_rank = _problem(4, 2)
    live = live & (point_rank == 0)  # rank 1's points are all discarded

    def forward(ranks):
        mine = point_rank == ranks.rank
        halo = NodeHalo(ranks, node_rank, 0.1)
        return halo.forward(x_points[mine], live[mine], x_nodes.copy()), halo.ghosts

    (current0, ghosts0), (current1, ghosts1) = on_threads(2, forward)
    assert not len(ghosts1) and np.array_equal(current1, node_rank == 1)
    assert len(ghosts0) and (node_rank[ghosts0] == 1).all()


@pytest.mark.parametrize("owner, reach, message", [
    (np.array([0, 2]), 0.1, "owner must give each node a rank in"),
    (np.array([0, 1]), -1.0, "reach = -1.0 must be"),
    (np.array([0, 1]), float("nan"), "reach = nan must be"),
])
def test_bad_arguments_are_named(owner, reach, message):
    class Two(_Ranks):
        size = 2

    with pytest.raises(ValueError, match=message):
        NodeHalo(Two(), owner, reach)


def test_a_forward_of_the_extra_nodes_alone_sends_them_and_nothing_else():
    """``forward(None, None, ...)``: no boxes, only each rank's ``extra`` nodes to the ranks
    that asked (the vertices of loaded facets), with the owners' values."""
    rng = np.random.default_rng(9)
    n, size = 60, 3
    node_rank = rng.integers(size, size=n).astype(np.intc)
    x = rng.random((n, 3))
    asked = {r: np.flatnonzero(node_rank == (r + 1) % size)[:4] for r in range(size)}

    def send(ranks):
        here = np.where((node_rank == ranks.rank)[:, None], x, np.nan)
        halo = NodeHalo(ranks, node_rank)
        halo.reset(here)
        extra = {r: ids for r, ids in asked.items() if (r + 1) % size == ranks.rank}
        current = halo.forward(None, None, here, extra=extra)
        return current, here

    for rank, (current, here) in enumerate(on_threads(size, send)):
        expected = (node_rank == rank)
        expected[asked[rank]] = True
        assert np.array_equal(current, expected)
        assert np.array_equal(here[current], x[current]) and np.isnan(here[~current]).all()

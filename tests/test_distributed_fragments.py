"""Fragments labelled across ranks (pyotm/distributed_fragments.py), on ranks that are threads
of this process: the partition of the intact points into fragments is that of one process's
overlap graph whatever the split of the points between the ranks, and each fragment's label is
its least global id on every rank; the table the ranks make from those labels
(``find_fragments(..., ranks=...)``) is one process's."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from test_fragments import H, mixed_cloud
from thread_ranks import on_threads

from pyotm.distributed_fragments import fragment_components
from pyotm.fragments import find_fragments


def _labels_on_ranks(owner, x, vol, failed) -> np.ndarray:
    """The labels that ``max(owner) + 1`` thread ranks give the points, each rank holding the
    points ``owner`` gives it (global ids: the indices)."""
    size = int(owner.max()) + 1

    def label(ranks):
        mine = np.flatnonzero(owner == ranks.rank)
        return mine, fragment_components(ranks, x[mine], vol[mine], failed[mine], mine)

    labels = np.full(len(x), -2, dtype=np.int64)
    for result in on_threads(size, label):
        if isinstance(result, BaseException):
            raise result
        mine, own = result
        labels[mine] = own
    return labels


def _assert_the_fragments_of_one_process(labels, x, vol, failed):
    """``labels`` split the intact points as one process's fragments do, -1 at failed points,
    and each fragment's label is the least index among its points."""
    serial = find_fragments(x, vol, failed).labels
    assert np.array_equal(labels < 0, failed) and np.all(labels[failed] == -1)
    intact = ~failed
    pairs = np.unique(np.stack([serial[intact], labels[intact]], axis=1), axis=0)
    assert len(pairs) == len(np.unique(pairs[:, 0])) == len(np.unique(pairs[:, 1]))
    for fragment in np.unique(serial[intact]):
        members = np.flatnonzero(serial == fragment)
        assert np.all(labels[members] == members.min())


def test_a_chain_through_every_rank_is_one_fragment():
    """Points on a line, each overlapping the next only, dealt to 3 ranks in turn: every link
    crosses ranks, and the chain is one fragment, labelled 0."""
    n = 30
    x = np.column_stack([np.arange(n) * H, np.zeros(n), np.zeros(n)])
    vol = np.full(n, H**3)  # radius 0.62 H: neighbours overlap, the next but one do not
    labels = _labels_on_ranks(np.arange(n) % 3, x, vol, np.zeros(n, bool))
    assert np.all(labels == 0)
    # a failed point in the middle cuts it in two, whose labels are their least ids
    failed = np.zeros(n, bool)
    failed[11] = True
    labels = _labels_on_ranks(np.arange(n) % 3, x, vol, failed)
    assert np.all(labels[:11] == 0) and labels[11] == -1 and np.all(labels[12:] == 12)


@pytest.mark.parametrize("size", [2, 3, 4])
@pytest.mark.parametrize("split", ["planes", "dealt"])
def test_the_fragments_do_not_depend_on_the_split(size, split):
    """A cloud of disks, a line and scattered points (tests/test_fragments.py), some failed,
    split by planes across x (the ranks' boxes touch) or dealt at random (they overlap)."""
    x = mixed_cloud()
    vol = np.full(len(x), H**3)
    failed = np.zeros(len(x), bool)
    failed[::17] = True
    if split == "planes":
        owner = np.searchsorted(np.quantile(x[:, 0], np.arange(1, size) / size), x[:, 0])
    else:
        owner = np.random.default_rng(size).integers(0, size, len(x))
        owner[:size] = np.arange(size)  # every rank holds a point
    labels = _labels_on_ranks(owner, x, vol, failed)
    _assert_the_fragments_of_one_process(labels, x, vol, failed)
    assert len(np.unique(labels[~failed])) > 3


def test_a_rank_without_intact_points_takes_part():
    x = mixed_cloud()
    vol = np.full(len(x), H**3)
    owner = (x[:, 0] > np.median(x[:, 0])).astype(int)
    failed = owner == 1
    labels = _labels_on_ranks(owner, x, vol, failed)
    _assert_the_fragments_of_one_process(labels, x, vol, failed)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 60), size=st.integers(1, 4),
       spread=st.floats(2.0, 12.0))
def test_random_clouds_on_random_splits(seed, n, size, spread):
    """Random points in a box of ``spread`` spacings (dense to sparse), random volumes (radii
    0.3-1 H), a random fifth failed, dealt at random to up to 4 ranks."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, spread * H, (n, 3))
    vol = 4.0 / 3.0 * np.pi * (rng.uniform(0.3, 1.0, n) * H) ** 3
    failed = rng.random(n) < 0.2
    owner = rng.integers(0, size, n)
    owner[:min(size, n)] = np.arange(min(size, n))
    labels = _labels_on_ranks(owner, x, vol, failed)
    _assert_the_fragments_of_one_process(labels, x, vol, failed)


def test_given_components_give_the_table_of_the_overlap_graph():
    """find_fragments from labels found elsewhere (any integers, one per fragment): the table,
    labels and statistics of the overlap graph's own components."""
    x = mixed_cloud()
    vol = np.full(len(x), H**3)
    failed = np.zeros(len(x), bool)
    failed[::17] = True
    own = find_fragments(x, vol, failed)
    relabelled = np.where(failed, -1, 1000 - 7 * own.labels)
    given_components = find_fragments(x, vol, failed, components=relabelled)
    assert given_components.table() == own.table()
    assert np.array_equal(given_components.labels, own.labels)
    with pytest.raises(ValueError, match="components"):
        find_fragments(x, vol, failed, components=relabelled[:-1])


def _tables_on_ranks(owner, x, vol, failed):
    """Every rank's Fragments made by the ranks from their own points and labels, and the
    points each rank holds."""
    size = int(owner.max()) + 1

    def table(ranks):
        mine = np.flatnonzero(owner == ranks.rank)
        own = fragment_components(ranks, x[mine], vol[mine], failed[mine], mine)
        return mine, find_fragments(x[mine], vol[mine], failed[mine], components=own,
                                    ranks=ranks)

    results = on_threads(size, table)
    for result in results:
        if isinstance(result, BaseException):
            raise result
    return results


FIELDS = ("n_points", "volume", "thickness", "disk_radius", "centroid", "normal")
#: what one process's table gives to round-off (the normal's sign is arbitrary, and so is its
#: direction across a line of points)
TABLE_FIELDS = FIELDS[:-1]


@pytest.mark.parametrize("size", [2, 3, 4])
@pytest.mark.parametrize("split", ["planes", "dealt"])
def test_the_ranks_make_the_table_of_one_process(size, split):
    """The mixed cloud (disks, some curved-plate fits, a line, scattered points), volumes
    varied by +-20 % so that no two fragments tie, a seventeenth failed: every rank holds the
    same table, bitwise, and it is one process's to 1e-12 (the fragments that cross ranks add
    their partial sums in another order), in the same order; each rank's labels are one
    process's labels of its points."""
    x = mixed_cloud()
    rng = np.random.default_rng(size)
    vol = H**3 * rng.uniform(0.8, 1.2, len(x))
    failed = np.zeros(len(x), bool)
    failed[::17] = True
    if split == "planes":
        owner = np.searchsorted(np.quantile(x[:, 0], np.arange(1, size) / size), x[:, 0])
    else:
        owner = rng.integers(0, size, len(x))
        owner[:size] = np.arange(size)
    serial = find_fragments(x, vol, failed)
    results = _tables_on_ranks(owner, x, vol, failed)
    crossing = 0
    for mine, fragments in results:
        assert np.array_equal(fragments.labels, serial.labels[mine])
        for name in FIELDS:
            assert np.array_equal(getattr(fragments, name), getattr(results[0][1], name)), name
        for name in TABLE_FIELDS:
            np.testing.assert_allclose(getattr(fragments, name), getattr(serial, name),
                                       rtol=1e-12, atol=1e-12 * H, err_msg=name)
    for fragment in range(len(serial)):
        crossing += len(np.unique(owner[serial.labels == fragment])) > 1
    assert crossing >= 1 and np.count_nonzero(serial.n_points >= 10) >= 2


def test_a_fragment_on_one_rank_has_bitwise_one_process_values():
    """The fragments whose points one rank holds: their sums add zeros from the other ranks,
    so their rows are bitwise one process's (the dealt-out points make every multi-point
    fragment cross ranks, so the split here is by the points' x)."""
    x = mixed_cloud()
    vol = H**3 * np.random.default_rng(5).uniform(0.8, 1.2, len(x))
    failed = np.zeros(len(x), bool)
    owner = (x[:, 0] > 4e-3).astype(int)  # the disk at x = 5 mm and its scattered neighbours
    serial = find_fragments(x, vol, failed)
    (_, fragments), _ = _tables_on_ranks(owner, x, vol, failed)
    whole = [f for f in range(len(serial)) if len(np.unique(owner[serial.labels == f])) == 1]
    assert len(whole) >= len(serial) - 2
    for name in FIELDS:
        assert np.array_equal(getattr(fragments, name)[whole], getattr(serial, name)[whole]), name


def test_a_rank_without_intact_points_has_the_table_too():
    x = mixed_cloud()
    vol = H**3 * np.random.default_rng(2).uniform(0.8, 1.2, len(x))
    owner = (x[:, 0] > np.median(x[:, 0])).astype(int)
    failed = owner == 1
    serial = find_fragments(x, vol, failed)
    for mine, fragments in _tables_on_ranks(owner, x, vol, failed):
        assert np.array_equal(fragments.labels, serial.labels[mine])
        assert fragments.table() == serial.table()


def test_the_points_of_a_rank_need_their_components():
    x = mixed_cloud()
    with pytest.raises(ValueError, match="components"):
        find_fragments(x, np.full(len(x), H**3), np.zeros(len(x), bool), ranks=object())

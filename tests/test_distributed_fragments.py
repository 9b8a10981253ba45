"""Fragments labelled across ranks (pyotm/distributed_fragments.py), on ranks that are threads
of this process: the partition of the intact points into fragments is that of one process's
overlap graph whatever the split of the points between the ranks, and each fragment's label is
its least global id on every rank."""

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

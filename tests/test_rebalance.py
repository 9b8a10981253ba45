"""The re-balancing of a distributed run moves only the points that change rank
(pyotm.distributed.moved_points), on ranks that are threads of this process: each rank ends
with bitwise the points that a split of the whole body would give it."""

import numpy as np
import pytest
from thread_ranks import on_threads

from pyotm.distributed import Partition, _per_point_fields, moved_points, owned_points
from pyotm.state import MaterialPoints


def _body(m: int, seed: int = 0) -> MaterialPoints:
    """Points with every per-point array set to its own random values."""
    rng = np.random.default_rng(seed)
    mp = MaterialPoints.undeformed(rng.random((m, 3)), rng.random(m) * 1e-9, 7900.0, 2e-3)
    for name in _per_point_fields():
        values = getattr(mp, name)
        if values.dtype == np.bool_:
            values[...] = rng.random(values.shape) < 0.3
        elif np.issubdtype(values.dtype, np.floating):
            values[...] = rng.standard_normal(values.shape)
    mp.internal = {"plastic_strain": rng.random(m), "flag": rng.integers(0, 3, m)}
    return mp


@pytest.mark.parametrize("size", [2, 3, 4])
def test_moved_points_are_the_new_split_of_the_body_bit_for_bit(size):
    """The body split by its positions, then again after they have moved and a third of the
    points was discarded: each rank's points from its old ones and what the others sent are
    those of the whole body at its new ids; the points sent are those whose rank changed."""
    body = _body(90)
    rng = np.random.default_rng(size)
    before = body.x.copy()
    after = before + rng.standard_normal(before.shape) * 0.3
    live_after = rng.random(len(body)) > 0.3

    def rebalance(ranks):
        old = Partition(ranks, before, np.ones(len(body), bool))
        new = Partition(ranks, after, live_after)
        moved, sent = moved_points(owned_points(body, old.owned), old, new)
        expected = owned_points(body, new.owned)
        for name in _per_point_fields():
            assert np.array_equal(getattr(moved, name), getattr(expected, name)), name
            assert getattr(moved, name).dtype == getattr(expected, name).dtype, name
        assert moved.internal.keys() == expected.internal.keys()
        for name in expected.internal:
            assert np.array_equal(moved.internal[name], expected.internal[name]), name
        changed = np.setdiff1d(old.owned, new.owned)
        return sent, len(changed)

    results = on_threads(size, rebalance)
    for result in results:
        if isinstance(result, BaseException):
            raise result
    assert all(sent == changed for sent, changed in results)
    assert 0 < sum(sent for sent, _ in results) < len(body)


def test_a_split_that_does_not_change_moves_nothing():
    body = _body(40, seed=1)

    def rebalance(ranks):
        old = Partition(ranks, body.x, np.ones(len(body), bool))
        moved, sent = moved_points(owned_points(body, old.owned), old, old)
        assert np.array_equal(moved.x, body.x[old.owned])
        return sent

    assert on_threads(2, rebalance) == [0, 0]


def test_a_shared_initial_state_gives_each_rank_the_points_of_the_plain_body():
    """MaterialPoints.undeformed under shared_initial_state (the body every rank of a
    distributed run builds): the starting state is read-only views of one value, no memory a
    point; a rank's share taken from it (owned_points) is writable and bitwise the share of the
    plain body, every per-point array."""
    from pyotm.state import shared_initial_state

    rng = np.random.default_rng(3)
    x, volume = rng.random((500, 3)), rng.random(500) * 1e-9
    plain = MaterialPoints.undeformed(x, volume, 7900.0, 2e-3)
    with shared_initial_state():
        shared = MaterialPoints.undeformed(x, volume, 7900.0, 2e-3)
    for name in ("F", "stress", "energy_density", "stretch_min", "stretch_max", "lam0",
                 "lam_past"):
        values = getattr(shared, name)
        assert values.strides[0] == 0 and not values.flags.writeable, name
        assert np.array_equal(values, getattr(plain, name)), name
    assert MaterialPoints.undeformed(x, volume, 7900.0, 2e-3).F.flags.writeable  # outside it
    ids = np.sort(rng.choice(500, 170, replace=False))
    mine, expected = owned_points(shared, ids), owned_points(plain, ids)
    for name in _per_point_fields():
        got = getattr(mine, name)
        assert got.flags.writeable and got.flags.c_contiguous, name
        assert got.dtype == getattr(expected, name).dtype, name
        assert np.array_equal(got, getattr(expected, name)), name
    with pytest.raises(ValueError, match="read-only"):
        shared.F[0, 0, 0] = 2.0

"""The Verlet lists never miss a node within the support radius, and are not rebuilt needlessly."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from pyotm.neighbours import NodalNeighbourhoods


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
        nb.update(x_nodes, x_points, radius)
        exact = exact_neighbours(x_nodes, x_points, radius)
        have = listed(nb, m, n)
        assert not np.any(exact & ~have), "a node within the support radius is missing"
        assert not np.any(have & ~exact_neighbours(nb._x_nodes, nb._x_points, nb._radius * (1 + skin)))
        # random motion of nodes and points, and slowly growing supports
        x_nodes += rng.normal(scale=0.0015, size=x_nodes.shape)
        x_points += rng.normal(scale=0.0015, size=x_points.shape)
        drift = rng.normal(scale=0.05, size=3)  # a common translation must not matter
        x_nodes += drift
        x_points += drift
        radius *= 1.002
    if skin > 0:
        assert nb.builds < 30  # the skin saved rebuilds, despite the large common translation
    else:
        assert nb.builds == 60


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

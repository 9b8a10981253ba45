"""Fragment analysis (paper §4) on synthetic clusters with known answers."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import pyotm.fragments as fragments_module
from pyotm.fragments import find_fragments

H = 0.25e-3  # point spacing [m]; every point stands for a cube of side H


def disk(radius, layers, h=H):
    """Lattice points of a flat disk of ``layers`` layers (thickness layers*h) in the x-y plane."""
    k = int(np.ceil(radius / h))
    a = np.arange(-k, k + 1) * h
    x, y, z = np.meshgrid(a, a, (np.arange(layers) - (layers - 1) / 2) * h, indexing="ij")
    pts = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    return pts[pts[:, 0] ** 2 + pts[:, 1] ** 2 <= radius**2]


def spherical_plate(sphere_radius, radius, layers, h=H):
    """Piece of a spherical shell (mid-surface radius ``sphere_radius``), ``layers`` layers of
    spacing h along the radius, lateral spacing h on the mid-surface, centred on the +z axis."""
    mid = disk(radius, 1, h)[:, :2]
    n = np.column_stack([mid, np.full(len(mid), sphere_radius)])
    n /= np.linalg.norm(n, axis=1)[:, None]
    rho = sphere_radius + (np.arange(layers) - (layers - 1) / 2) * h
    return (rho[:, None, None] * n[None]).reshape(-1, 3) - [0.0, 0.0, sphere_radius]


def analyse(points, failed=None):
    failed = np.zeros(len(points), bool) if failed is None else failed
    return find_fragments(points, np.full(len(points), H**3), failed)


def test_tilted_disk_has_its_volume_thickness_and_radius():
    radius, layers = 10 * H, 4
    pts = disk(radius, layers)
    rot = Rotation.from_euler("xyz", [31, -47, 12], degrees=True)
    res = analyse(rot.apply(pts) + [1e-2, -2e-2, 3e-3])
    assert len(res) == 1 and res.n_points[0] == len(pts) and np.all(res.labels == 0)
    np.testing.assert_allclose(res.volume[0], len(pts) * H**3, rtol=1e-12)
    np.testing.assert_allclose(res.thickness[0], layers * H, rtol=1e-9)  # exact for layers
    np.testing.assert_allclose(res.disk_radius[0], np.sqrt(len(pts) * H**2 / (np.pi * layers)),
                               rtol=1e-9)
    assert abs(res.disk_radius[0] / radius - 1) < 0.02  # lattice count of the disk area
    assert abs(abs(res.normal[0] @ rot.apply([0, 0, 1])) - 1) < 1e-9


def test_curved_plate_thickness_is_not_its_sagitta(monkeypatch):
    """A piece of a spherical shell (sagitta ~ its thickness): 4 layers measure 4 h to ~1%.

    Measured across the tangent plane, the sagitta s = radius^2 / (2 sphere) adds s^2 to t^2
    (the variance of rho^2 / (2 sphere) over a uniform disk is s^2 / 12): sqrt(1 + 0.9^2) t."""
    sphere, radius, layers = 20e-3, 6e-3, 4  # sagitta 0.9 mm, thickness 1 mm
    pts = Rotation.from_euler("zyx", [10, 50, -20], degrees=True).apply(
        spherical_plate(sphere, radius, layers))
    res = analyse(pts)
    assert len(res) == 1
    assert abs(res.thickness[0] / (layers * H) - 1) < 0.01
    monkeypatch.setattr(fragments_module, "PLATE_ASPECT", np.inf)  # tangent plane only
    flat = analyse(pts)
    assert flat.thickness[0] / (layers * H) > 1.25


def test_chains_and_the_overlap_threshold():
    n = 12  # enough points for a curvature fit, which a line must not attempt
    r = np.cbrt(3 * H**3 / (4 * np.pi))  # sphere radius of a point
    for spacing, expected in [(2 * r * (1 - 1e-9), 1), (2 * r * (1 + 1e-9), n)]:
        pts = np.zeros((n, 3))
        pts[:, 0] = np.arange(n) * spacing
        res = analyse(pts)
        assert len(res) == expected, spacing
    res = analyse(pts * (1 - 1e-6))
    np.testing.assert_allclose(res.thickness[0], H, rtol=1e-12)  # a line has no spread across
    np.testing.assert_allclose(res.disk_radius[0], np.sqrt(n * H**2 / np.pi), rtol=1e-12)


def test_overlap_uses_each_pairs_own_radii():
    """Big point (8 H^3) and small point (H^3): radii 2 r and r; they touch at distance 3 r."""
    r = np.cbrt(3 * H**3 / (4 * np.pi))
    vol = np.array([8 * H**3, H**3, H**3])
    for d, expected in [(2.99 * r, 2), (3.01 * r, 3)]:
        pts = np.array([[0.0, 0, 0], [d, 0, 0], [0, 0, 100 * H]])
        res = find_fragments(pts, vol, np.zeros(3, bool))
        assert len(res) == expected
        assert res.labels[0] == 0  # the largest volume comes first


def test_isolated_points_are_single_fragments_left_out_of_statistics():
    pts = np.concatenate([disk(5 * H, 2), np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])])
    res = analyse(pts)
    assert len(res) == 4 and res.n_single == 3
    assert np.array_equal(res.single, [False, True, True, True])
    stats = res.statistics()
    assert stats["fragments"] == 1 and stats["single_point_fragments"] == 3
    assert stats["disk_radius_mean"] == res.disk_radius[0] and stats["disk_radius_std"] == 0.0
    np.testing.assert_allclose(res.thickness[1:], H, rtol=1e-12)


def test_statistics_over_a_minimum_size_and_volume_weighted():
    """Two disks of radii 5H and 10H and three single points: known mean, std, and
    volume-weighted mean; raising min_points drops the small disk."""
    pts = np.concatenate([disk(5 * H, 2), disk(10 * H, 2) + [1.0, 0, 0],
                          np.array([[0, 1.0, 0], [0, 0, 1.0], [0, 2.0, 0]])])
    res = analyse(pts)
    big, small = res.disk_radius[0], res.disk_radius[1]
    v_big, v_small = res.volume[0], res.volume[1]
    stats = res.statistics()
    assert stats["fragments"] == 2
    assert stats["disk_radius_mean"] == pytest.approx(0.5 * (big + small), rel=1e-14)
    assert stats["disk_radius_std"] == pytest.approx(0.5 * (big - small), rel=1e-12)
    assert stats["disk_radius_volume_weighted_mean"] == pytest.approx(
        (v_big * big + v_small * small) / (v_big + v_small), rel=1e-14)
    only_big = res.statistics(min_points=res.n_points[1] + 1)
    assert only_big["fragments"] == 1 and only_big["disk_radius_mean"] == big
    assert res.statistics(min_points=1)["fragments"] == 5
    with pytest.raises(ValueError, match="min_points"):
        res.statistics(min_points=0)


def test_failed_points_connect_nothing():
    pts = np.zeros((11, 3))
    pts[:, 0] = np.arange(11) * H
    failed = np.zeros(11, bool)
    assert len(analyse(pts, failed)) == 1
    failed[[3, 7]] = True
    res = analyse(pts, failed)
    assert len(res) == 3 and np.array_equal(res.n_points, [3, 3, 3])
    assert np.all(res.labels[failed] == -1) and np.all(res.labels[~failed] >= 0)
    assert len(set(res.labels[:3])) == 1 and res.labels[0] != res.labels[4]
    # A plate of 3 layers whose middle layer has failed: two single-layer fragments.
    plate = disk(6 * H, 3)
    failed = np.isclose(plate[:, 2], 0.0)
    res = analyse(plate, failed)
    assert len(res) == 2 and np.array_equal(res.n_points, [(~failed).sum() // 2] * 2)
    np.testing.assert_allclose(res.thickness, H, rtol=1e-9)


def mixed_cloud(seed=0):
    rng = np.random.default_rng(seed)
    parts = [disk(8 * H, 3), disk(5 * H, 2) + [0, 0, 5e-3], disk(3 * H, 1) + [5e-3, 0, 0],
             np.column_stack([np.arange(6) * H, np.zeros(6), np.zeros(6)]) + [0, 5e-3, 0],
             rng.uniform(2e-2, 3e-2, (20, 3))]
    return np.concatenate(parts)


def test_fragments_are_invariant_to_point_order():
    pts = mixed_cloud()
    failed = np.zeros(len(pts), bool)
    failed[::17] = True
    a = analyse(pts, failed)
    perm = np.random.default_rng(1).permutation(len(pts))
    b = analyse(pts[perm], failed[perm])
    assert len(a) == len(b) and a.n_single == b.n_single == 20
    for name in ("n_points", "volume", "thickness", "disk_radius", "centroid"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-18)
    # The same partition: labels map one-to-one (equal-volume singles may swap places).
    pairs = set(zip(a.labels[perm].tolist(), b.labels.tolist()))
    assert len(pairs) == len(a) + 1
    multi = ~a.single
    assert np.array_equal(b.labels[np.isin(a.labels[perm], np.flatnonzero(multi))],
                          a.labels[perm][np.isin(a.labels[perm], np.flatnonzero(multi))])
    assert np.all(np.diff(a.volume) <= 0)


def test_table_round_trips(tmp_path):
    res = analyse(mixed_cloud())
    path = tmp_path / "fragments.csv"
    text = res.table(path)
    assert path.read_text() == text
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (len(res), 8)
    np.testing.assert_array_equal(data[:, 0], np.arange(len(res)))
    np.testing.assert_array_equal(data[:, 1], res.n_points)
    np.testing.assert_allclose(data[:, 2], res.volume, rtol=1e-9)
    np.testing.assert_allclose(data[:, 4], res.disk_radius, rtol=1e-9)


def test_all_failed_and_bad_input():
    res = find_fragments(np.zeros((3, 3)), np.ones(3), np.ones(3, bool))
    assert len(res) == 0 and np.all(res.labels == -1)
    with pytest.raises(ValueError, match="positions"):
        find_fragments(np.zeros((3, 2)), np.ones(3), np.zeros(3, bool))
    with pytest.raises(ValueError, match="failed"):
        find_fragments(np.zeros((3, 3)), np.ones(3), np.zeros(3, int))
    with pytest.raises(ValueError, match="volumes > 0"):
        find_fragments(np.zeros((3, 3)), np.array([1.0, 0.0, 1.0]), np.zeros(3, bool))


def test_pairs_tested_in_chunks_give_the_same_fragments(monkeypatch):
    """``overlap_components`` tests the candidate pairs PAIR_CHUNK at a time (bounded memory):
    chunks of 7 pairs give the labels of one chunk."""
    pts = mixed_cloud()
    failed = np.zeros(len(pts), bool)
    whole = analyse(pts, failed)
    monkeypatch.setattr(fragments_module, "PAIR_CHUNK", 7)
    chunked = analyse(pts, failed)
    assert np.array_equal(whole.labels, chunked.labels) and len(whole) > 3
    np.testing.assert_array_equal(whole.disk_radius, chunked.disk_radius)

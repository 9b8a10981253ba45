"""Benchmark of pyotm.fragments.find_fragments (target: 1e6 points in under 10 s on 2 cores),
and of the eigenerosion energy-release rate on the same cloud.

A spherical-cap-like shell (mid-surface radius 200 mm, 12 layers of spacing h = 0.25 mm, lateral
spacing h) is cut into Voronoi fragments by failing the points within h of the cell boundaries;
1 % of the remaining points fail at random, leaving single-point fragments.

    python benchmarks/bench_fragments.py [--points 1000000] [--repeat 3]
"""

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from pyotm.erosion import Eigenerosion
from pyotm.fragments import find_fragments


def shell(n_points, layers=12, h=0.25e-3, sphere=0.2, seed=0):
    per_layer = n_points // layers
    side = int(np.ceil(np.sqrt(per_layer)))
    a = (np.arange(side) - (side - 1) / 2) * h
    u, v = (c.ravel()[:per_layer] for c in np.meshgrid(a, a, indexing="ij"))
    rng = np.random.default_rng(seed)
    seeds = rng.uniform(u.min(), u.max(), (max(per_layer // 400, 2), 2))
    dist, _ = cKDTree(seeds).query(np.column_stack([u, v]), k=2)
    cut = dist[:, 1] - dist[:, 0] < h
    direction = np.column_stack([u, v, np.full(per_layer, sphere)])
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    rho = sphere + (np.arange(layers) - (layers - 1) / 2) * h
    x = (rho[:, None, None] * direction[None]).reshape(-1, 3)
    failed = np.tile(cut, layers) | (rng.random(len(x)) < 0.01)
    return np.ascontiguousarray(x), np.full(len(x), h**3), failed, h


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    x, volume, failed, h = shell(args.points)
    print(f"{len(x)} material points, {failed.sum()} failed")
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = find_fragments(x, volume, failed)
        times.append(time.perf_counter() - t0)
    stats = res.statistics()
    print(f"find_fragments: best {min(times):.2f} s, all {[round(t, 2) for t in times]}")
    print(f"  {len(res)} fragments, {res.n_single} single-point; disk radius "
          f"{stats['disk_radius_mean'] * 1e3:.2f} +- {stats['disk_radius_std'] * 1e3:.2f} mm; "
          f"median thickness {np.median(res.thickness[~res.single]) * 1e3:.3f} mm (12 h = "
          f"{12 * h * 1e3:.3f} mm)")
    crit = Eigenerosion.from_spacing(28_000.0, h, 1.2)
    w = np.random.default_rng(1).uniform(0.0, 1e7, len(x))
    t0 = time.perf_counter()
    crit.neighbours.update(x)
    t1 = time.perf_counter()
    times = []
    for _ in range(args.repeat):
        t2 = time.perf_counter()
        crit.energy_release_rate(x, 8000.0 * volume, w, failed)
        times.append(time.perf_counter() - t2)
    print(f"eigenerosion: neighbour-list build {t1 - t0:.2f} s "
          f"({len(crit.neighbours.indices) / len(x):.1f} candidates a point), "
          f"energy_release_rate (list reused) best {min(times):.3f} s")


if __name__ == "__main__":
    main()

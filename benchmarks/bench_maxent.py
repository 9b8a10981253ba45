"""Benchmark of pyotm.maxent.shape_functions: ~1e5 points at the barycentres of a Kuhn-split
tetrahedral mesh of a cube lattice of nodes with spacing h (6 tetrahedra per lattice cell).

Times separately the cell-list neighbour search (``ball_neighbours``) and the kernel
(``shape_functions`` with the neighbour lists given: input checks + Fortran), on 1 and 2 threads,
cold (lam0 = 0) and warm-started (points moved by 1e-2 h, lam0 from the previous call, as in a
time step). Then, for several gamma, the mean neighbour count, the 1-thread kernel time and the
mean of sum_a N_a |x - x_a|^2 / h^2, which is exactly the interpolation error of |x|^2 in units
of h^2 (first-order consistency makes every linear term vanish). Prints markdown tables.

    python benchmarks/bench_maxent.py [--cells 26] [--repeat 3] [--gammas 0.8 1.8 4.0]
"""

import argparse
import itertools
import time

import numpy as np

from pyotm import maxent
from pyotm._threads import using_threads


def kuhn_lattice(cells, h):
    """Nodes of a (cells+1)^3 lattice and the barycentres of the 6 Kuhn tetrahedra of each cell."""
    g = np.arange(cells + 1) * h
    nodes = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    corners = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    centres = []
    for order in itertools.permutations(range(3)):  # tet: 0, e_i, e_i + e_j, e_i + e_j + e_k
        vertices = np.cumsum(np.vstack([np.zeros(3), np.eye(3)[list(order)]]), axis=0)
        centres.append((corners + vertices.mean(axis=0)) * h)
    return nodes, np.concatenate(centres)


def best_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def _search(nodes, points, radius, threads):
    with using_threads(threads):
        return maxent.ball_neighbours(nodes, points, radius)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=26)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--gamma", type=float, default=1.8)
    parser.add_argument("--gammas", type=float, nargs="*", default=[0.8, 1.8, 3.0, 4.0])
    args = parser.parse_args()
    h = 1e-3
    nodes, points = kuhn_lattice(args.cells, h)
    radius = float(maxent.support_radius(h, args.gamma))
    moved = points + 1e-2 * h * np.array([1.0, -0.5, 0.25])
    print(f"{len(nodes)} nodes, {len(points)} points, gamma = {args.gamma}, tol0 = 1e-6, "
          f"support radius {radius / h:.3f} h\n")
    print("| threads | cell-list search [s] | kernel cold [s] | kernel warm [s] | "
          "points/s cold (kernel) | points/s warm (kernel) | points/s (search + cold) | "
          "mean neighbours | mean Newton it. cold / warm |")
    print("|---|---|---|---|---|---|---|---|---|")
    for threads in (1, 2):
        t_search, nb = best_time(
            lambda: _search(nodes, points, radius, threads), args.repeat)
        t_cold, cold = best_time(lambda: maxent.shape_functions(
            nodes, points, h, args.gamma, neighbours=nb, threads=threads), args.repeat)
        t_warm, warm = best_time(lambda: maxent.shape_functions(
            nodes, moved, h, args.gamma, neighbours=nb, lam0=cold.lam, threads=threads),
            args.repeat)
        m = len(points)
        print(f"| {threads} | {t_search:.3f} | {t_cold:.3f} | {t_warm:.3f} | {m / t_cold:.3g} | "
              f"{m / t_warm:.3g} | {m / (t_search + t_cold):.3g} | {np.diff(nb[0]).mean():.1f} | "
              f"{cold.iterations.mean():.2f} / {warm.iterations.mean():.2f} |")
    print("\n| gamma | support radius / h | mean neighbours | kernel, 1 thread [s] | "
          "mean Newton it. | mean sum N_a abs(x - x_a)^2 / h^2 |")
    print("|---|---|---|---|---|---|")
    for gamma in args.gammas:
        r = float(maxent.support_radius(h, gamma))
        nb = maxent.ball_neighbours(nodes, points, r)
        t, sf = best_time(lambda: maxent.shape_functions(nodes, points, h, gamma, neighbours=nb,
                                                         threads=1), args.repeat)
        rows = np.repeat(np.arange(len(points)), np.diff(sf.indptr))
        d2 = np.sum((points[rows] - nodes[sf.indices]) ** 2, axis=1) / h**2
        second_moment = np.bincount(rows, sf.values * d2).mean()
        print(f"| {gamma} | {r / h:.3f} | {np.diff(nb[0]).mean():.1f} | {t:.3f} | "
              f"{sf.iterations.mean():.2f} | {second_moment:.4f} |")


if __name__ == "__main__":
    main()

"""Benchmark of the neighbour lists: the cell-list builders and checks of fortran/neighbours.f90
against the scipy cKDTree code they replaced, in one process, repeats interleaved (old, new,
old, new, ...) so that both see the same load on a shared machine.

Point sets: the Kuhn lattice of bench_maxent.py (``--cells``; nodes and material points of a
block, support radius of gamma = 1.8, tol0 = 1e-6) and, with ``--checkpoint``, the nodes and
material points of a cap run (``bench_cap.py make``; discarded points skipped, failed points left
out of the epsilon-lists, as in the solver). For each: the nodal Verlet lists (skin 0.15) are
built (old: ``query_ball_point`` into Python lists, CSR by ``np.fromiter``, transposed lists by a
stable argsort) and checked exactly at support (1 + skin/2) (new only: the old check was a
Fortran kernel too); the epsilon-lists (eps = 1.2 x the point spacing x ``--eps-scale``, skin
0.3 eps) are built (old: ``query_pairs`` and a COO -> CSR conversion) and checked at
eps + skin/2 (old: ``count_neighbors`` against the listed count). The lists are compared.

    python benchmarks/bench_neighbours.py [--cells 26] [--cap fine] [--eps-scale 1 2.2]
                                          [--checkpoint DIR/checkpoint.npz] [--repeat 5]
(``--cells 0``: no block; ``--cap``: cap meshes at rest, ``pyotm.cases.cap.spherical_cap`` presets.)
"""

import argparse
import statistics
import subprocess
import time
from itertools import chain

import numpy as np
from bench_maxent import kuhn_lattice
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

from pyotm import _kernels, maxent
from pyotm._threads import using_threads
from pyotm.erosion import EpsilonNeighbours
from pyotm.neighbours import NodalNeighbourhoods


# --- the code the cell lists replaced (pyotm at 4eaf625) -----------------------------------------

def old_nodal_build(nodes, points, radius, threads):
    rows = cKDTree(nodes).query_ball_point(points, radius, return_sorted=True, workers=threads)
    counts = np.fromiter(map(len, rows), dtype=np.intp, count=len(rows))
    indptr = np.zeros(len(rows) + 1, dtype=np.intc)
    np.cumsum(counts, out=indptr[1:])
    indices = np.fromiter(chain.from_iterable(rows), dtype=np.intc, count=int(indptr[-1]))
    entry = np.argsort(indices, kind="stable").astype(np.intc)
    entry_row = np.repeat(np.arange(len(points), dtype=np.intc), counts)[entry]
    node_ptr = np.zeros(len(nodes) + 1, dtype=np.intc)
    np.cumsum(np.bincount(indices, minlength=len(nodes)), out=node_ptr[1:])
    return indptr, indices, node_ptr, entry, entry_row


def old_eps_build(x, intact, radius):
    keep = np.flatnonzero(intact)
    pairs = keep[cKDTree(x[keep]).query_pairs(radius, output_type="ndarray")]
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)),
                       shape=(len(x), len(x))).tocsr()
    graph.sort_indices()
    return (np.ascontiguousarray(graph.indptr, dtype=np.intc),
            np.ascontiguousarray(graph.indices, dtype=np.intc))


def old_eps_check(x, intact, indptr, indices, radius):
    keep = np.flatnonzero(intact)
    tree = cKDTree(x[keep])
    present = tree.count_neighbors(tree, radius * (1 + 1e-9)) - len(keep)
    counts = np.empty(len(x), dtype=np.intc)
    _kernels.count_listed_pairs_within(x.T, (~intact).astype(np.intc), indptr, indices, radius,
                                       counts)
    return int(counts.sum()) == int(present)


# --- timing ------------------------------------------------------------------------------------

def interleaved(variants: dict, repeat: int) -> dict:
    """Median, min and max wall time of each variant, called in turn ``repeat`` times."""
    times = {name: [] for name in variants}
    results = {}
    for _ in range(repeat):
        for name, f in variants.items():
            start = time.perf_counter()
            results[name] = f()
            times[name].append(time.perf_counter() - start)
    return {name: (statistics.median(t), min(t), max(t)) for name, t in times.items()}, results


def fmt(t):
    return f"{t[0] * 1e3:.1f} ({t[1] * 1e3:.1f}-{t[2] * 1e3:.1f})"


def point_sets(args):
    h = 1e-3
    nodes, points = kuhn_lattice(max(args.cells, 1), h)
    if args.cells:
        from pyotm.cases.cap.problem import material_point_spacing
        yield (f"Kuhn block {args.cells}^3", nodes, points, np.full(len(points), h),
               np.zeros(len(points), dtype=bool), np.ones(len(points), dtype=bool),
               material_point_spacing(points))
    for resolution in args.cap:
        from pyotm.cases.cap.problem import material_point_spacing
        from pyotm.cases.cap.spherical_cap import CapGeometry
        d = CapGeometry().build(resolution, density=8000.0)
        mp = d.material_points
        yield (f"cap {resolution} at rest", d.nodes.x, mp.x, mp.spacing,
               np.zeros(len(mp), dtype=bool), np.ones(len(mp), dtype=bool),
               material_point_spacing(mp.x))
    if args.checkpoint:
        from pyotm.cases.cap.problem import material_point_spacing
        from pyotm.output.checkpoint import load_checkpoint
        n, mp, t, _, extra = load_checkpoint(args.checkpoint)
        yield (f"cap at {t * 1e6:.1f} us", n.x, mp.x, mp.spacing, mp.discarded,
               ~mp.failed, material_point_spacing(mp.x))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=26)
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--cap", nargs="*", default=[], help="cap meshes at rest, e.g. fine")
    parser.add_argument("--eps-scale", type=float, nargs="+", default=[1.0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    print(f"commit {commit}; wall times in ms, median (min-max) of {args.repeat} interleaved "
          f"repeats\n")
    print("| points | threads | list | per row | old build | new build | new check | "
          "old check |")
    print("|---|---|---|---|---|---|---|---|")
    for label, nodes, points, spacing, skip, intact, h in point_sets(args):
        radius = maxent.support_radius(spacing, 1.8)
        for threads in args.threads:
            with using_threads(threads):
                nb = NodalNeighbourhoods(skin=0.15, threads=threads)
                t, out = interleaved({
                    "old": lambda: old_nodal_build(nodes, points, radius * 1.15, threads),
                    "new": lambda: nb._build(nodes, points, radius, skip)}, args.repeat)
                old = out["old"]
                keep_rows = np.flatnonzero(~skip)
                same = all(np.array_equal(old[1][old[0][p]:old[0][p + 1]],
                                          nb.indices[nb.indptr[p]:nb.indptr[p + 1]])
                           for p in keep_rows[:: max(1, len(keep_rows) // 2000)])
                check, complete = interleaved({"new": lambda: nb._complete(
                    nodes, points, radius * 1.075, skip)}, args.repeat)
                assert same and complete["new"], "the nodal lists differ"
                per_row = len(nb.indices) / max(1, len(keep_rows))
                print(f"| {label}: {len(nodes)} nodes, {len(points)} points | {threads} | nodal | "
                      f"{per_row:.0f} | {fmt(t['old'])} | {fmt(t['new'])} | "
                      f"{fmt(check['new'])} | - |")
                for scale in args.eps_scale:
                    eps = 1.2 * h * scale
                    en = EpsilonNeighbours(eps, 0.3 * eps)
                    t, out = interleaved({
                        "old": lambda: old_eps_build(points, intact, 1.3 * eps),
                        "new": lambda: en._build(points, intact)}, args.repeat)
                    assert (np.array_equal(out["old"][0], en.indptr)
                            and np.array_equal(out["old"][1], en.indices)), "epsilon-lists differ"
                    check, ok = interleaved({
                        "old": lambda: old_eps_check(points, intact, en.indptr, en.indices,
                                                     1.15 * eps),
                        "new": lambda: en._complete(points, intact, 1.15 * eps)}, args.repeat)
                    assert ok["old"] and ok["new"]
                    print(f"| {label}: {int(intact.sum())} intact points | {threads} | "
                          f"eps = {1.2 * scale:.2f} h | {len(en.indices) / intact.sum():.1f} | "
                          f"{fmt(t['old'])} | {fmt(t['new'])} | {fmt(check['new'])} | "
                          f"{fmt(check['old'])} |")


if __name__ == "__main__":
    main()

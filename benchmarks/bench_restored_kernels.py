"""The max-ent and cell-list kernels by themselves, on the state of a cap run's checkpoint.

Reads ``RUN/checkpoint.npz`` (nodes, material points, their spacing, multipliers and failed /
discarded flags) and times, ``--repeat`` times each (the minimum and the median are printed):

- ``maxent``: ``maxent.shape_functions`` at the checkpoint's positions, from a warm start one
  Newton iteration away (``lam0 (1 + 1e-6)``), on candidate lists of radius 1.1 x the support,
  compact rows (the support sizes + 4), every output buffer given (as in the solver);
- ``nodal build`` / ``nodal check``: the Verlet lists of the nodes (support x (1 + skin), the
  solver's default skin) built by ``within_radius`` and checked by ``count_missing`` at
  support x (1 + skin / 2), as ``NodalNeighbourhoods`` builds and checks them;
- ``eps build`` / ``eps check``: the epsilon-lists of the intact points (``--epsilon`` [m], by
  default the run's ``erosion.epsilon_m`` from its summary.json) and their check at 0.95 eps.
- ``forces`` / ``kinematics``: the nodal scatter of mass and forces and the material-point
  update (``fortran/assembly.f90``) on those functions, with the checkpoint's stresses and
  deformation gradients (the nodes moved by 0.1 µm).

``--order`` renumbers the material points first: ``random`` (a random permutation) or
``cells`` (the visiting order of the nodes' cell list: points near in space are near in
memory), to measure what the numbering of the points costs the kernels through the caches.
``--node-order`` renumbers the nodes alike: ``cells`` (their cell list's order) or ``random``.
The forces are compared in the nodes' first numbering (``forces_l1``).

Also prints an md5 of every result, so that two builds of the kernels (run the script in each
venv, one after the other) can be shown to give the same functions and lists to the bit.

    python benchmarks/bench_restored_kernels.py --dir RUN [--threads 2] [--repeat 5]
                                                [--epsilon 1.158e-3]

Prints one JSON line.
"""

import argparse
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from pyotm import assembly, maxent
from pyotm._threads import using_threads
from pyotm.neighbours import CELL_FRACTION, CellList, count_missing, within_radius
from pyotm.solver import Problem


def timed(fn, repeat):
    """(min, median) wall time [s] of ``repeat`` calls, and the last result."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return (round(min(times), 4), round(float(np.median(times)), 4)), result


def digest(*arrays) -> str:
    h = hashlib.md5()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:12]


def run_epsilon(run_dir: Path) -> float:
    """The run's ball radius [m]: ``parameters.erosion.epsilon_m`` of its summary.json."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
        return float(summary["parameters"]["erosion"]["epsilon_m"])
    except (OSError, KeyError, TypeError, ValueError):
        raise SystemExit(f"{run_dir}/summary.json gives no parameters.erosion.epsilon_m: "
                         "pass --epsilon") from None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", required=True, type=Path, help="a cap run with a checkpoint")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--epsilon", type=float, default=None, help="ball radius [m]")
    parser.add_argument("--order", choices=("as-numbered", "random", "cells"),
                        default="as-numbered", help="the numbering of the material points")
    parser.add_argument("--node-order", choices=("as-numbered", "random", "cells"),
                        default="as-numbered", help="the numbering of the nodes")
    args = parser.parse_args()
    epsilon = args.epsilon if args.epsilon is not None else run_epsilon(args.dir)
    z = np.load(args.dir / "checkpoint.npz")
    nodes, points = z["nodes/x"], z["material_points/x"]
    h = z["material_points/spacing"]
    discarded = z["material_points/discarded"].astype(bool)
    failed = z["material_points/failed"].astype(bool)
    lam0 = z["material_points/lam0"] * (1 + 1e-6)
    mass, volume = z["material_points/mass"], z["material_points/volume"]
    stress, F = z["material_points/stress"], z["material_points/F"]
    if args.order != "as-numbered":
        if args.order == "random":
            order = np.random.default_rng(0).permutation(len(points))
        else:
            spacing = maxent.support_radius(float(np.median(h)))
            cells = CellList(nodes, CELL_FRACTION * spacing)
            order = cells.visiting_order(points, np.arange(len(points), dtype=np.intc))
        points, h, discarded, failed, lam0, mass, volume, stress, F = (
            a[order] for a in (points, h, discarded, failed, lam0, mass, volume, stress, F))
    node_order = np.arange(len(nodes))
    if args.node_order == "random":
        node_order = np.random.default_rng(1).permutation(len(nodes))
    elif args.node_order == "cells":
        node_order = CellList(nodes, CELL_FRACTION * maxent.support_radius(float(np.median(h)))
                              ).order.astype(np.intp)
    nodes = np.ascontiguousarray(nodes[node_order])
    stress, F = np.ascontiguousarray(stress), np.ascontiguousarray(F)
    support = maxent.support_radius(h)
    out = {"dir": str(args.dir), "threads": args.threads, "points": len(points),
           "nodes": len(nodes), "epsilon_m": epsilon, "order": args.order,
           "node_order": args.node_order}
    with using_threads(args.threads):
        live = np.flatnonzero(~discarded).astype(np.intc)
        cells = CellList(nodes, CELL_FRACTION * float(np.median(support[live])))
        visit = cells.visiting_order(points, live)

        candidates = within_radius(cells, points, 1.1 * support, visit=visit)
        first = maxent.shape_functions(nodes, points, h, neighbours=candidates, lam0=lam0,
                                       skip=discarded, strict=False)
        capacity = (first.support_size + 4).astype(np.intc)
        m, slots = len(points), int(capacity.sum())
        buffers = (np.zeros(slots), np.zeros(slots, np.intc), np.zeros((m, 3, 3)),
                   np.zeros((m, 3)), np.zeros((m, 3)), np.zeros((len(nodes), 3)))
        out["maxent_s"], shape = timed(lambda: maxent.shape_functions(
            nodes, points, h, neighbours=candidates, lam0=lam0, skip=discarded, strict=False,
            capacity=capacity, out=buffers), args.repeat)
        out["maxent_md5"] = digest(shape.values, shape.indices, shape.gradient_matrix,
                                   shape.gradient_offset, shape.lam, shape.iterations)
        out["support_nodes_per_point"] = round(float(shape.support_size[live].mean()), 1)

        nodal_mass, force = np.empty(len(nodes)), np.empty((len(nodes), 3))
        work = assembly.assembly_work(len(nodes))
        mass_weight, force_weight = np.where(discarded, 0.0, mass), np.where(failed, 0.0, volume)
        out["forces_s"], _ = timed(lambda: assembly.nodal_mass_and_force(
            shape, mass_weight, force_weight, stress, nodal_mass, force, work), args.repeat)
        first_numbering = np.empty_like(node_order)
        first_numbering[node_order] = np.arange(len(nodes))
        out["forces_l1"] = float(np.abs(force[first_numbering]).sum())
        moved, x_points, F_new = nodes + 1e-7, points.copy(), np.empty_like(F)
        V, J, low, high = volume.copy(), np.empty(m), np.empty(m), np.empty(m)
        out["kinematics_s"], _ = timed(lambda: assembly.material_point_kinematics(
            shape, moved, x_points, F, F_new, V, J, low, high, frozen=discarded), args.repeat)

        radius = (1 + Problem.skin) * support
        out["nodal_build_s"], (indptr, indices) = timed(
            lambda: within_radius(cells, points, radius, visit=visit), args.repeat)
        no_skip = np.zeros(len(nodes), dtype=np.intc)
        out["nodal_check_s"], missing = timed(lambda: count_missing(
            cells, points, nodes, (1 + 0.5 * Problem.skin) * support, indptr, indices, visit,
            no_skip), args.repeat)
        out["nodal_md5"] = digest(indptr, indices, missing)
        out["nodal_entries_per_point"] = round(len(indices) / max(len(live), 1), 1)

        intact = np.flatnonzero(~failed).astype(np.intc)
        balls = CellList(points[intact], CELL_FRACTION * epsilon, ids=intact)
        order = balls.visiting_order(points, intact)
        ball = np.full(len(points), epsilon)
        out["eps_build_s"], (indptr, indices) = timed(lambda: within_radius(
            balls, points, ball, exclude_self=True, visit=order), args.repeat)
        out["eps_check_s"], missing = timed(lambda: count_missing(
            balls, points, points, 0.95 * ball, indptr, indices, order, failed.astype(np.intc),
            exclude_self=True), args.repeat)
        out["eps_md5"] = digest(indptr, indices, missing)
        out["eps_entries_per_point"] = round(len(indices) / max(len(intact), 1), 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

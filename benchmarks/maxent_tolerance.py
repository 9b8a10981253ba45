"""What the Newton tolerance of the max-ent shape functions costs, and what it buys (issue 11).

Newton on log Z stops at ``|r| / h <= pyotm.maxent.RESIDUAL_TOL`` (1e-13), r the first-order
consistency residual: ``sum_a N_a x_a = x`` holds to ``|r|``, so the tolerance is a length in
units of the spacing h. The gradients are exactly consistent at any residual (docs/maxent.md).
This study restores a cap run's checkpoint, does ``--warm-up`` steps at the run's tolerance
(the warm start's history), then ``--steps`` steps at each ``--tol`` in turn, each from the same
restored state, interleaved over ``--repeat`` rounds (the machine's noise), and prints for each:
the shape-function phase's time, the Newton iterations per evaluated point, the largest
consistency error ``max_p |sum_a N_a x_a - x_p| / h_p`` of the last update, and how far the state
after the steps is from that of the first tolerance (largest nodal position difference [m],
failed flags that differ). It changes nothing in pyotm: the tolerance is patched in this
process only.

    python benchmarks/maxent_tolerance.py --dir RUN --tol 1e-13 1e-12 1e-11 1e-10 --steps 6
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def consistency_error(shape, chunk: int = 65536) -> float:
    """``max_p |sum_a N_a(x_p) x_a - x_p| / h_p`` over the points with a row, with the positions the
    functions were evaluated at (``h_p`` the row's scale: the largest ``|x_a - x_p|`` of its
    non-zero entries), over ``chunk`` rows at a time."""
    import numpy as np

    worst = 0.0
    m = len(shape.indptr) - 1
    for first in range(0, m, chunk):
        last = min(m, first + chunk)
        lo, hi = shape.indptr[first], shape.indptr[last]
        rows = np.repeat(np.arange(first, last), np.diff(shape.indptr[first:last + 1])) - first
        d = shape.nodes[shape.indices[lo:hi]] - shape.points[first:last][rows]
        values = shape.values[lo:hi]
        moment = np.zeros((last - first, 3))
        np.add.at(moment, rows, values[:, None] * d)
        scale = np.zeros(last - first)
        np.maximum.at(scale, rows, np.where(values != 0, np.linalg.norm(d, axis=1), 0.0))
        has = scale > 0
        if has.any():
            worst = max(worst, float((np.linalg.norm(moment[has], axis=1) / scale[has]).max()))
    return worst


def run(run_dir, tol: float, warm_up: int, steps: int, threads):
    import numpy as np

    import pyotm.maxent as maxent
    from restored_cap import restored_cap

    reference = maxent.RESIDUAL_TOL
    sim = restored_cap(run_dir, threads)
    try:
        for _ in range(warm_up):
            sim.step()
        maxent.RESIDUAL_TOL = tol
        sim.timings.clear()
        iterations = evaluated = 0
        start = time.perf_counter()
        for _ in range(steps):
            sim.step()
            active = sim.shape.iterations[~sim.discarded]
            iterations += int(active.sum())
            evaluated += len(active)
        wall = time.perf_counter() - start
        return {"tol": tol, "wall_s": wall, "shape_s": sim.timings["shape functions"],
                "iterations_per_point": iterations / max(evaluated, 1),
                "consistency_error": consistency_error(sim.shape),
                "x_nodes": sim.nodes.x.copy(), "failed": sim.material_points.failed.copy(),
                "time_us": sim.time * 1e6, "points": len(sim.material_points)}
    finally:
        maxent.RESIDUAL_TOL = reference


def main(argv=None) -> None:
    import numpy as np

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dir", required=True, help="a cap run directory with a checkpoint")
    parser.add_argument("--tol", nargs="+", type=float, default=[1e-13, 1e-12, 1e-11, 1e-10])
    parser.add_argument("--warm-up", type=int, default=4)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    results = {tol: [] for tol in args.tol}
    first = None
    for _ in range(args.repeat):
        for tol in args.tol:
            r = run(args.dir, tol, args.warm_up, args.steps, args.threads)
            if first is None:  # the state the others are measured from
                first = {"x_nodes": r["x_nodes"], "failed": r["failed"]}
            r["node_shift_m"] = float(np.abs(r.pop("x_nodes") - first["x_nodes"]).max())
            r["failed_differ"] = int(np.count_nonzero(r.pop("failed") != first["failed"]))
            results[tol].append(r)
            print(json.dumps(r), flush=True)
    print(f"\n{'tol':>8} {'shape functions [s]':>22} {'step wall [s]':>16} {'iterations':>11} "
          f"{'consistency':>12} {'node shift [m]':>15} {'failed differ':>14}")
    for tol, rows in results.items():
        shape = [r["shape_s"] for r in rows]
        wall = [r["wall_s"] for r in rows]
        print(f"{tol:>8.0e} {min(shape):>10.2f}-{max(shape):<10.2f} {min(wall):>7.2f}-{max(wall):<8.2f} "
              f"{statistics.mean(r['iterations_per_point'] for r in rows):>11.3f} "
              f"{max(r['consistency_error'] for r in rows):>12.1e} "
              f"{max(r['node_shift_m'] for r in rows):>15.2e} "
              f"{max(r['failed_differ'] for r in rows):>14}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({str(k): v for k, v in results.items()}, handle, indent=1)


if __name__ == "__main__":
    main()

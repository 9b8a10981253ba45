"""Ghost nodes of the cap's decomposition over a run (issue 12): by the supports, or by boxes.

A distributed step with ghost nodes (docs/parallel.md, "How the distributed step is to be
built") can take as the ghosts of a rank either

- **the supports' nodes**: every node owned elsewhere within the Verlet radius
  ``(1 + skin) h_p sqrt(-ln tol0 / gamma)`` of one of its live points (the nodal lists'
  candidates, the least a step reads), or
- **the box's nodes**: every node owned elsewhere within ``reach`` (the largest Verlet radius
  of the rank's live points) of the box that bounds them: a superset, refreshed at every step,
  in which a node that comes within reach of a point is seen whatever it did before, as
  `PointHalo` does for the ghost points of eq. (3) (the displacement check of the nodal lists
  then needs no more than the rank holds).

This script counts both, with the ghost points that today's box-based `PointHalo` sends, for
the states of a run's checkpoints: for each R, the points are bisected by the live ones
(`Partition`, as a re-balance does at that time), the nodes follow the same cuts. Nothing
communicates; it reads the checkpoints (``checkpoint.npz`` of one process) only.

    python benchmarks/halo_over_run.py RUN/checkpoint.npz [MORE.npz ...] --ranks 2 4 8 64
"""

from __future__ import annotations

import argparse
import json
import time


def count_ghosts(x_nodes, x_points, radius, live, failed, ranks, epsilon_reach, threads=None):
    """Rows for each R in ``ranks``: owned nodes, ghost nodes by supports and by boxes (mean and
    max over the parts), and the box-based ghost points of eq. (3) (intact points owned
    elsewhere within ``epsilon_reach`` of the box of a part's intact points)."""
    import numpy as np

    from pyotm._threads import using_threads
    from pyotm.decomposition import Bisection
    from pyotm.neighbours import CELL_FRACTION, CellList, within_radius

    cells = CellList(x_nodes, CELL_FRACTION * float(np.median(radius[live])))
    with using_threads(threads):
        indptr, indices = within_radius(cells, x_points, radius, skip=~live)
    rows_of_entry = np.repeat(np.arange(len(x_points)), np.diff(indptr))
    reach = float(radius[live].max())
    out = []
    for r in ranks:
        bisection = Bisection(x_points, r, weights=live.astype(np.float64))
        point_part = bisection.part
        node_part = bisection.parts_of(x_nodes)
        owned = np.bincount(node_part, minlength=r)
        # by the supports: distinct (part, node) pairs with the node owned elsewhere
        entry_part = point_part[rows_of_entry].astype(np.int64)
        foreign = node_part[indices] != entry_part
        pairs = np.unique(entry_part[foreign] * len(x_nodes) + indices[foreign])
        by_support = np.bincount(pairs // len(x_nodes), minlength=r)
        # by the boxes: nodes owned elsewhere within reach of the box of the part's live points
        by_box = np.zeros(r, dtype=np.int64)
        ghost_points = np.zeros(r, dtype=np.int64)
        intact = ~failed
        for part in range(r):
            mine = live & (point_part == part)
            if not mine.any():
                continue
            low = x_points[mine].min(axis=0) - reach
            high = x_points[mine].max(axis=0) + reach
            inside = np.all((x_nodes >= low) & (x_nodes <= high), axis=1)
            by_box[part] = np.count_nonzero(inside & (node_part != part))
            ours = intact & (point_part == part)
            if ours.any():
                low = x_points[ours].min(axis=0) - epsilon_reach
                high = x_points[ours].max(axis=0) + epsilon_reach
                near = np.all((x_points >= low) & (x_points <= high), axis=1)
                ghost_points[part] = np.count_nonzero(near & intact & (point_part != part))
        out.append({"ranks": r, "live_points_per_rank": float(np.count_nonzero(live) / r),
                    "owned_nodes_mean": float(owned.mean()),
                    "ghost_nodes_support_mean": float(by_support.mean()),
                    "ghost_nodes_support_max": int(by_support.max()),
                    "ghost_nodes_box_mean": float(by_box.mean()),
                    "ghost_nodes_box_max": int(by_box.max()),
                    "ghost_points_box_mean": float(ghost_points.mean()),
                    "ghost_points_box_max": int(ghost_points.max())})
    return out


def main(argv=None) -> None:
    import numpy as np

    from pyotm.erosion import EPSILON_SKIN_FRACTION
    from pyotm.output.checkpoint import load_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="+", help="checkpoint.npz files of one process")
    parser.add_argument("--ranks", nargs="+", type=int, default=[2, 4, 8, 64, 512])
    parser.add_argument("--epsilon-mm", type=float, default=None,
                        help="epsilon of eq. (3) [mm] (default: the run's summary.json beside "
                             "the checkpoint); the epsilon-lists reach (1 + their skin) epsilon")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args(argv)
    rows = []
    print(f"{'t [us]':>7} {'R':>5} {'live/R':>8} {'owned nodes':>11} {'ghosts, supports':>17} "
          f"{'ghosts, boxes':>15} {'box/support':>11} {'ghost points, boxes':>20}")
    for path in args.checkpoints:
        start = time.perf_counter()
        nodes, mp, t, step, _ = load_checkpoint(path)
        run = _run_parameters(path)
        epsilon = args.epsilon_mm * 1e-3 if args.epsilon_mm else run["epsilon"]
        if epsilon is None:
            parser.error(f"{path}: no summary.json beside it gives epsilon; pass --epsilon-mm")
        reach = (1 + EPSILON_SKIN_FRACTION) * epsilon  # the epsilon-lists' radius
        # the Verlet radius of the nodal lists, (1 + skin) times the max-ent support radius
        scale = np.sqrt(-np.log(run["tol0"]) / run["gamma"]) * (1 + run["skin"])
        live = ~mp.discarded
        for row in count_ghosts(nodes.x, mp.x, mp.spacing * scale, live, mp.failed, args.ranks,
                                reach, args.threads):
            row.update(checkpoint=str(path), time_s=t, step=step, nodes=len(nodes),
                       points=len(mp), epsilon_reach_m=reach)
            rows.append(row)
            ratio = row["ghost_nodes_box_mean"] / max(row["ghost_nodes_support_mean"], 1.0)
            print(f"{t * 1e6:>7.2f} {row['ranks']:>5} {row['live_points_per_rank']:>8.0f} "
                  f"{row['owned_nodes_mean']:>11.0f} "
                  f"{row['ghost_nodes_support_mean']:>8.0f} / {row['ghost_nodes_support_max']:<6} "
                  f"{row['ghost_nodes_box_mean']:>7.0f} / {row['ghost_nodes_box_max']:<6} "
                  f"{ratio:>11.2f} "
                  f"{row['ghost_points_box_mean']:>9.0f} / {row['ghost_points_box_max']:<8}",
                  flush=True)
        print(f"  ({time.perf_counter() - start:.1f} s)", flush=True)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=1)


def _run_parameters(checkpoint) -> dict:
    """gamma, tol0 and skin of the nodal lists (config.toml beside the checkpoint) and epsilon of
    the run (its summary.json, or None where it has not finished)."""
    import tomllib
    from pathlib import Path

    run = Path(checkpoint).parent
    solver = tomllib.loads((run / "config.toml").read_text())["solver"]
    epsilon = None
    if (run / "summary.json").is_file():
        erosion = json.loads((run / "summary.json").read_text())["parameters"]["erosion"]
        epsilon = None if erosion is None else erosion["epsilon_m"]
    return {"gamma": solver["gamma"], "tol0": solver["tol0"], "skin": solver["skin"],
            "epsilon": epsilon}


if __name__ == "__main__":
    main()

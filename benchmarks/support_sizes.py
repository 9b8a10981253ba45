"""The mean number of nodes in a live material point's support (its non-zero max-ent shape
functions), after the first build of a cap case and, optionally, one step after a checkpoint:
the work per point of the shape functions, the kinematics and the forces, which grows with the
resolution as the supports do (benchmarks/RESULTS.md, twenty-second session).

    python benchmarks/support_sizes.py --resolution paper [--checkpoint RUN/checkpoint.npz]
"""

from __future__ import annotations

import argparse

import numpy as np

from pyotm import config as configuration
from pyotm.cases.cap import problem as cap_problem
from pyotm.output.checkpoint import load_checkpoint
from pyotm.solver import Simulation


def support_sizes(sim: Simulation) -> tuple[float, int]:
    """(mean non-zero shape functions of a live point, live points)."""
    shape, live = sim.shape, ~sim.discarded
    nonzero = np.concatenate([[0], np.cumsum(shape.values != 0)])
    counts = nonzero[shape.indptr[1:]] - nonzero[shape.indptr[:-1]]
    return float(counts[live].mean()), int(np.count_nonzero(live))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--checkpoint", help="a checkpoint.npz of a run at that resolution")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    config = configuration.validate(configuration.merge(
        configuration.defaults("cap"), {"resolution": {"preset": args.resolution}},
        "the command line"))
    sim = Simulation(cap_problem.build(config).problem, threads=args.threads)
    print("%s, t = 0: %.2f nodes a live support over %d points"
          % ((args.resolution,) + support_sizes(sim)), flush=True)
    if args.checkpoint:
        sim.restore(*load_checkpoint(args.checkpoint))
        sim.step()
        print("%s, t = %.2f us: %.2f nodes a live support over %d points"
              % ((args.resolution, sim.time * 1e6) + support_sizes(sim)))


if __name__ == "__main__":
    main()

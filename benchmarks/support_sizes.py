"""The mean number of nodes in a live material point's support (its non-zero max-ent shape
functions), after the first build of a cap case and, optionally, one step after a checkpoint:
the work per point of the shape functions, the kinematics and the forces, which grows with the
resolution as the supports do (benchmarks/RESULTS.md, twenty-second session).

``--tol0``: the same state's supports at other cut-offs of the prior (pyotm.maxent: the nodes
within ``h sqrt(-ln tol0 / gamma)``), evaluated from the run's own candidate lists, so each must
be at least the run's tol0 (a smaller ball than the one its lists were built for). Nothing of
the run changes: they say whether the cut-off, not the shell, sets the supports' growth.

    python benchmarks/support_sizes.py --resolution paper [--checkpoint RUN/checkpoint.npz]
        [--tol0 1e-5 1e-4 1e-3]
    python benchmarks/support_sizes.py --config RUN/config.toml --checkpoint RUN/checkpoint.npz

``--config``: the cap of a run's own configuration (a sector, other supports) instead of a
preset's defaults.
"""

from __future__ import annotations

import argparse

import numpy as np

from pyotm import config as configuration
from pyotm import maxent
from pyotm.cases.cap import problem as cap_problem
from pyotm.output.checkpoint import load_checkpoint
from pyotm.solver import Simulation


def support_sizes(sim: Simulation, tol0: float | None = None) -> tuple[float, int]:
    """(mean non-zero shape functions of a live point, live points), of the run's functions, or
    at ``tol0`` those of its current positions and candidate lists."""
    live = ~sim.discarded
    if tol0 is None:
        shape = sim.shape
    else:
        mp, nb, pb = sim.material_points, sim.neighbourhoods, sim.problem
        shape = maxent.shape_functions(sim.nodes.x, mp.x, mp.spacing, gamma=pb.gamma, tol0=tol0,
                                       neighbours=(nb.indptr, nb.indices), lam0=mp.lam0,
                                       strict=False, skip=sim.discarded,
                                       metric=sim._support_metric())
    nonzero = np.concatenate([[0], np.cumsum(shape.values != 0)])
    counts = nonzero[shape.indptr[1:]] - nonzero[shape.indptr[:-1]]
    return float(counts[live].mean()), int(np.count_nonzero(live))


def report(sim: Simulation, label: str, cut_offs: list[float]) -> None:
    print("%s: %.2f nodes a live support over %d points (tol0 = %g, the run's)"
          % ((label,) + support_sizes(sim) + (sim.problem.tol0,)), flush=True)
    for tol0 in cut_offs:
        print("%s: %.2f nodes a live support over %d points at tol0 = %g"
              % ((label,) + support_sizes(sim, tol0) + (tol0,)), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--config", help="a cap run's config.toml, instead of --resolution")
    parser.add_argument("--checkpoint", help="a checkpoint.npz of a run at that resolution")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--tol0", type=float, nargs="*", default=[],
                        help="other cut-offs of the prior, each in [the run's tol0, 1)")
    args = parser.parse_args()
    if args.config:
        config = configuration.validate(configuration.load_toml(args.config))
    else:
        config = configuration.validate(configuration.merge(
            configuration.defaults("cap"), {"resolution": {"preset": args.resolution}},
            "the command line"))
    label, run_tol0 = config["resolution"]["preset"], config["solver"]["tol0"]
    for tol0 in args.tol0:  # before the case is built: minutes at `paper`
        if not run_tol0 <= tol0 < 1:
            parser.error(f"--tol0 {tol0:g} must be in [{run_tol0:g}, 1): the run's lists "
                         "hold the nodes of its own cut-off only")
    sim = Simulation(cap_problem.build(config).problem, threads=args.threads)
    report(sim, f"{label}, t = 0", args.tol0)
    if args.checkpoint:
        sim.restore(*load_checkpoint(args.checkpoint))
        sim.step()
        report(sim, "%s, t = %.2f us" % (label, sim.time * 1e6), args.tol0)


if __name__ == "__main__":
    main()

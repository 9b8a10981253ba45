"""cProfile of the erosion phase (Algorithm 1, lines 7-8) of the cap, on one process or on the
ranks of ``mpiexec`` (rank 0's profile), one thread each unless ``--threads`` says otherwise.

    python benchmarks/profile_erosion.py --resolution fine --steps 40
    mpiexec -n 2 python benchmarks/profile_erosion.py --from RUN --warm 2 --steps 4

``--from RUN``: the cap run directory RUN restored at its checkpoint (``checkpoint.npz``),
``--warm`` steps taken before the profiled ``--steps``; else the cap at ``--resolution`` from
t = 0. Prints the wall time and phase times of the profiled steps and the functions that took
longest in the phase.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time
from pathlib import Path

from pyotm import config as configuration
from pyotm.cases import get_case
from pyotm.distributed import Ranks
from pyotm.output.checkpoint import load_checkpoint
from pyotm.solver import Simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--from", dest="source", type=Path, default=None)
    parser.add_argument("--warm", type=int, default=0)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args()
    ranks = Ranks.of_launch()
    if args.source is None:
        config = configuration.validate(configuration.merge(
            configuration.defaults("cap"), {"resolution": {"preset": args.resolution}},
            "the command line"))
    else:
        config = configuration.validate(configuration.load_toml(args.source / "config.toml"))
    sim = Simulation(get_case("cap").build(config).problem, threads=args.threads, ranks=ranks)
    if args.source is not None:
        sim.restore(*load_checkpoint(args.source / "checkpoint.npz"))
    for _ in range(args.warm):
        sim.step()
    profile = cProfile.Profile()
    erode = sim.erode

    def profiled():
        profile.enable()
        erode()
        profile.disable()

    sim.erode = profiled
    sim.timings.clear()
    start = time.perf_counter()
    for _ in range(args.steps):
        sim.step()
    wall = time.perf_counter() - start
    if ranks.is_root:
        print(f"{args.steps} steps on {ranks.size} rank(s) x {args.threads} thread(s): {wall:.2f} s;"
              f" phases [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in sim.timings.items()))
        out = io.StringIO()
        pstats.Stats(profile, stream=out).sort_stats("tottime").print_stats(args.top)
        print(out.getvalue())


if __name__ == "__main__":
    main()

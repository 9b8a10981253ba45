"""Newton iterations of the max-ent update from each warm start, on a cap restarted from a
checkpoint (``bench_cap.py make``).

Restores the run in ``--dir``, takes ``--steps`` steps (5: the multipliers of four updates and
the state of a fifth), then computes that fifth update's shape functions again from the last
multipliers and from their extrapolations in time of degree 1 to 3 (the solver's), and
prints the Newton iterations per live point, their histogram, and the largest change of a shape
function value against the run's own update.

    python benchmarks/bench_warm_start.py --dir /tmp/cap20 [--threads 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    from pyotm import config as configuration, maxent
    from pyotm.cases.cap import problem as cap_problem
    from pyotm.output.checkpoint import load_checkpoint
    from pyotm.solver import Simulation, extrapolation_weights

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", required=True)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    out = Path(args.dir)
    config = configuration.validate(configuration.load_toml(out / "config.toml"))
    problem = cap_problem.build(config).problem
    sim = Simulation(problem, threads=args.threads)
    sim.restore(*load_checkpoint(out / "checkpoint.npz"))
    history, times = [], []
    for _ in range(max(args.steps, 5)):
        history.append(sim.shape.lam.copy())  # the multipliers before each step, and their time
        times.append(sim.time)
        sim.step()
    mp, nb, live = sim.material_points, sim.neighbourhoods, ~sim.discarded
    print(f"{len(mp):,} points ({int(live.sum()):,} live) at t = {sim.time * 1e6:.2f} us\n")
    print("| start | Newton iterations per live point | histogram | max change of N_a |")
    print("| --- | --- | --- | --- |")
    for degree in range(4):
        weights = extrapolation_weights(times[::-1][:degree + 1], sim.time)
        start = sum(w * lam for w, lam in zip(weights, history[::-1]))
        shape = maxent.shape_functions(sim.nodes.x, mp.x, mp.spacing, gamma=problem.gamma,
                                       tol0=problem.tol0, neighbours=(nb.indptr, nb.indices),
                                       lam0=start, strict=False, skip=sim.discarded,
                                       threads=args.threads)
        iterations = shape.iterations[live]
        change = np.abs(shape.values - sim.shape.values).max()
        print(f"| degree {degree} | {iterations.mean():.3f} | {np.bincount(iterations).tolist()} "
              f"| {change:.1e} |")


if __name__ == "__main__":
    main()

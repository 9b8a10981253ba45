"""Compact rows of shape functions (``CAPACITY_SLACK``): how support sizes change per step and
how often a row is too short, on a cap restored from a checkpoint.

    python benchmarks/bench_capacity.py --dir RUN --steps 4 [--threads 2]

Prints, per step, the max-ent kernel calls (2 where a row overflowed and the update ran again),
the largest growth of a live point's support, the number of points that grew by more than the
slack, and the mean absolute change; then the slots, support nodes and Verlet candidates per
live point.
"""

import numpy as np
from restored_cap import restored_cap, restored_cap_arguments

from pyotm import maxent
from pyotm.solver import CAPACITY_SLACK


class _CountingKernels:
    """pyotm._kernels with its max-ent kernel counted."""

    def __init__(self, kernels):
        self.kernels, self.calls = kernels, 0

    def __getattr__(self, name):
        kernel = getattr(self.kernels, name)
        if name != "maxent_shape_functions":
            return kernel

        def counted(*args):
            self.calls += 1
            return kernel(*args)
        return counted


def main() -> None:
    args = restored_cap_arguments(__doc__, steps=4)
    sim = restored_cap(args.dir, args.threads)
    counting = _CountingKernels(maxent._kernels)
    maxent._kernels = counting
    last = sim.shape.support_size.copy()
    print(f"t = {sim.time * 1e6:.2f} us, CAPACITY_SLACK = {CAPACITY_SLACK}")
    print("step | kernel calls | largest growth | points growing > slack | mean |change|")
    for _ in range(args.steps):
        before = counting.calls
        sim.step()
        live = ~sim.discarded
        change = sim.shape.support_size[live].astype(int) - last[live]
        print(f"{sim.step_count} | {counting.calls - before} | {change.max()} | "
              f"{np.sum(change > CAPACITY_SLACK)} | {np.abs(change).mean():.4f}")
        last = sim.shape.support_size.copy()
    live = ~sim.discarded
    print(f"per live point: {len(sim.shape.indices) / live.sum():.1f} slots, "
          f"{sim.shape.support_size[live].mean():.1f} support nodes, "
          f"{len(sim.neighbourhoods.indices) / live.sum():.1f} Verlet candidates")


if __name__ == "__main__":
    main()

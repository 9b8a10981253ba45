"""Where the step runs outside the Fortran kernels: per phase, its wall time and the time inside
its kernels (every call to ``pyotm._kernels`` timed through a proxy), on a cap restored from a
checkpoint, after 4 untimed steps; the rest is Python and numpy between the kernels, on one
thread. Run it at 1 and 2 threads to see what each phase and each kernel gains.

    python benchmarks/bench_serial.py --dir RUN --steps 10 --threads 2

Prints one JSON line: the wall, per phase [wall, inside kernels] and the kernels' totals [s].
"""

import collections
import json
import time
from contextlib import contextmanager

import pyotm._kernels as kernels
from restored_cap import restored_cap, restored_cap_arguments

from pyotm import assembly, erosion, maxent, neighbours, solver
from pyotm.material import steel


class _TimedKernels:
    """pyotm._kernels with every call timed into ``seconds``."""

    def __init__(self):
        self.seconds = collections.defaultdict(float)

    def __getattr__(self, name):
        kernel = getattr(kernels, name)

        def timed(*args):
            start = time.perf_counter()
            result = kernel(*args)
            self.seconds[name] += time.perf_counter() - start
            return result
        return timed


def main() -> None:
    args = restored_cap_arguments(__doc__, steps=10)
    proxy = _TimedKernels()
    for module in (solver, maxent, assembly, neighbours, erosion, steel):
        module._kernels = proxy
    sim = restored_cap(args.dir, args.threads)
    for _ in range(4):
        sim.step()
    sim.timings.clear()
    proxy.seconds.clear()
    inside = collections.defaultdict(float)
    phase_timer = sim._timed

    @contextmanager
    def timed(phase):
        before = sum(proxy.seconds.values())
        with phase_timer(phase):
            yield
        inside[phase] += sum(proxy.seconds.values()) - before

    sim._timed = timed
    start = time.perf_counter()
    for _ in range(args.steps):
        sim.step()
    print(json.dumps({
        "threads": args.threads, "wall_s": round(time.perf_counter() - start, 3),
        "phases_wall_inside_s": {k: [round(v, 3), round(inside[k], 3)]
                                 for k, v in sim.timings.items()},
        "kernels_s": {k: round(v, 3)
                      for k, v in sorted(proxy.seconds.items(), key=lambda kv: -kv[1])},
    }))


if __name__ == "__main__":
    main()

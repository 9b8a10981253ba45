"""The displacement bound of the Verlet lists (``neighbours.displacement_exceeds``) by itself,
on the calls of one step of a cap restored from a checkpoint.

Restores ``RUN``, takes 4 steps, records the arguments of every call the next step makes (the
nodal lists' bound and the epsilon-lists' bound), then times each call ``--repeat`` times
(minimum and median), with the boxes kept between the calls (``neighbours.BoxWork``, as the
lists hold them) and with fresh ones (where the installed pyotm has ``BoxWork``). Prints one
JSON line: per call the targets, the points, the count (the same in every build and at every
thread count) and the times [s].

    python benchmarks/bench_displacement_bound.py --dir RUN --threads 2 [--repeat 15]
"""

import argparse
import json
import time

import numpy as np
from restored_cap import restored_cap

from pyotm import erosion, neighbours
from pyotm._threads import using_threads

try:
    from pyotm.neighbours import BoxWork
except ImportError:  # a build before the boxes were kept
    BoxWork = None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", required=True, help="a cap run directory with a checkpoint")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    sim = restored_cap(args.dir, args.threads)
    for _ in range(4):
        sim.step()
    calls, original = [], neighbours.displacement_exceeds

    def recorded(*a, **k):
        k.pop("work", None)
        calls.append((a, k))
        return original(*a, **k)

    neighbours.displacement_exceeds = erosion.displacement_exceeds = recorded
    sim.step()
    neighbours.displacement_exceeds = erosion.displacement_exceeds = original
    out = {"dir": args.dir, "threads": args.threads, "calls": []}
    with using_threads(args.threads):
        for a, k in calls:
            row = {"targets": len(a[0]), "points": len(a[2])}
            variants = {"fresh": lambda: {}}
            if BoxWork is not None:
                work = BoxWork()
                variants["kept"] = lambda: {"work": work}
            for name, extra in variants.items():
                times = []
                for _ in range(args.repeat):
                    start = time.perf_counter()
                    count = original(*a, **k, **extra())
                    times.append(time.perf_counter() - start)
                row[f"{name}_s"] = [round(min(times), 4), round(float(np.median(times)), 4)]
                row["count"] = int(count)
            out["calls"].append(row)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

"""The memory of building a cap case in one process: resident and peak after
``get_case("cap").build(config)``, as one process builds it or, with ``--shared``, as each rank
of a distributed run does (the points' starting state shared, ``pyotm.state.shared_initial_state``).

    python benchmarks/case_memory.py --resolution paper
    python benchmarks/case_memory.py --resolution paper --shared

Run each in its own process (the peak is the process's).
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import time

from pyotm import config as configuration, state
from pyotm.cases import get_case


def resident_mb() -> float:
    with open("/proc/self/status") as status:
        return int(status.read().split("VmRSS:")[1].split()[0]) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--shared", action="store_true")
    args = parser.parse_args()
    config = configuration.validate(configuration.merge(
        configuration.defaults("cap"), {"resolution": {"preset": args.resolution}},
        "the command line"))
    start = time.perf_counter()
    with state.shared_initial_state() if args.shared else contextlib.nullcontext():
        case = get_case("cap").build(config)  # held while the memory is read
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"cap {args.resolution}, shared starting state {args.shared}: built in "
          f"{time.perf_counter() - start:.1f} s, resident {resident_mb():.0f} MB, peak {peak:.0f} MB, "
          f"{len(case.problem.material_points):,} points")


if __name__ == "__main__":
    main()

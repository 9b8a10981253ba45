"""Strong scaling over MPI ranks on this machine: the cap at a resolution, to an end time, as
one process with 1 thread, R ranks with 1 thread each, and one process with R threads,
interleaved over the repeats (the machines are noisy: compare within one run).

    python benchmarks/bench_ranks.py --resolution default --t-end 5 --ranks 2 --repeat 2

Prints, per variant, the median wall time of the run (``summary.json`` ``wall_time_s``: the
steps, frames and checkpoints, not the start-up), MP-steps/s, the speed-up over one thread and
the parallel efficiency (speed-up / cores), and checks that every variant took the same steps.
Needs mpi4py and mpiexec (``pip install ".[mpi]"``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def run(ranks: int, threads: int, resolution: str, t_end: float, out: Path) -> dict:
    command = [sys.executable, "-m", "pyotm.cli", "run", "cap", "--resolution", resolution,
               "--t-end", str(t_end), "--threads", str(threads), "--quiet", "--out", str(out),
               "--frames", "1"]
    if ranks > 1:
        mpiexec = Path(sys.executable).parent / "mpiexec"
        command = [str(mpiexec) if mpiexec.is_file() else "mpiexec", "-n", str(ranks), *command]
    subprocess.run(command, check=True, env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    summary = json.loads((out / "summary.json").read_text())
    shutil.rmtree(out)
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--t-end", type=float, default=5.0, help="[us]")
    parser.add_argument("--ranks", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    variants = [(1, 1), (args.ranks, 1), (1, args.ranks)]
    walls = {v: [] for v in variants}
    steps, payload = {}, {}
    with tempfile.TemporaryDirectory() as scratch:
        for repeat in range(args.repeat):
            for ranks, threads in variants:
                summary = run(ranks, threads, args.resolution, args.t_end,
                              Path(scratch) / f"r{ranks}t{threads}_{repeat}")
                walls[(ranks, threads)].append(summary["wall_time_s"])
                steps[(ranks, threads)] = (summary["n_steps"], summary["n_material_points"])
                payload[(ranks, threads)] = summary.get("mpi_payload_bytes_per_step")
    if len({s for s in steps.values()}) != 1:
        raise SystemExit(f"the variants took different steps: {steps}")
    n_steps, points = steps[variants[0]]
    base = statistics.median(walls[(1, 1)])
    print(f"cap {args.resolution}, {points:,} points, {n_steps} steps to {args.t_end} us, "
          f"{args.repeat} repeats")
    print("| ranks x threads | wall [s], median (all) | MP-steps/s | speed-up | efficiency |")
    print("| --- | --- | --- | --- | --- |")
    for ranks, threads in variants:
        wall = statistics.median(walls[(ranks, threads)])
        speedup = base / wall
        every = ", ".join(f"{w:.1f}" for w in walls[(ranks, threads)])
        print(f"| {ranks} x {threads} | {wall:.1f} ({every}) | {points * n_steps / wall:.3g} | "
              f"{speedup:.2f} | {speedup / (ranks * threads):.2f} |")
    moved = payload[(args.ranks, 1)]
    print(f"collectives' payload per rank and step on {args.ranks} ranks: {moved / 1e6:.3f} MB")


if __name__ == "__main__":
    main()

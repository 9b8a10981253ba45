"""Strong scaling over MPI ranks on this machine: the cap at a resolution, to an end time, as
one process with 1 thread, R ranks with 1 thread each, and one process with R threads,
interleaved over the repeats (the machines are noisy: compare within one run).

    python benchmarks/bench_ranks.py --resolution default --t-end 5 --ranks 2 --repeat 2
    python benchmarks/bench_ranks.py --from RUN --t-end 21 --ranks 2 --repeat 1

Prints, per variant, the median wall time of the run (``summary.json`` ``wall_time_s``: the
steps, frames and checkpoints, not the start-up), MP-steps/s, the speed-up over one thread and
the parallel efficiency (speed-up / cores), and checks that every variant took the same steps.
``--from RUN``: each variant resumes a copy of the run directory RUN (a cap run with a
checkpoint, of one process or of ranks) to ``--t-end``, and only the steps of the resume count
(for ``paper``, whose whole run is too long to repeat). Needs mpi4py and mpiexec
(``pip install ".[mpi]"``).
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


def run(ranks: int, threads: int, resolution: str, t_end: float, out: Path,
        source: Path | None = None) -> dict:
    """The summary of one variant; resumed from a copy of ``source`` where given, with its
    ``wall_time_s`` and ``n_steps`` those of the resume alone."""
    command = [sys.executable, "-m", "pyotm.cli", "run", "cap", "--resolution", resolution,
               "--t-end", str(t_end), "--threads", str(threads), "--quiet", "--out", str(out),
               "--frames", "1"]
    before = None
    if source is not None:
        from pyotm.output.checkpoint import load_checkpoint
        shutil.copytree(source, out)
        *_, step, extra = load_checkpoint(out)
        record = extra["run_record"]
        before = (record["wall_time_s"], step, record.get("phase_seconds", {}))
        command = [sys.executable, "-m", "pyotm.cli", "run", "--resume", str(out), "--t-end",
                   str(t_end), "--threads", str(threads), "--quiet"]
    if ranks > 1:
        mpiexec = Path(sys.executable).parent / "mpiexec"
        command = [str(mpiexec) if mpiexec.is_file() else "mpiexec", "-n", str(ranks), *command]
    subprocess.run(command, check=True, env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    summary = json.loads((out / "summary.json").read_text())
    shutil.rmtree(out)
    if before is not None:
        summary["wall_time_s"] -= before[0]
        summary["n_steps"] -= before[1]
        summary["phase_seconds"] = {phase: seconds - before[2].get(phase, 0.0)
                                    for phase, seconds in summary["phase_seconds"].items()}
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--t-end", type=float, default=5.0, help="[us]")
    parser.add_argument("--ranks", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--from", dest="source", type=Path, default=None,
                        help="resume copies of this run directory instead of new runs")
    args = parser.parse_args()
    variants = [(1, 1), (args.ranks, 1), (1, args.ranks)]
    walls = {v: [] for v in variants}
    steps, payload, phases, memory, ghosts = {}, {}, {}, {}, {}
    with tempfile.TemporaryDirectory() as scratch:
        for repeat in range(args.repeat):
            for ranks, threads in variants:
                summary = run(ranks, threads, args.resolution, args.t_end,
                              Path(scratch) / f"r{ranks}t{threads}_{repeat}", args.source)
                walls[(ranks, threads)].append(summary["wall_time_s"])
                steps[(ranks, threads)] = (summary["n_steps"], summary["n_material_points"])
                payload[(ranks, threads)] = summary.get("mpi_payload_bytes_per_step")
                phases[(ranks, threads)] = summary["phase_seconds"]  # the last repeat's
                memory[(ranks, threads)] = summary.get("peak_rss_mb_per_rank")
                ghosts[(ranks, threads)] = (summary.get("mpi_ghost_nodes_per_step"),
                                            summary.get("mpi_ghost_points_per_step"))
    if len({s for s in steps.values()}) != 1:
        raise SystemExit(f"the variants took different steps: {steps}")
    n_steps, points = steps[variants[0]]
    base = statistics.median(walls[(1, 1)])
    where = f"resumed from {args.source}" if args.source else f"cap {args.resolution}"
    print(f"{where}, {points:,} points, {n_steps} steps to {args.t_end} us, "
          f"{args.repeat} repeats")
    print("| ranks x threads | wall [s], median (all) | MP-steps/s | speed-up | efficiency |")
    print("| --- | --- | --- | --- | --- |")
    for ranks, threads in variants:
        wall = statistics.median(walls[(ranks, threads)])
        speedup = base / wall
        every = ", ".join(f"{w:.1f}" for w in walls[(ranks, threads)])
        print(f"| {ranks} x {threads} | {wall:.1f} ({every}) | {points * n_steps / wall:.3g} | "
              f"{speedup:.2f} | {speedup / (ranks * threads):.2f} |")
    names = list(phases[variants[0]])
    print("\nphases of the last repeat [s] (on ranks: the slowest rank's)")
    print("| ranks x threads | " + " | ".join(names) + " |")
    print("| --- " * (len(names) + 1) + "|")
    for variant in variants:
        print(f"| {variant[0]} x {variant[1]} | "
              + " | ".join(f"{phases[variant].get(n, 0.0):.1f}" for n in names) + " |")
    moved = payload[(args.ranks, 1)]
    print(f"collectives' payload per rank and step on {args.ranks} ranks: {moved / 1e6:.3f} MB")
    nodes, points = ghosts[(args.ranks, 1)]
    if nodes is not None:  # the summaries of pyotm since the ghost nodes
        print(f"ghosts a step, the busiest rank's mean: {nodes:.0f} nodes, {points:.0f} points")
    for variant in variants:
        peaks = memory[variant] or []
        print(f"peak resident memory, {variant[0]} x {variant[1]}: "
              + ", ".join(f"{mb:.0f}" for mb in peaks if mb is not None) + " MB per rank")


if __name__ == "__main__":
    main()

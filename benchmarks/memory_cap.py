"""Resident memory of the cap through its set-up and first steps, and its largest arrays.

Builds the cap at ``--resolution``, makes the simulation (neighbour lists and shape functions)
and takes ``--steps`` steps, printing the resident set size (VmRSS) and its peak (VmHWM, from
/proc/self/status) after each stage, then the largest arrays of the state in bytes per material
point. The peak of a whole run (list rebuilds, frames, checkpoints) is that of ``pyotm run``
under ``/usr/bin/time -v``.

    python benchmarks/memory_cap.py --resolution paper --steps 2 --threads 2
"""

from __future__ import annotations

import argparse
import time


def resident_mb() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process [MB]."""
    with open("/proc/self/status") as f:
        status = dict(line.split(":", 1) for line in f)
    return (int(status["VmRSS"].split()[0]) / 1024, int(status["VmHWM"].split()[0]) / 1024)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--steps", type=int, default=2)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    start = time.perf_counter()

    def mark(stage: str) -> None:
        rss, peak = resident_mb()
        print(f"{time.perf_counter() - start:7.1f} s  {stage:44s} RSS {rss:7.0f} MB  "
              f"peak {peak:7.0f} MB", flush=True)

    mark("start")
    from pyotm import config as configuration
    from pyotm.cases.cap import problem as cap_problem
    from pyotm.solver import Simulation
    mark("imports")
    config = configuration.validate(configuration.merge(
        configuration.defaults(), {"resolution": {"preset": args.resolution}}, "memory_cap.py"))
    case = cap_problem.build(config)
    mp = case.problem.material_points
    mark(f"problem: {len(mp):,} points, {len(case.problem.nodes.x):,} nodes")
    sim = Simulation(case.problem, threads=args.threads)
    mark(f"simulation: {len(sim.neighbourhoods.indices):,} list entries")
    for i in range(args.steps):
        sim.step()
        mark(f"step {i + 1}")
    arrays = {name: getattr(mp, name).nbytes for name in
              ("x", "F", "stress", "lam0", "lam_past", "energy_density", "spacing")}
    arrays.update({f"internal.{k}": v.nbytes for k, v in mp.internal.items()})
    arrays.update({"shape values": sim._buffers[0].nbytes,
                   "shape ids": 0 if sim._buffers[1] is None else sim._buffers[1].nbytes,
                   "shape gradient coefficients": sum(b.nbytes for b in sim._point_buffers),
                   "nodal Verlet lists": sim.neighbourhoods.indices.nbytes,
                   "nodal scatter work": sim._assembly_work.nbytes})
    erosion = case.problem.erosion
    if erosion is not None and erosion.neighbours.indices is not None:
        arrays["epsilon lists"] = erosion.neighbours.indices.nbytes
    total = sum(arrays.values())
    print(f"\nlargest arrays: {total / 2**20:.0f} MB, {total / len(mp):.0f} B per material point")
    for name, size in sorted(arrays.items(), key=lambda kv: -kv[1])[:12]:
        print(f"  {name:24s} {size / 2**20:8.1f} MB  {size / len(mp):6.0f} B per point")


if __name__ == "__main__":
    main()

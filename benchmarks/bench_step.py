"""Throughput of the elastic OTM step on a block of about 1e5 material points.

Prints material-point steps per second with 1 and 2 threads and the share of each phase
(neighbour search, shape functions, forces, kinematics, constitutive). Run:
    python benchmarks/bench_step.py [--cells 26] [--steps 20] [--skin 0.3 0.15 0.1]
"""

import argparse
import platform
import subprocess
import time

import numpy as np

from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.material import NeoHookean
from pyotm.solver import Problem, Simulation


def build(cells, gamma, skin, threads):
    material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
    d = from_tetrahedra(*box_mesh((1.0, 1.0, 1.0), (cells,) * 3), density=material.density)
    rng = np.random.default_rng(0)
    d.nodes.v[:] = rng.normal(scale=1.0, size=d.nodes.v.shape)  # small random motion
    return Simulation(Problem(d.nodes, d.material_points, material, gamma=gamma, skin=skin),
                      threads=threads)


def measure(cells, steps, gamma, skin, threads):
    sim = build(cells, gamma, skin, threads)
    sim.step()  # warm-up: first rebuild and Newton from a cold start are not steady-state costs
    sim.timings.clear()
    builds = sim.neighbourhoods.builds
    start = time.perf_counter()
    for _ in range(steps):
        sim.step()
    wall = time.perf_counter() - start
    m = len(sim.material_points)
    nnz = len(sim.shape.indices)
    start = time.perf_counter()  # what one rebuild of the Verlet lists costs, for the record
    sim.neighbourhoods._build(sim.nodes.x, sim.material_points.x, sim.support_radius())
    rebuild = time.perf_counter() - start
    return dict(threads=threads, points=m, nodes=len(sim.nodes), neighbours=nnz / m, wall=wall,
                rate=m * steps / wall, phases={k: v / wall for k, v in sim.timings.items()},
                rebuilds=sim.neighbourhoods.builds - builds - 1, rebuild=rebuild)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=26,
                        help="cells per edge (6 tets per cell; 26 gives 105,456 material points)")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--gamma", type=float, default=1.8)
    parser.add_argument("--skin", type=float, nargs="+", default=[0.15],
                        help="Verlet skins to compare in one run (fraction of the support radius)")
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    print(f"machine: {platform.processor() or platform.machine()}, commit {commit}, gamma {args.gamma}")
    for skin, threads in ((skin, threads) for skin in args.skin for threads in (1, 2)):
        r = measure(args.cells, args.steps, args.gamma, skin, threads)
        phases = ", ".join(f"{k} {100 * v:.0f}%" for k, v in sorted(r["phases"].items(), key=lambda kv: -kv[1]))
        print(f"skin {skin}, threads {threads}: {r['points']} material points, {r['nodes']} nodes, "
              f"{r['neighbours']:.1f} nodes per point, {r['rebuilds']} rebuilds in {args.steps} steps: "
              f"{r['rate']:.3g} material-point steps/s ({phases}); one rebuild of the lists "
              f"{r['rebuild']:.2f} s = {r['rebuild'] * r['rate'] / r['points']:.1f} steps")


if __name__ == "__main__":
    main()

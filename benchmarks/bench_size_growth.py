"""The cost of a material-point step against the number of points at a fixed discretisation
(issue 11: "the cost per MP-step from `default` to `paper` grows by less than 25 %, O(N log N) at
worst").

The cap's presets change two things at once from `default` to `paper`: the number of points, and
the shape of the discretisation (through the 3 mm shell, 2 layers of 1.5 mm under an in-plane
spacing of 3.0 mm at `default`, 4 of 0.75 mm under 0.94 mm at `paper`: the max-ent supports are
cut less by the shell's faces, so they hold more nodes). This benchmark separates the two. A plate of Kuhn-split unit cells, ``--layers`` cells
thick, is made wider and wider (``--points``): the supports are the same at every size but for
the plate's edges, so what a step costs per point at each size is the code's scaling alone. And
at one size it runs plates of several thicknesses (``--layers``): the supports' growth alone.

Each run: an elastic (neo-Hookean) plate whose nodes start with in-plane waves of velocity,
the same at every size (the lists' rebuilds are alike), one untimed step, then ``--steps``
timed steps on ``--threads`` threads. The sizes are interleaved over ``--repeat`` rounds (the machine's noise).
Prints, per run, one JSON line: points, nodes, layers, nodes in a live support (mean), the
phases' seconds per material-point step [us], the step's, and the support phases' (shape
functions, kinematics, forces) per support node [ns]; then the median of each over the rounds.

    python benchmarks/bench_size_growth.py --points 44000 200000 900000 --layers 4 --repeat 4
    python benchmarks/bench_size_growth.py --points 200000 --layers 1 2 4 8 --repeat 4
"""

import argparse
import json
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from pyotm._threads import using_threads
from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.material import NeoHookean
from pyotm.solver import Problem, Simulation

#: The waves' length [cells].
WAVELENGTH = 16.0

#: The phases that pass over every node of every support.
SUPPORT_PHASES = ("shape functions", "kinematics", "forces")


def plate(points: int, layers: int, speed: float):
    """A plate ``n x n x layers`` of unit cells [m] with about ``points`` material points (6 a
    cell), its nodes moving with the in-plane shear and stretch waves ``speed sin(2 pi x /
    WAVELENGTH)``: the same velocities and strain rates at every size (as the cap's are at every
    resolution), so that the lists are rebuilt alike."""
    n = max(2, int(round(np.sqrt(points / (6.0 * layers)))))
    material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
    d = from_tetrahedra(*box_mesh((float(n), float(n), float(layers)), (n, n, layers)),
                        density=material.density)
    phase = 2.0 * np.pi * d.nodes.x / WAVELENGTH
    d.nodes.v[:, 0] = speed * (np.sin(phase[:, 0]) + np.sin(phase[:, 1]))
    d.nodes.v[:, 1] = speed * (np.sin(phase[:, 1]) - np.sin(phase[:, 0]))
    return d, material


def measure(points: int, layers: int, steps: int, threads: int, speed: float) -> dict:
    d, material = plate(points, layers, speed)
    sim = Simulation(Problem(d.nodes, d.material_points, material), threads=threads)
    with using_threads(threads):
        sim.step()  # the first Newton solves are from a cold start
        sim.timings.clear()
        lists = sim.neighbourhoods
        builds, partial = lists.builds, lists.partial_builds
        start = time.perf_counter()
        for _ in range(steps):
            sim.step()
        wall = time.perf_counter() - start
    m = len(sim.material_points)
    support = float(np.mean(sim.shape.support_size[~sim.discarded]))
    per_mp = {k: 1e6 * v / (m * steps) for k, v in sim.timings.items()}
    support_ns = 1e3 * sum(per_mp.get(k, 0.0) for k in SUPPORT_PHASES) / support
    return dict(points=m, nodes=len(sim.nodes), layers=layers, support_nodes=round(support, 2),
                list_builds=lists.builds - builds, of_them_partial=lists.partial_builds - partial,
                step_us=round(1e6 * wall / (m * steps), 4),
                phases_us={k: round(v, 4) for k, v in sorted(per_mp.items())},
                support_phases_ns_per_support_node=round(support_ns, 3))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, nargs="+", default=[44000, 200000, 900000],
                        help="material points of each plate (about)")
    parser.add_argument("--layers", type=int, nargs="+", default=[4],
                        help="cells through the plate's thickness")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--speed", type=float, default=200.0, help="the waves' amplitude [m/s]")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    for name in ("points", "layers"):
        bad = [v for v in getattr(args, name) if v < 1]
        if bad:
            parser.error(f"--{name} must be >= 1, got {bad[0]}")
    if min(args.steps, args.threads, args.repeat) < 1:
        parser.error("--steps, --threads and --repeat must be >= 1")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=Path(__file__).parent).stdout.strip()
    print(json.dumps(dict(machine=platform.processor() or platform.machine(), commit=commit,
                          threads=args.threads, steps=args.steps)), flush=True)
    runs = {}
    for _ in range(args.repeat):
        for layers in args.layers:
            for points in args.points:
                r = measure(points, layers, args.steps, args.threads, args.speed)
                print(json.dumps(r), flush=True)
                runs.setdefault((points, layers), []).append(r)
    for (points, layers), rs in runs.items():
        print(json.dumps(dict(median_of=len(rs), points=rs[0]["points"], layers=layers,
                              support_nodes=rs[0]["support_nodes"],
                              step_us=round(float(np.median([r["step_us"] for r in rs])), 4),
                              support_phases_ns_per_support_node=round(float(np.median(
                                  [r["support_phases_ns_per_support_node"] for r in rs])), 3))))


if __name__ == "__main__":
    main()

"""Throughput of the 304L constitutive update (fortran/viscoplastic.f90), material-point updates/s.

Three populations of M points, each timed over several steps with 1 and 2 OpenMP threads:
  plastic  - steady J2 flow at ~1e4 /s (dt = 10 ns), random orientations, 298-900 K: every point
             runs the Newton solve (the expensive case, as in the cap's plastic zone);
  elastic  - small elastic strains below yield: no Newton solve;
  mixed    - half and half, interleaved (load balance of the dynamic schedule).
Usage: python benchmarks/bench_material.py [--points 200000] [--steps 5] [--repeats 3]
"""

import argparse
import os
import platform
import subprocess
import time

import numpy as np

from pyotm.material import Steel304L


def rotations(rng, m):
    q, r = np.linalg.qr(rng.normal(size=(m, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    return q * np.sign(np.linalg.det(q))[:, None, None]


def histories(m, steps, rng, plastic_fraction):
    """F for steps + warm-up: isochoric stretch at 1e4 /s (plastic) or 1e-6 strain (elastic)."""
    dt = 1e-8
    rate = np.where(np.arange(m) % 2 < 2 * plastic_fraction, 1e4, 1e-2)
    Q = rotations(rng, m)
    warm = 20
    F = []
    for k in range(1, warm + steps + 1):
        lam = np.exp(rate * dt * k + np.where(rate > 1, 2e-3, 0.0))
        D = np.zeros((m, 3, 3))
        D[:, 0, 0], D[:, 1, 1], D[:, 2, 2] = lam, lam**-0.5, lam**-0.5
        F.append(np.ascontiguousarray(Q @ D @ np.swapaxes(Q, 1, 2)))
    return F, warm, dt


def bench(mat, F, warm, dt, threads, rng):
    """Warm up, then time each step: returns the per-step times, yielding fraction, mean its."""
    m = len(F[0])
    internal = mat.initial_state(m)
    internal["temperature"][:] = rng.uniform(298, 900, m)
    stress, W = np.zeros((m, 3, 3)), np.zeros(m)
    for k in range(warm):
        mat.update(F[k - 1] if k else F[0], F[k], dt, internal, stress, W, threads=threads)
    times = []
    for k in range(warm, len(F)):
        t = time.perf_counter()
        mat.update(F[k - 1], F[k], dt, internal, stress, W, threads=threads)
        times.append(time.perf_counter() - t)
    its = internal["newton_iterations"]
    return times, np.count_nonzero(its) / m, its[its > 0].mean() if np.any(its > 0) else 0.0


def cpu_model() -> str:
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    names = [line.split(":", 1)[1].strip() for line in lscpu.splitlines()
             if line.startswith("Model name")]
    return names[0] if names else platform.machine()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=200_000)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3,
                        help="runs per case, 1 and 2 threads interleaved (the machine is shared)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    mat = Steel304L()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    print(f"machine: {cpu_model()}, nproc {os.cpu_count()}, commit {commit}, "
          f"M = {args.points}, {args.steps} timed steps x {args.repeats} repeats")
    print("| population | threads | yielding | mean Newton its | best updates/s "
          "| median updates/s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, fraction in (("plastic", 1.0), ("elastic", 0.0), ("mixed", 0.5)):
        F, warm, dt = histories(args.points, args.steps, rng, fraction)
        times = {1: [], 2: []}
        for _ in range(args.repeats):
            for threads in times:
                t, yielding, its = bench(mat, F, warm, dt, threads, rng)
                times[threads] += t
        for threads, t in times.items():
            best, median = args.points / min(t), args.points / np.median(t)
            print(f"| {name} | {threads} | {yielding:.0%} | {its:.1f} | {best:.3g} "
                  f"| {median:.3g} |")


if __name__ == "__main__":
    main()

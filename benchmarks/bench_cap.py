"""Throughput of the cap run in its erosion-heavy regime, restarted from a checkpoint.

``make`` runs the cap (``pyotm.cases.cap.problem``) from t = 0 to ``--t-us`` (default 20 us, when
fragments fly apart and points fail at every step) and leaves its checkpoint in ``--dir``.
``time`` restores that checkpoint ``--repeat`` times in fresh simulations, does ``--warm-up``
steps (default 4: the first build of the epsilon-lists after the restore, and the three past
max-ent multipliers that the warm start extrapolates from) and times ``--steps`` steps; it prints material-point
steps per second (material points x steps / wall time) for each repeat, the phase split, the
peak resident memory of the process, a digest of the state after the timed steps (so that two
versions of the code can be checked to produce the same steps) and the memory a step allocates
at once beyond what it keeps (tracemalloc, over ``--trace-steps`` further steps). ``compare`` runs ``time`` under several
Python interpreters (e.g. the venvs of two commits) in interleaved subprocesses, A B A B ..., so
that on a shared machine both see the same load, and prints one table.

    python benchmarks/bench_cap.py make --resolution default --dir /tmp/cap20
    python benchmarks/bench_cap.py time --dir /tmp/cap20 --steps 40 --repeat 3
    python benchmarks/bench_cap.py compare --dir /tmp/cap20 --python OLD/bin/python NEW/bin/python
    mpiexec -n 2 python benchmarks/bench_cap.py time --dir /tmp/cap20 --threads 1

Under ``mpiexec`` ``time`` runs the steps on the ranks (every rank restores the checkpoint and
keeps its share) and rank 0 prints, beside the rates of the whole body, each rank's payload of
the steps' collectives per step (``mpi_payload_mb_per_step``) and peak memory; the digest is
then that of rank 0's points and of every node.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path


def make(args) -> None:
    from pyotm import config as configuration
    from pyotm.cases.cap import problem as cap_problem
    from pyotm.run import run_case

    overrides = {"resolution": {"preset": args.resolution},
                 "run": {"t_end_s": args.t_us * 1e-6, "frames": 1}}
    if args.threads is not None:
        overrides["run"]["threads"] = args.threads
    config = configuration.validate(configuration.merge(configuration.defaults(), overrides,
                                                        "bench_cap.py"))
    run_case(config, cap_problem.build, args.dir, overwrite=True, progress=False)


def _digest(sim) -> str:
    """SHA-1 of the state that the next steps depend on (positions, velocities, F, failure)."""
    h = hashlib.sha1()
    mp, nodes = sim.material_points, sim.nodes
    for a in (nodes.x, nodes.v, mp.x, mp.F, mp.stress, mp.failed, sim.discarded):
        h.update(a.tobytes())
    return h.hexdigest()[:12]


def _transient_memory(sim, steps: int) -> float | None:
    """Largest excess [MB] of the memory traced by tracemalloc (numpy arrays included) over
    its level at the start of a step, in ``steps`` further steps (after the timed ones, as
    tracing slows the steps down): what a step allocates at once beyond what it keeps."""
    if not steps:
        return None
    import tracemalloc
    tracemalloc.start()
    excess = 0
    for _ in range(steps):
        tracemalloc.reset_peak()
        start = tracemalloc.get_traced_memory()[0]
        sim.step()
        excess = max(excess, tracemalloc.get_traced_memory()[1] - start)
    tracemalloc.stop()
    return excess / 2**20


def time_steps(args) -> list[dict]:
    from pyotm import config as configuration
    from pyotm.cases.cap import problem as cap_problem
    from pyotm.distributed import Ranks
    from pyotm.output.checkpoint import load_checkpoint
    from pyotm.solver import Simulation

    out = Path(args.dir)
    ranks = Ranks.of_launch()
    results = []
    for _ in range(args.repeat):
        config = configuration.validate(configuration.load_toml(out / "config.toml"))
        case = cap_problem.build(config)
        sim = Simulation(case.problem, threads=args.threads, ranks=ranks)
        sim.restore(*load_checkpoint(out / "checkpoint.npz"))
        for _ in range(args.warm_up):  # the epsilon-lists, the history of the multipliers
            sim.step()
        sim.timings.clear()
        payload0 = ranks.payload_bytes
        nb, eps = sim.neighbourhoods, getattr(case.problem.erosion, "neighbours", None)
        counts0 = (nb.builds, nb.checks, getattr(eps, "builds", 0), getattr(eps, "checks", 0))
        start = time.perf_counter()
        for _ in range(args.steps):
            sim.step()
        wall = time.perf_counter() - start
        payload = (ranks.payload_bytes - payload0) / args.steps
        counts = (nb.builds, nb.checks, getattr(eps, "builds", 0), getattr(eps, "checks", 0))
        if hasattr(sim, "whole_nodes"):
            sim.whole_nodes()  # the digest reads every node
        m = sim.n_points
        results.append({
            "points": m, "nodes": len(sim.nodes), "steps": args.steps, "wall_s": wall,
            "rate": m * args.steps / wall, "t_us": sim.time * 1e6,
            "intact": int((~sim.material_points.failed).sum()),
            "discarded": int(sim.discarded.sum()),
            "phases": dict(sim.timings),
            "nodal_builds_checks": [counts[0] - counts0[0], counts[1] - counts0[1]],
            "eps_builds_checks": [counts[2] - counts0[2], counts[3] - counts0[3]],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "digest": _digest(sim),
            "energies_J": [sim.internal_work, sim.eroded_energy, sim.discarded_kinetic_energy],
        })
        results[-1]["step_transient_mb"] = _transient_memory(sim, args.trace_steps)
        if ranks.size > 1:
            every = ranks.gather((payload / 1e6, results[-1]["peak_rss_mb"], wall))
            if not ranks.is_root:
                continue
            results[-1].update(mpi_ranks=ranks.size,
                               mpi_payload_mb_per_step=[e[0] for e in every],
                               peak_rss_mb_per_rank=[e[1] for e in every],
                               wall_s_per_rank=[e[2] for e in every])
        print(json.dumps(results[-1]), flush=True)
    return results


def _summary(label: str, runs: list[dict]) -> str:
    rates = [r["rate"] for r in runs]
    phases = sorted({k for r in runs for k in r["phases"]})
    med = {k: statistics.median(r["phases"].get(k, 0.0) for r in runs) for k in phases}
    split = ", ".join(f"{k} {v:.2f}" for k, v in sorted(med.items(), key=lambda kv: -kv[1]))
    r0 = runs[0]
    return (f"{label}: {r0['points']} points ({r0['intact']} intact, {r0['discarded']} discarded "
            f"at the end), {r0['steps']} steps to t = {r0['t_us']:.2f} us: "
            f"{statistics.median(rates):.3g} MP-steps/s (min {min(rates):.3g}, max "
            f"{max(rates):.3g}, {len(runs)} runs); median phase s: {split}; "
            f"nodal builds/checks {r0['nodal_builds_checks']}, eps builds/checks "
            f"{r0['eps_builds_checks']}; peak RSS {max(r['peak_rss_mb'] for r in runs):.0f} MB, "
            f"step transient {r0.get('step_transient_mb') or 0:.0f} MB; "
            f"digests {sorted({r['digest'] for r in runs})}")


def compare(args) -> None:
    runs: dict[str, list[dict]] = {py: [] for py in args.python}
    for _ in range(args.repeat):
        for py in args.python:  # interleaved: each interpreter sees the same load on average
            command = [py, __file__, "time", "--dir", args.dir, "--steps", str(args.steps),
                       "--repeat", "1", "--trace-steps", str(args.trace_steps),
                       "--warm-up", str(args.warm_up)] + ([] if args.threads is None else ["--threads", str(args.threads)])
            lines = subprocess.run(command, check=True, capture_output=True, text=True,
                                   env={**os.environ, "PYTHONWARNINGS": "ignore"}).stdout
            runs[py].append(json.loads([ln for ln in lines.splitlines() if ln.startswith("{")][-1]))
            print(py, json.dumps(runs[py][-1]), flush=True)
    for py in args.python:
        print(_summary(py, runs[py]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("make", help="run the cap to --t-us and keep its checkpoint")
    p.add_argument("--resolution", default="default")
    p.add_argument("--t-us", type=float, default=20.0)
    for name, q in (("time", sub.add_parser("time")), ("compare", sub.add_parser("compare"))):
        q.add_argument("--steps", type=int, default=40)
        q.add_argument("--repeat", type=int, default=3)
        q.add_argument("--trace-steps", type=int, default=2,
                       help="steps traced by tracemalloc after the timed ones (0: none)")
        q.add_argument("--warm-up", type=int, default=4, help="untimed steps after the restore")
        if name == "compare":
            q.add_argument("--python", action="append", required=True)
    for q in sub.choices.values():
        q.add_argument("--dir", required=True)
        q.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.command == "make":
        make(args)
    elif args.command == "time":
        runs = time_steps(args)
        print(_summary(sys.executable, runs))
    else:
        compare(args)


if __name__ == "__main__":
    main()

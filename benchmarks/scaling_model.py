"""A model of the distributed run time of the cap from measured halo sizes (issue 12).

Reads the rows of ``benchmarks/halo_sizes.py --json`` and, for each resolution and rank count
R, models one step of the distributed step as it is built (docs/parallel.md) as

    t_step(R) = M / (R r1) + t0                  compute, the measured one-core rate r1, and
                                                 the fixed cost of a step's Python and kernel
                                                 calls t0, whatever the size of the part
              + X (ceil(log2 R) + peers_max) alpha    X sparse exchanges (alltoall of counts,
                + box bytes_max / beta                then data with the peers only): ghost
                                                      nodes forward and back, ghost points...
              + G ceil(log2 R) alpha + B 48 R / beta  G all-gathers and reductions of scalars
                                                      (dt, energies, reaches, failures), B of
                                                      them of the ranks' boxes (48 bytes each)

with the busiest part's peers and bytes (those of the supports and epsilon-balls, times
``--box-factor``: the ghosts of the boxes the step sends are 1.6-3.0 times as many over the
`paper` run, benchmarks/halo_over_run.py), and the run as ``steps x t_step``. X, G and B are
the exchanges of one step of the cap counted on the ranks (``--exchanges``, ``--gathers``,
``--box-gathers``). The network is stated on the command line (defaults: alpha = 2 us latency
per message, beta = 1 GB/s per rank, an InfiniBand HDR link of 12.5 GB/s shared by a node's
cores when all exchange at once). The model leaves out load imbalance beyond the halo, the
re-balancing and output; it is an estimate of where scaling stops, not a measurement. t0 =
0.75 ms is the intercept of the step time of a 162-point and a 1,296-point block on one thread
here (1.51 and 6.88 ms per step).

    python benchmarks/scaling_model.py benchmarks/results/halo_sizes.json --steps paper=1969
"""

from __future__ import annotations

import argparse
import json
import math

#: the exchanges of one step of the cap on the ranks (counted, docs/parallel.md): sparse
#: exchanges (alltoall), all-gathers and reductions of scalars, all-gathers of the boxes
EXCHANGES, GATHERS, BOX_GATHERS = 6, 6, 2


def model(row: dict, steps: int, rate: float, alpha: float, beta: float, overhead: float,
          exchanges: int, gathers: int, box_gathers: int, box_factor: float) -> dict:
    r = row["ranks"]
    log_r = math.ceil(math.log2(r)) if r > 1 else 0
    compute = row["points"] / (r * rate) + overhead
    exchange = (exchanges * (log_r + row["neighbour_parts_max"]) * alpha
                + box_factor * row["bytes_per_step_max"] / beta)
    reduce = gathers * log_r * alpha + box_gathers * 48 * r / beta
    step = compute + exchange + reduce
    serial = row["points"] / rate + overhead
    return {"ranks": r, "compute_s": compute, "exchange_s": exchange, "reduce_s": reduce,
            "run_s": steps * step, "speedup": serial / step, "efficiency": serial / step / r}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("json")
    parser.add_argument("--rate", type=float, default=1.0e5,
                        help="material-point steps per second of one core (default 1e5)")
    parser.add_argument("--overhead", type=float, default=0.75e-3,
                        help="fixed cost of a step [s] (default 0.75 ms, measured here)")
    parser.add_argument("--alpha", type=float, default=2e-6, help="latency per message [s]")
    parser.add_argument("--beta", type=float, default=1e9, help="bandwidth per rank [B/s]")
    parser.add_argument("--steps", nargs="*", default=["paper=1969"],
                        help="steps to 40 us per resolution, NAME=STEPS")
    parser.add_argument("--exchanges", type=int, default=EXCHANGES,
                        help=f"sparse exchanges a step (default {EXCHANGES})")
    parser.add_argument("--gathers", type=int, default=GATHERS,
                        help=f"all-gathers and reductions of scalars a step (default {GATHERS})")
    parser.add_argument("--box-gathers", type=int, default=BOX_GATHERS,
                        help=f"all-gathers of the ranks' boxes a step (default {BOX_GATHERS})")
    parser.add_argument("--box-factor", type=float, default=3.0,
                        help="ghosts of the boxes over those of the supports (default 3.0)")
    args = parser.parse_args(argv)
    steps = {k: int(v) for k, v in (s.split("=") for s in args.steps)}
    with open(args.json) as handle:
        rows = json.load(handle)
    print(f"r1 = {args.rate:.3g} MP-steps/s per core, t0 = {args.overhead * 1e3:g} ms, alpha = {args.alpha * 1e6:g} us, "
          f"beta = {args.beta / 1e9:g} GB/s per rank")
    print(f"{'resolution':>10} {'R':>5} {'compute':>10} {'exchange':>10} {'reduce':>9} "
          f"{'run':>9} {'speed-up':>9} {'efficiency':>10}")
    for row in rows:
        if row["resolution"] not in steps:
            continue
        m = model(row, steps[row["resolution"]], args.rate, args.alpha, args.beta,
                  args.overhead, args.exchanges, args.gathers, args.box_gathers,
                  args.box_factor)
        print(f"{row['resolution']:>10} {m['ranks']:>5} {m['compute_s'] * 1e3:>8.3f}ms "
              f"{m['exchange_s'] * 1e3:>8.3f}ms {m['reduce_s'] * 1e3:>7.3f}ms "
              f"{m['run_s'] / 60:>7.1f}min {m['speedup']:>9.0f} {m['efficiency']:>10.2f}")


if __name__ == "__main__":
    main()

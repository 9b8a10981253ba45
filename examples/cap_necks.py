"""Plastic strain and thickness along a circumference of a cap run (``pyotm.cases.cap.necks``).

    python examples/cap_necks.py RUN_DIR [--band 70 75] [--from 20 --to 30] [--png RUN_DIR/cap_necks.png]

Prints, for each frame between the two times [µs], the mean plastic strain of the band of
reference radius (mm), its dominant circumferential mode (the number of necks) and its relative
amplitude, the thinnest thickness and the failed mass fraction; plots the profiles. The bins of
a sector model (``[geometry] sector_deg``) cover its sector, and its modes are those of the
whole cap (the profile unfolded by its mirror symmetry).
"""

import argparse
import sys

import numpy as np

from pyotm.cases.cap.necks import (circumference_profiles, dominant_mode, full_circle,
                                   plot_profiles)
from pyotm.errors import UserError


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--band", nargs=2, type=float, default=(70.0, 75.0), metavar=("R0_MM", "R1_MM"))
    parser.add_argument("--from", dest="t0", type=float, default=20.0, help="first time [µs]")
    parser.add_argument("--to", dest="t1", type=float, default=30.0, help="last time [µs]")
    parser.add_argument("--bins", type=int, default=360)
    parser.add_argument("--png", help="plot (default RUN_DIR/cap_necks.png)")
    args = parser.parse_args(argv)
    profiles = circumference_profiles(args.run_dir, (args.band[0] * 1e-3, args.band[1] * 1e-3),
                                      args.bins, (args.t0 * 1e-6, args.t1 * 1e-6))
    print(f"band r0 in [{args.band[0]:g}, {args.band[1]:g}) mm, {args.bins} azimuthal bins")
    print("| t [µs] | mean plastic strain | std / mean | dominant mode n (necks) | "
          "amplitude / mean | thinnest thickness [mm] | failed mass [%] |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for p in profiles:
        whole = full_circle(p.plastic_strain, p.sector_deg)  # a sector model, unfolded
        n, a = dominant_mode(whole, max_mode=len(whole) // 4)
        print(f"| {p.t_s * 1e6:.1f} | {p.plastic_strain.mean():.3f} | "
              f"{p.plastic_strain.std() / p.plastic_strain.mean():.4f} | {n} | {a:.3f} | "
              f"{p.thickness_m.min() * 1e3:.2f} | {100 * p.failed_fraction.mean():.1f} |")
    png = args.png or f"{args.run_dir}/cap_necks.png"
    print(f"plot: {plot_profiles(profiles, png, title=args.run_dir)}")


if __name__ == "__main__":
    try:
        np.seterr(invalid="ignore")
        main()
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)

"""Where a cap run eroded, and where its fragments came from, by zones of the reference in-plane
radius r0 (``pyotm.cases.cap.zones``).

    python examples/cap_zones.py runs/cap

Prints the eroded mass fraction of each zone at every frame, and the fragments of at least
2, 10 and 100 points by the zone they came from (disk radius mean +- std, mm), and, between
consecutive frames, the effective plastic strain of the points that fail against that of the
intact points at the same reference radius (equal: a front of uniform failure, not necks), and
the strain path of each zone (hoop and meridional plastic strain and their ratio, the path of
the Marciniak-Kuczynski analysis, ``pyotm.material.necking``).
"""

import sys

import numpy as np

from pyotm.cases.cap.zones import (ZONE_EDGES_M, erosion_by_zone, failure_strain_by_frame,
                                   fragments_by_zone, reference_positions, strain_path_by_zone)
from pyotm.errors import UserError


def main(run_dir: str) -> None:
    x0 = reference_positions(run_dir)
    r0 = np.hypot(x0[:, 0], x0[:, 1])
    zones = [f"{a * 1e3:.0f}-{b * 1e3:.0f} mm" for a, b in zip(ZONE_EDGES_M[:-1], ZONE_EDGES_M[1:])]
    print("eroded mass fraction by zone of r0")
    print(f"{'t [us]':>7} {'cap':>6} " + " ".join(f"{z:>10}" for z in zones))
    for row in erosion_by_zone(run_dir, r0):
        print(f"{row['t_s'] * 1e6:7.2f} {row['eroded_mass_fraction']:6.1%} "
              + " ".join(f"{f:10.1%}" for f in row["zones"]))
    print("\nfragments by zone of origin: count, disk radius mean +- std [mm]")
    print(f"{'points':>7} " + " ".join(f"{z:>18}" for z in zones))
    for n, rows in fragments_by_zone(run_dir, r0).items():
        cells = [f"{r['fragments']:4d}, {r['disk_radius_mean_m'] * 1e3:5.2f} +- "
                 f"{r['disk_radius_std_m'] * 1e3:4.2f}" if r["fragments"] else f"{0:4d}"
                 for r in rows]
        print(f"{'>= ' + str(n):>7} " + " ".join(f"{c:>18}" for c in cells))
    print("\npoints failing between frames: their effective plastic strain at the first frame "
          "against the intact points of the same r0 range")
    print(f"{'t [us]':>13} {'failed':>7} {'r0 [mm]':>13} {'failing':>8} {'intact':>8}")
    for row in failure_strain_by_frame(run_dir, r0):
        low, high = row["r0_m"]
        print(f"{row['t0_s'] * 1e6:6.2f}-{row['t1_s'] * 1e6:6.2f} {row['n_failed']:7d} "
              f"{low * 1e3:6.1f}-{high * 1e3:6.1f} {row['failing_plastic_strain']:8.3f} "
              f"{row['intact_plastic_strain']:8.3f}")
    print("\nstrain path of the intact points by zone of r0: plastic log strain hoop / meridional "
          "(path ratio minor / major; 1 equibiaxial, 0 plane strain)")
    print(f"{'t [us]':>7} " + " ".join(f"{z:>18}" for z in zones))
    for row in strain_path_by_zone(run_dir, x0):
        cells = [f"{z['hoop']:.3f}/{z['meridional']:.3f} ({z['path_ratio']:.2f})"
                 if z["n_intact"] else "-" for z in row["zones"]]
        print(f"{row['t_s'] * 1e6:7.2f} " + " ".join(f"{c:>18}" for c in cells))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    try:
        np.seterr(invalid="ignore")
        main(sys.argv[1])
    except UserError as error:
        sys.exit(f"error: {error}")

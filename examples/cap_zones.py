"""Where a cap run eroded, and where its fragments came from, by zones of the reference in-plane
radius r0 (``pyotm.cases.cap_zones``).

    python examples/cap_zones.py runs/cap

Prints the eroded mass fraction of each zone at every frame, and the fragments of at least
2, 10 and 100 points by the zone they came from (disk radius mean +- std, mm).
"""

import sys

import numpy as np

from pyotm.cases.cap_zones import ZONE_EDGES_M, erosion_by_zone, fragments_by_zone, reference_radius
from pyotm.errors import UserError


def main(run_dir: str) -> None:
    r0 = reference_radius(run_dir)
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


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    try:
        np.seterr(invalid="ignore")
        main(sys.argv[1])
    except UserError as error:
        sys.exit(f"error: {error}")

"""Cost of the exposed-surface drive (pyotm.exposed_surface) on the cap presets: construction,
one update after the erosion mask changed (the products region by connected components and the
new loaded faces), and one call with an unchanged mask (the follower load alone). The mask
erodes every point within 0.6 R_l of the axis.

    python benchmarks/bench_drive.py [--presets default fine]
"""

import argparse
import time

import numpy as np

from pyotm.cases.cap.spherical_cap import CapGeometry


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", nargs="*", default=["default", "fine"])
    args = parser.parse_args()
    geometry = CapGeometry()
    print("| preset | material points | construction [s] | update after erosion [s] | "
          "call, mask unchanged [s] | loaded faces |")
    print("|---|---|---|---|---|---|")
    for preset in args.presets:
        disc = geometry.build(preset)
        start = time.perf_counter()
        drive = geometry.pressure_drive(disc)
        built = time.perf_counter() - start
        failed = np.hypot(*disc.material_points.x[:, :2].T) < 0.6 * geometry.in_plane_radius
        f = np.zeros_like(disc.nodes.x)
        times = []
        for _ in range(2):  # the first call sees a new mask, the second the same one
            start = time.perf_counter()
            drive.add_nodal_forces(1e-5, disc.nodes.x, f, failed)
            times.append(time.perf_counter() - start)
        print(f"| {preset} | {len(disc.tets)} | {built:.3f} | {times[0]:.3f} | {times[1]:.4f} | "
              f"{len(drive.facets)} |")


if __name__ == "__main__":
    main()

"""Time and count the spherical-cap meshes of every preset (pyotm.cases.cap.spherical_cap.PRESETS).

Usage: python benchmarks/bench_cap_mesh.py [preset ...]   (default: all presets)
Prints, per preset: wall time of the mesh (lattice, relaxation, extrusion) and of
from_tetrahedra, node / material-point / back-facet / witness counts, volume error against the
analytic shell volume, the tetrahedron shape measures, and the cost of one call of the drive's
FacetPressure.add_nodal_forces (called once per solver step).
"""

import sys
import time
import timeit

import numpy as np

from pyotm.cases.cap.spherical_cap import PRESETS, CapGeometry, tet_quality
from pyotm.discretisation import from_tetrahedra


def main(presets):
    geometry = CapGeometry()
    print("| preset | spacing [mm] | layers | nodes | material points | back facets | witness nodes "
          "| volume error | min / max dihedral [deg] | max aspect | mesh [s] | from_tetrahedra [s] | drive [ms/call] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in presets:
        spec = PRESETS[name]
        t0 = time.perf_counter()
        vertices, tets = geometry.mesh(spec["spacing"], spec["layers"])
        t1 = time.perf_counter()
        disc = from_tetrahedra(vertices, tets, 8000.0)
        t2 = time.perf_counter()
        q = tet_quality(disc.nodes.x, disc.tets)
        error = disc.material_points.volume.sum() / geometry.volume() - 1
        drive = geometry.pressure_drive(disc, "paper-literal")
        f = np.zeros_like(disc.nodes.x)
        calls = 20
        per_call = timeit.timeit(lambda: drive.add_nodal_forces(5e-6, disc.nodes.x, f),
                                 number=calls) / calls
        print(f"| {name} | {spec['spacing'] * 1e3:g} | {spec['layers']} | {len(disc.nodes):,} "
              f"| {len(disc.material_points):,} | {len(geometry.back_facets(disc)):,} "
              f"| {len(geometry.witness_nodes(disc)):,} | {error:+.2e} "
              f"| {q['min_dihedral_deg']:.1f} / {q['max_dihedral_deg']:.1f} "
              f"| {q['max_aspect_ratio']:.2f} | {t1 - t0:.1f} | {t2 - t1:.1f} "
              f"| {per_call * 1e3:.2f} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or list(PRESETS))

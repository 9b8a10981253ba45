"""Does the OTM discretisation carry a neck, and from how many layers through the thickness?
A 304L strip stretched in plane strain at a constant true rate, with a shallow thickness groove,
against the Marciniak–Kuczynski limit strain of the same law (``pyotm.material.necking``).

Specimen: a strip of length ``L`` (x, stretched), thickness ``t`` (z) and one cell across its
width (y, every node's y-velocity fixed: plane strain, the M-K path rho = 0), ``layers`` cells
through the thickness, the cap's presets' counts; both free faces are moved towards the
mid-plane by the groove, the thickness ``t (1 - a (1 + cos(2 pi (x - L/2) / L)) / 2)``: the
section is thinnest, by the fraction ``a``, at the centre, f0 = 1 - a. The nodes of the ends x = 0, L get the
prescribed x-velocities -+ v, v = rate L / 2, and the strip starts with the uniform velocity
field v_x = rate (x - L/2): every particle keeps its velocity in the uniform solution, which
needs no stress gradient (a constant true rate would: its accelerations rate^2 (x - L/2) need a
stress 1/2 rho rate^2 (L/2)^2 = 14 MPa, 2 %, higher at the ends, as large as the groove's effect).
The true rate falls as 1/L(t), to 0.55 rate at strain 0.6. No erosion.

The neck's strain is the mean log strain ln F_xx of the material points within L/40 of the
centre, the bulk's that of those within L/10 of an end (the thickest sections); the strip has
localised when the centre's strain grows 10 times as fast as the bulk's (the M-K rule), by
differences over time windows in which the bulk would strain 0.005 at the nominal rate;
the bulk strain then is compared with the M-K limit strain of a two-zone groove of the same f0.
The two are not the same problem (a smooth groove one strip long, L = 4 t here, with inertia,
against a long-wave two-zone groove without), so the question is the trend with the layers:
whether the localisation strain converges as the thickness is resolved, and at how many layers.

    python benchmarks/necking_strip.py [--layers 1 2 3 6] [--groove 0.02]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.material import Steel304L
from pyotm.material.necking import LOCALISED_RATIO, marciniak_kuczynski
from pyotm.solver import Problem, Simulation

THICKNESS_M = 3e-3
LENGTH_M = 12e-3
RATE = 1e4
#: windows in a row over which the centre must outrun the bulk (localisation_strain)
PERSISTENT_WINDOWS = 3


def strip(layers: int, groove: float, aspect: float = 1.0, inertia: float = 1.0,
          path_ratio: float = 0.0):
    """The strip with ``layers`` cells through the thickness, cells ``aspect`` times as long in
    x as they are thick. ``inertia`` scales the density and divides the specific heat by the
    same factor: the same law (the heating dT = beta dW^p / (rho0 c_v), the Mie-Gruneisen terms
    and the moduli keep rho0 c_v and rho0 c0^2), less inertia (0.01: the quasi-static limit of
    the same strip). ``path_ratio`` rho: every node's y-velocity is prescribed to
    rho rate (y - w/2), the strip's width stretching rho times as fast as its length at the
    start (0: plane strain; 1: equibiaxial), the same in the groove as in the bulk, as M-K's
    compatibility along the groove. Returns the problem, the mask of the end nodes and the cell
    length."""
    h = THICKNESS_M / layers
    nx = max(4, 2 * int(round(0.5 * LENGTH_M / (aspect * h))))
    vertices, tets = box_mesh((LENGTH_M, h, THICKNESS_M), (nx, 1, layers))
    x = vertices[:, 0]
    vertices[:, 2] = (vertices[:, 2] - 0.5 * THICKNESS_M) * (
        1.0 - groove * 0.5 * (1.0 + np.cos(2 * np.pi * (x - 0.5 * LENGTH_M) / LENGTH_M)))
    base = Steel304L()
    steel = Steel304L(density=base.density * inertia, c_v=base.c_v / inertia,
                      c0=base.c0 / math.sqrt(inertia))
    disc = from_tetrahedra(vertices, tets, steel.density)
    nodes, mp = disc.nodes, disc.material_points
    nodes.fixed[:, 1] = True                                   # the width's stretch
    nodes.v[:, 1] = path_ratio * RATE * (vertices[:, 1] - 0.5 * h)
    nodes.prescribed_velocity[:, 1] = nodes.v[:, 1]
    ends = (x == 0.0) | (x == LENGTH_M)
    nodes.fixed[ends, 0] = True
    nodes.v[:, 0] = RATE * (x - 0.5 * LENGTH_M)
    nodes.prescribed_velocity[ends, 0] = nodes.v[ends, 0]
    return Problem(nodes, mp, steel), ends, LENGTH_M / nx


def localisation_strain(time_s: np.ndarray, bulk: np.ndarray, centre: np.ndarray,
                        window: float = 0.005) -> float:
    """The bulk strain at the start of the first time window (the time the bulk takes to
    strain by ``window`` at the nominal rate, so that the stress waves of single steps average
    out) over which the centre strains LOCALISED_RATIO times as much as the bulk, the bulk
    possibly unloading, and at least half the window, and goes on doing so for
    PERSISTENT_WINDOWS windows (a neck runs away; a wave passes); NaN if it never does."""
    grid = np.arange(0.0, time_s[-1], window / RATE)
    if len(grid) < 2:
        return math.nan
    b, c = np.interp(grid, time_s, bulk), np.interp(grid, time_s, centre)
    db, dc = np.diff(b), np.diff(c)
    ok = (dc >= LOCALISED_RATIO * np.maximum(db, 0.0)) & (dc >= 0.5 * window)
    held = np.convolve(ok, np.ones(PERSISTENT_WINDOWS, dtype=int), "valid") == PERSISTENT_WINDOWS
    first = np.flatnonzero(held)
    return float(b[first[0]]) if len(first) else math.nan


def run(layers: int, groove: float, strain_max: float = 0.6, aspect: float = 1.0,
        inertia: float = 1.0, path_ratio: float = 0.0, runaway: float = 0.3,
        threads: int | None = None) -> dict:
    """One strip (``strip``) stretched until its bulk strain reaches ``strain_max`` or its
    centre's exceeds the bulk's by ``runaway``; the history and the localisation strain."""
    problem, ends, hx = strip(layers, groove, aspect, inertia, path_ratio)
    x0 = problem.material_points.x[:, 0].copy()
    centre = np.abs(x0 - 0.5 * LENGTH_M) < max(LENGTH_M / 40, hx)
    bulk = np.minimum(x0, LENGTH_M - x0) < LENGTH_M / 10
    sim = Simulation(problem, threads=threads)
    start = time.perf_counter()
    history = []
    while True:
        sim.step()
        log_fxx = np.log(sim.material_points.F[:, 0, 0])
        e_bulk, e_centre = log_fxx[bulk].mean(), log_fxx[centre].mean()
        history.append((sim.time, e_bulk, e_centre))
        if e_bulk >= strain_max or e_centre - e_bulk >= runaway:
            break
    history = np.array(history)
    limit = localisation_strain(history[:, 0], history[:, 1], history[:, 2])
    return {"layers": layers, "groove": groove, "aspect": aspect, "inertia": inertia,
            "points": len(problem.material_points), "steps": sim.step_count,
            "wall_s": time.perf_counter() - start, "limit_strain": limit,
            "bulk_strain_end": history[-1][1], "centre_strain_end": history[-1][2],
            "history": history}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layers", type=int, nargs="+", default=[2, 3, 4, 6, 12],
                        help="cells through the thickness (the cap: 2 / 3 / 4 at default / fine "
                             "/ paper)")
    parser.add_argument("--groove", type=float, default=0.02)
    parser.add_argument("--aspect", type=float, nargs="+", default=[1.0],
                        help="cell length in x over cell thickness, one per --layers or one "
                             "for all (the cap: 2 / 1.5 / 1.25)")
    parser.add_argument("--inertia", type=float, default=1.0,
                        help="density scale (specific heat divided by it): 0.01 quasi-static")
    parser.add_argument("--path-ratio", type=float, default=0.0,
                        help="the width's stretch rate over the length's (0 plane strain, 1 "
                             "equibiaxial)")
    parser.add_argument("--strain-max", type=float, default=0.6)
    parser.add_argument("--runaway", type=float, default=0.3,
                        help="stop when the centre's strain exceeds the bulk's by this much")
    parser.add_argument("--threads", type=int)
    args = parser.parse_args()
    mk = marciniak_kuczynski(Steel304L(), RATE, 1.5, 1.0 - args.groove,
                             path_ratio=args.path_ratio, steps=1500)
    print(f"M-K, path ratio {args.path_ratio}, {RATE:.0e} 1/s, f0 = {1 - args.groove}: "
          f"limit strain {mk.limit_strain:.3f}")
    print(f"{'layers':>6} {'aspect':>6} {'points':>7} {'steps':>6} {'wall [s]':>8} "
          f"{'localised at':>12} {'bulk / centre at the end':>24}")
    aspects = args.aspect * len(args.layers) if len(args.aspect) == 1 else args.aspect
    for layers, aspect in zip(args.layers, aspects):
        r = run(layers, args.groove, args.strain_max, aspect=aspect, inertia=args.inertia,
                path_ratio=args.path_ratio, runaway=args.runaway, threads=args.threads)
        print(f"{layers:6d} {aspect:6.2f} {r['points']:7d} {r['steps']:6d} {r['wall_s']:8.1f} "
              f"{r['limit_strain']:12.3f} {r['bulk_strain_end']:11.3f} / "
              f"{r['centre_strain_end']:.3f}", flush=True)


if __name__ == "__main__":
    main()

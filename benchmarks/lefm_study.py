"""Crack initiation in a pre-cracked strip against LEFM (Griffith): eigenerosion, eqs. (3)-(5).

Specimen (docs/eigenerosion_verification.md): a long strip of height ``2 H`` (plane strain: a slab
of ``nz`` cells whose nodes have their out-of-plane velocity fixed to zero), with a
pre-crack on its mid-plane from the free left end ``x = 0`` to the tip ``x = a`` — a band of
``band`` cell layers of material points set failed at t = 0. Its top and bottom edges are grips:
their nodes move with the prescribed velocity ``(0, +-v(t), 0)``; the right end has ``v_x = 0``.
Far ahead of the tip the strip is in uniaxial strain ``e = Delta / H`` (``Delta``: grip
displacement), behind it the two arms translate without strain, so the J-integral over a
contour through those two regions gives the exact LEFM energy-release rate, independent of the
crack length and of the tip field (Rice 1968):

    G = 2 H W(e),   W(e) = mu/2 ((1+e)^2 - 1) - mu ln(1+e) + lambda/2 ln(1+e)^2  (Neo-Hookean),

(``G = (lambda + 2 mu) e^2 H`` for small e) and K_I = sqrt(E' G), E' = E / (1 - nu^2). The crack
must start to grow when ``G = G_c``, i.e. K_I = K_Ic = sqrt(E' G_c).

The grips are opened with a smooth velocity ramp over two periods ``T1 = 4 H / c`` of the
fundamental mode of the strip, then at constant velocity, slowly enough (the LEFM load is reached
after ``periods_to_critical`` periods) that the response is quasi-static.

Before the first new failure the solver state does not depend on the erosion constants, so one
run gives the first-failure load for every (epsilon, C): a ``FailureProbe`` evaluates eq. (3) for
several epsilons on every step's state and records the largest ``G / C`` over the intact points;
the first failure for a given C is the first step where ``C max(G / C) >= G_c``
(tests/test_fracture_solver.py checks this against a run with a real ``Eigenerosion``).

Run:  python benchmarks/lefm_study.py [--quick]   (writes benchmarks/results/fracture.md)
"""

from __future__ import annotations

import argparse
import math
import platform
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.erosion import C_UNIFORM_STRAIN, EpsilonNeighbours, energy_release_rate
from pyotm.material import NeoHookean
from pyotm.solver import Problem, Simulation

STEEL = NeoHookean(E=200e9, nu=0.3, density=8000.0)
#: the LEFM-derived constant of eq. (3) in 3-D, 64 (1 - nu) / (3 (5 - 8 nu)) (docs/eigenerosion.md)
C_LEFM_3D = 64 * (1 - STEEL.nu) / (3 * (5 - 8 * STEEL.nu))


def uniaxial_strain_energy(material: NeoHookean, e: float) -> float:
    """Neo-Hookean W [J/m^3] at F = diag(1, 1 + e, 1)."""
    mu, lam = material.shear_modulus, material.lame_lambda
    return 0.5 * mu * ((1 + e) ** 2 - 1) - mu * math.log1p(e) + 0.5 * lam * math.log1p(e) ** 2


@dataclass
class Strip:
    """The pre-cracked strip (module docstring). Lengths in m; ``n`` cells per half-height H."""

    n: int
    H: float = 0.01
    crack_over_H: float = 2.0
    ligament_over_H: float = 3.0
    nz: int = 2
    band: int = 3
    critical_strain: float = 1e-3   # far-field strain e at which G = G_c (sets G_c)
    periods_to_critical: float = 5.0
    material: NeoHookean = STEEL

    @property
    def cells_across(self) -> int:
        """Cell layers across the height 2 H: odd for an odd band, so the band straddles y = 0."""
        return 2 * self.n + self.band % 2

    @property
    def h(self) -> float:
        return 2 * self.H / self.cells_across

    @property
    def crack_length(self) -> float:
        return self.crack_over_H * self.H

    @property
    def critical_energy_release_rate(self) -> float:
        """G_c [J/m^2] of the specimen: the LEFM G at the far-field strain ``critical_strain``."""
        return self.energy_release_rate(self.critical_strain)

    def energy_release_rate(self, e: float) -> float:
        """LEFM G [J/m^2] at far-field strain e = Delta / H: 2 H W(e) (J-integral)."""
        return 2 * self.H * uniaxial_strain_energy(self.material, e)

    @property
    def period(self) -> float:
        """T1 = 4 H / c [s], the fundamental period of the strip between fixed grips."""
        return 4 * self.H / self.material.wave_speed({})

    @property
    def grip_velocity(self) -> float:
        """Final grip speed [m/s]: the critical opening is reached after ``periods_to_critical``."""
        # displacement of the ramp s(t) = t/Tr - sin(2 pi t/Tr)/(2 pi) over Tr: v Tr / 2
        ramp = self.ramp_time
        return self.critical_strain * self.H / (self.periods_to_critical * self.period - 0.5 * ramp)

    @property
    def ramp_time(self) -> float:
        return 2 * self.period

    def velocity(self, t: float) -> float:
        s = min(t / self.ramp_time, 1.0)
        return self.grip_velocity * (s - math.sin(2 * math.pi * s) / (2 * math.pi) if s < 1 else 1.0)

    def build(self, erosion=None, threads: int = 1, permutation=None) -> Simulation:
        """The Simulation, pre-crack failed; ``permutation`` reorders the material points."""
        h = self.h
        cells = (round((self.crack_over_H + self.ligament_over_H) * self.H / h), self.cells_across, self.nz)
        lengths = (cells[0] * h, 2 * self.H, self.nz * h)
        vertices, tets = box_mesh(lengths, cells)
        vertices[:, 1] -= self.H
        if permutation is not None:
            tets = tets[permutation]
        d = from_tetrahedra(vertices, tets, density=self.material.density)
        nodes, mp = d.nodes, d.material_points
        X = nodes.x
        top, bottom = np.isclose(X[:, 1], self.H), np.isclose(X[:, 1], -self.H)
        nodes.fixed[top | bottom] = True
        nodes.fixed[:, 2] = True
        nodes.fixed[np.isclose(X[:, 0], lengths[0]), 0] = True
        self._top, self._bottom = top, bottom
        mp.failed[:] = (mp.x[:, 0] < self.crack_length) & (np.abs(mp.x[:, 1]) < 0.5 * self.band * h)
        return Simulation(Problem(nodes, mp, self.material, erosion=erosion), threads=threads)

    def set_grips(self, sim: Simulation, dt: float) -> None:
        """Grip velocities for the step from ``sim.time`` to ``sim.time + dt`` (midpoint value)."""
        v = self.velocity(sim.time + 0.5 * dt)
        sim.nodes.prescribed_velocity[self._top, 1] = v
        sim.nodes.prescribed_velocity[self._bottom, 1] = -v

    def far_field_strain(self, sim: Simulation) -> float:
        """e = Delta / H from the grip displacement."""
        return float(np.mean(sim.nodes.x[self._top, 1]) - self.H) / self.H

    def slice_energy_release_rate(self, sim: Simulation) -> float:
        """J-integral estimate [J/m^2]: strain energy per unit crack-front length and unit length
        of a slice H long, 1.5 H to 2.5 H ahead of the tip, less that of a slice 0.5 H to 1.5 H
        behind it (exactly the LEFM G when the slices hold the far fields)."""
        mp, a, H = sim.material_points, self.crack_length, self.H
        x = mp.x[:, 0]
        u = mp.volume0 * mp.energy_density
        ahead = np.sum(u[(x > a + 1.5 * H) & (x < a + 2.5 * H)])
        behind = np.sum(u[(x > a - 1.5 * H) & (x < a - 0.5 * H)])
        return float(ahead - behind) / (H * self.nz * self.h)

    def advance(self, sim: Simulation) -> float:
        dt = sim.stable_time_step()
        self.set_grips(sim, dt)
        return sim.step(dt)


class FailureProbe:
    """Stands in for the erosion of a Problem: evaluates eq. (3) with C = 1 for several epsilons
    on the state of every step, and records per epsilon the largest G / C over the intact points
    and where it is. Fails nothing (the state before the first new failure is the same for every
    C and epsilon)."""

    def __init__(self, epsilons):
        self.epsilons = list(epsilons)
        self.lists = [EpsilonNeighbours(eps, 0.3 * eps) for eps in self.epsilons]
        self.history = []   # per step: (max G/C per epsilon, argmax per epsilon)

    def update(self, material_points, threads=None) -> np.ndarray:
        mp = material_points
        peaks, where = [], []
        for eps, nb in zip(self.epsilons, self.lists):
            g = energy_release_rate(mp.x, mp.mass, mp.energy_density, mp.failed,
                                    *nb.update(mp.x), 1.0, eps, threads)
            p = int(np.argmax(g))
            peaks.append(g[p])
            where.append(p)
        self.history.append((np.array(peaks), np.array(where)))
        return np.zeros(0, dtype=np.intp)


def run_probe(strip: Strip, epsilons_over_h, constants, threads: int = 1, max_load: float = 3.0):
    """One run of ``strip`` with a FailureProbe; returns one row per (epsilon/h, C) with the
    far-field strain and LEFM K_I / K_Ic at the first failure and where it occurred."""
    probe = FailureProbe([r * strip.h for r in epsilons_over_h])
    sim = strip.build(erosion=probe, threads=threads)
    Gc = strip.critical_energy_release_rate
    strains, g_slices = [], []
    start = time.perf_counter()
    pending = {(r, C) for r in epsilons_over_h for C in constants}
    first = {}
    while pending and strip.far_field_strain(sim) < max_load * strip.critical_strain:
        strip.advance(sim)
        strains.append(strip.far_field_strain(sim))
        g_slices.append(strip.slice_energy_release_rate(sim))
        peaks, where = probe.history[-1]
        for key in list(pending):
            i = epsilons_over_h.index(key[0])
            if key[1] * peaks[i] >= Gc:
                first[key] = (len(strains) - 1, int(where[i]))
                pending.discard(key)
    wall = time.perf_counter() - start
    mp = sim.material_points
    rows = []
    for (r, C), (k, p) in sorted(first.items()):
        e = strains[k]
        rows.append(dict(n=strip.n, H_over_h=strip.H / strip.h, band=strip.band, periods=strip.periods_to_critical, h=strip.h, eps_over_h=r, C=C, strain=e,
                         K_ratio=math.sqrt(strip.energy_release_rate(e) / Gc),
                         x_tip=(mp.x[p, 0] - strip.crack_length) / strip.h,
                         y_tip=mp.x[p, 1] / strip.h, J_over_G=g_slices[k] / strip.energy_release_rate(e)))
    return rows, dict(points=len(mp), steps=sim.step_count, wall=wall, unreached=sorted(pending))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarse resolutions only")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--cap-rule", action="store_true",
                        help="the cap's ball rule: eps / s = sqrt(L / s) of its default, fine and "
                             "paper presets (s: material-point spacing), C_UNIFORM_STRAIN and the "
                             "LEFM C, at H = 4, 6, 8 h; writes results/fracture_cap_rule.md")
    args = parser.parse_args()
    epsilons = [1.2, 2.0, 3.0]
    constants = [4.0 / 3.0, C_LEFM_3D]
    name = "fracture.md"
    if args.cap_rule:
        strips = [Strip(4), Strip(6), Strip(8)]
        s_over_h = material_point_spacing_over_cell(strips[0])
        # eps / s of the cap at default, fine, paper (docs/eigenerosion.md, "C and epsilon")
        epsilons = [round(r * s_over_h, 3) for r in (1.900, 2.590, 3.170)]
        constants = [C_UNIFORM_STRAIN, C_LEFM_3D]
        name = "fracture_cap_rule.md"
    elif args.quick:
        strips = [Strip(2), Strip(4)]
    else:   # refinement at band = 3; the pre-crack width and the loading rate at H = 8 h
        strips = [Strip(n) for n in (2, 4, 6, 8, 12)] + [Strip(8, band=2), Strip(8, band=4),
                                                          Strip(8, periods_to_critical=10.0)]
    rows, runs = [], []
    for strip in strips:
        r, info = run_probe(strip, epsilons, constants, threads=args.threads)
        rows += r
        runs.append((strip, info))
        print(strip, info, flush=True)
        for row in r:
            print("   ", {k: round(float(v), 4) for k, v in row.items()}, flush=True)
    write_table(rows, runs, name)


def material_point_spacing_over_cell(strip: Strip) -> float:
    """Mean nearest-neighbour distance of the strip's material points over its cell size h."""
    from scipy.spatial import cKDTree
    x = strip.build().material_points.x
    return float(np.mean(cKDTree(x).query(x, k=2)[0][:, 1])) / strip.h


def write_table(rows, runs, name="fracture.md"):
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    lines = ["| H/h | band | T_c/T1 | eps/h | C | K_I/K_Ic at first failure | error | failed point (x - a, y)/h | J/G |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        lines.append(f"| {row['H_over_h']:.1f} | {row['band']} | {row['periods']:.0f} | {row['eps_over_h']:.1f} | "
                     f"{row['C']:.3f} | {row['K_ratio']:.3f} | {100 * (row['K_ratio'] - 1):+.1f}% | "
                     f"({row['x_tip']:+.2f}, {row['y_tip']:+.2f}) | {row['J_over_G']:.3f} |")
    cost = [f"- H/h = {s.H / s.h:.1f}, band {s.band}, T_c = {s.periods_to_critical:.0f} T1: {info['points']} "
            f"material points, {info['steps']} steps, {info['wall']:.0f} s"
            + (f" (never failed: {info['unreached']})" if info["unreached"] else "") for s, info in runs]
    nproc = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
    text = "\n".join([
        "# Eigenerosion fracture: solver-level verification (benchmarks/lefm_study.py)", "",
        f"Machine: `nproc` = {nproc}, {cpu_model()}; commit {commit}. Two cores shared with other "
        "agents: wall times are noisy.", "",
        "Pre-cracked strip, first-failure load against LEFM (docs/eigenerosion_verification.md). "
        "H/h: half-height over cell size; band: pre-crack width in cells; T_c/T1: time to the LEFM load "
        "in fundamental periods; J/G: slice J-integral estimate over the LEFM G at that load.", "",
        *lines, "", "Cost (1 thread):", *cost, ""])
    path = Path(__file__).parent / "results" / name
    path.write_text(text)
    print(text)


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


if __name__ == "__main__":
    main()

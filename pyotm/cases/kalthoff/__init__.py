"""The Kalthoff–Winkler plate (``pyotm run kalthoff``): a double-notched maraging-steel plate
struck on its edge between the notches at 16.5 m/s; the crack leaves each notch tip at about 70°
to it (Kalthoff & Winkler 1988; Kalthoff 2000). Brittle eigenerosion (Pandolfi & Ortiz 2012).

Model: the half plate above the symmetry plane y = 0 (its nodes keep zero normal velocity),
100 mm x 100 mm, one notch from the struck edge x = 0 along y = 25 mm to x = 50 mm; the nodes of
the struck edge below the notch (0 <= y < 25 mm) move at v0 along +x from t = 0 (the projectile,
far heavier than the plate's struck part, is not modelled). A thin plate: one layer of cubic
cells (thickness = in-plane spacing h), its faces free. Mesh: the box of ``n x n x 1`` cells, 6
Kuhn tetrahedra (one material point each) per cell, n = 2 mod 4 so that the notch line is the
middle of a row of cells; the notch is that row's material points for x < 50 mm, failed at
t = 0 (an eroded notch one cell wide). Material: the elastic Neo-Hookean solid (E = 190 GPa,
nu = 0.3, rho = 8000 kg/m^3) whose eigenerosion energy is the tensile part of its W
(``erosion_energy = "tensile"``: compression releases nothing; docs/eigenerosion.md). Fracture
(``[erosion]``): eigenerosion with G_c = 22,130 N/m, the LEFM constant C = 5.744 and
eps = 3 x the material-point spacing (a ball of about 20 points at every resolution).
"""

from __future__ import annotations


import numpy as np

from ...discretisation import box_mesh, from_tetrahedra
from ...erosion import C_3D
from ...errors import UserError
from ..base import Case, CaseDefinition, register, user_errors

#: maraging steel 18Ni(300) of the experiment, as used by the simulations of the test (SI units)
MARAGING_STEEL = {"E": 190e9, "nu": 0.3, "density": 8000.0}
#: the W eigenerosion reads: the tensile part (``"total"``: all of W, compression included)
EROSION_ENERGY = "tensile"
#: eps over the material-point spacing (mean nearest-neighbour distance): on the Kuhn lattice of
#: the mesh the ball then holds 20 points on average at every preset (docs/cases.md)
EPSILON_OVER_SPACING = 3.0
#: its fracture energy [N/m]
G_C = 22130.0

#: named resolutions: cells along each 100 mm edge (2 mod 4); docs/cases.md has their cost
PRESETS = {"tiny": {"cells": 18}, "default": {"cells": 34}, "fine": {"cells": 66}}

DEFAULTS = {
    "resolution": {"preset": "default", "cells": None},
    "geometry": {"size_m": 0.1, "notch_length_m": 0.05, "notch_offset_m": 0.025},
    "impact": {"velocity_m_per_s": 16.5},
    "material": {**MARAGING_STEEL, "erosion_energy": EROSION_ENERGY},
    "erosion": {"G_c_N_per_m": G_C, "C": C_3D, "epsilon_over_spacing": EPSILON_OVER_SPACING},
    "run": {"t_end_s": 90e-6},
}
TYPES = {"cells": int}

#: the experiment (Kalthoff & Winkler 1988) and the eigenerosion simulations; docs/cases.md
#: says which could be checked
REFERENCE = {"crack_angle_deg": 70.0, "crack_angle_source": "Kalthoff & Winkler (1988)",
             "crack_initiation_time_us": 26.0,
             "crack_initiation_time_source": "eigenerosion literature (Pandolfi & Ortiz 2012 as "
                                             "cited by the issue; not checked here)"}


def validate(config: dict) -> None:
    from ...config import check

    check(config, "resolution", "preset", lambda v: v in PRESETS, f"one of {', '.join(PRESETS)}")
    check(config, "resolution", "cells", lambda v: v >= 6 and v % 4 == 2,
          "an integer >= 6 with cells % 4 == 2 (the notch in the middle of a row of cells)")
    g = config["geometry"]
    check(config, "geometry", "size_m", lambda v: v > 0, "> 0 m")
    check(config, "geometry", "notch_length_m", lambda v: 0 < v < g["size_m"],
          f"in (0, size_m = {g['size_m']!r}) m")
    check(config, "geometry", "notch_offset_m", lambda v: v == 0.25 * g["size_m"],
          f"size_m / 4 = {0.25 * g['size_m']!r} m (the mesh puts the notch there)")
    check(config, "impact", "velocity_m_per_s", lambda v: v > 0, "> 0 m/s")
    for key in ("G_c_N_per_m", "C", "epsilon_over_spacing"):
        check(config, "erosion", key, lambda v: v > 0, "> 0")


def cells(config: dict) -> int:
    res = config["resolution"]
    return int(res["cells"] if res["cells"] is not None else PRESETS[res["preset"]]["cells"])


def build(config: dict) -> Case:
    """The Kalthoff–Winkler :class:`~pyotm.cases.base.Case` of a validated configuration."""
    from ...erosion import Eigenerosion
    from ...material import NeoHookean
    from ...solver import Problem
    from ..cap.problem import material_point_spacing, points_per_ball
    from ...observers import ErosionFractions
    from .observers import CrackPath

    g, ero = config["geometry"], config["erosion"]
    mat = config["material"]
    keys = (*MARAGING_STEEL, "erosion_energy")
    if set(mat) != set(keys):
        raise UserError(f"[material] of this case takes exactly {', '.join(keys)} "
                        f"(the Neo-Hookean solid); got {', '.join(mat)}")
    material = user_errors("material", lambda: NeoHookean(**mat))
    n = cells(config)
    size = g["size_m"]
    h = size / n
    disc = from_tetrahedra(*box_mesh((size, size, h), (n, n, 1)), density=material.density)
    nodes, mp = disc.nodes, disc.material_points
    y_notch, notch_end = g["notch_offset_m"], g["notch_length_m"]
    notch = (np.abs(mp.x[:, 1] - y_notch) < 0.5 * h) & (mp.x[:, 0] < notch_end)
    mp.failed[notch] = True
    struck = (nodes.x[:, 0] == 0.0) & (nodes.x[:, 1] < y_notch)
    nodes.fixed[struck, 0] = True
    nodes.prescribed_velocity[struck, 0] = config["impact"]["velocity_m_per_s"]
    nodes.v[struck, 0] = config["impact"]["velocity_m_per_s"]
    nodes.fixed[nodes.x[:, 1] == 0.0, 1] = True  # symmetry plane y = 0
    spacing = material_point_spacing(mp.x)
    erosion = user_errors("erosion", lambda: Eigenerosion(
        ero["G_c_N_per_m"], ero["C"], epsilon=ero["epsilon_over_spacing"] * spacing))
    problem = user_errors("solver", lambda: Problem(nodes, mp, material, erosion=erosion,
                                                    **config["solver"]))
    tip = np.array([notch_end, y_notch])
    parameters = {"material": {"model": "NeoHookean", **mat}, "spacing_m": h,
                  "thickness_m": h, "material_point_spacing_m": spacing,
                  "epsilon_m": erosion.epsilon, "C": erosion.C,
                  "G_c_N_per_m": erosion.critical_energy_release_rate,
                  "points_per_ball": points_per_ball(mp.x, erosion.epsilon),
                  "notch_points": int(notch.sum()), "struck_nodes": int(struck.sum()),
                  "model": "half plate y >= 0 with the symmetry plane y = 0, one layer thick; "
                           "energies.csv is the half's, and its drive work leaves out the "
                           "work of the prescribed struck edge"}
    return Case(name="kalthoff", problem=problem,
                observers=[ErosionFractions(), CrackPath(tip, size, h, mp.x[notch, :2],
                                                         link=erosion.epsilon)],
                reference=REFERENCE, parameters=parameters)


def estimate_size(config: dict) -> tuple[int, int]:
    n = cells(config)
    return 2 * (n + 1) ** 2, 6 * n * n


def describe_resolution(config: dict) -> str:
    return f"{cells(config)} x {cells(config)} cells"


def headline(summary: dict) -> str:
    t, angle = summary["crack_initiation_time_us"], summary["crack_angle_deg"]
    if t is None:
        return "no crack from the notch tip"
    if angle is None:
        return f"crack from {t:.1f} µs, too short for an angle"
    return (f"crack from {t:.1f} µs at {angle:.0f}° to the notch, "
            f"{summary['crack_length_mm']:.0f} mm long")


KALTHOFF = register(CaseDefinition(
    name="kalthoff",
    description="Kalthoff-Winkler plate: edge impact at 16.5 m/s, brittle eigenerosion: crack "
                "initiation time and angle (experiment: about 70 degrees)",
    defaults=DEFAULTS, types=TYPES, validate=validate, build=build,
    outputs=("erosion.csv", "crack.csv", "crack_path.png"),
    headline=headline, estimate_size=estimate_size, describe_resolution=describe_resolution))

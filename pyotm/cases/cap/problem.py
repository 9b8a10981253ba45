"""The Campbell spherical-cap fragmentation case (paper §3-4) assembled from a configuration.

Geometry and the drive come from :mod:`pyotm.cases.cap.spherical_cap` and :mod:`pyotm.drive`, the
material is :class:`pyotm.material.Steel304L`, fracture is :class:`pyotm.erosion.Eigenerosion`.
Seizing contact between fragments needs nothing here: nodes shared by fragments that touch
cancel their relative momentum (paper §2).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ...drive import CALIBRATED_C, CALIBRATED_C_FITTED_AT, audit_drive
from ...erosion import Eigenerosion, epsilon_geometric_mean
from ...errors import UserError
from ...material import Steel304L
from ...material.steel import PARAMETERS as MATERIAL_PARAMETERS
from ...solver import Problem
from ...imperfection import ThicknessImperfection
from ...observers import ErosionFractions
from ..base import Case
from .observers import Fragments, WitnessVelocity
from .spherical_cap import CapGeometry

#: Campbell et al. (2007), as quoted by the paper and shared/design/VALIDATION.md (SI units).
REFERENCE = {
    "terminal_velocity_m_per_s": 1800.0,
    "fragment_radius_mean_m": 6.95e-3,
    "fragment_radius_std_m": 2.47e-3,
    "paper_fragment_radius_mean_m": 6.36e-3,
    "paper_fragment_radius_std_m": 2.01e-3,
    "paper_eroded_mass_fraction": 0.40,
}


def cap_drive_parameters(config: dict) -> tuple[float | None, str | None]:
    """(c, where it came from) of the cap's drive for a validated configuration: a given
    ``[drive] c`` ("given"), the one fitted c of the calibrated mode for every resolution
    (``CALIBRATED_C``, fitted at ``CALIBRATED_C_FITTED_AT``), or None for the printed c."""
    if "c" in config["drive"]:
        return config["drive"]["c"], "given"
    if config["drive"]["mode"] == "calibrated":
        return CALIBRATED_C, CALIBRATED_C_FITTED_AT
    return None, None


def material_point_spacing(x: np.ndarray) -> float:
    """Mean distance from a material point to its nearest neighbour [m]."""
    return float(np.mean(cKDTree(x).query(x, k=2)[0][:, 1]))


def points_per_ball(x: np.ndarray, epsilon: float) -> float:
    """Mean number of material points (itself included) in a ball of radius ``epsilon``."""
    return float(np.mean(cKDTree(x).query_ball_point(x, epsilon, return_length=True)))


def cap_imperfection(geometry: dict) -> ThicknessImperfection | None:
    """The thickness imperfection of a validated ``[geometry]`` table, or None when its RMS is
    zero. Its band defaults to [2 t, R_l]: from the shortest wavelength a neck of a shell of
    thickness t can have (its width is of the order of t) to the cap itself."""
    if geometry["thickness_imperfection_rms"] == 0:
        return None
    low = geometry["imperfection_wavelength_min_m"] or 2.0 * geometry["thickness_m"]
    high = geometry["imperfection_wavelength_max_m"] or geometry["in_plane_radius_m"]
    return ThicknessImperfection(geometry["thickness_imperfection_rms"], low, high,
                                 seed=geometry["imperfection_seed"])


def _user(section: str, build):
    """Run ``build``; a ValueError (bad parameter) becomes a UserError naming the section."""
    try:
        return build()
    except ValueError as error:
        raise UserError(f"[{section}] {error}") from None


def build(config: dict) -> Case:
    """The cap :class:`~pyotm.cases.base.Case` of a validated configuration (``pyotm.config``)."""
    g, res, ero, sol = config["geometry"], config["resolution"], config["erosion"], config["solver"]
    geometry = _user("geometry", lambda: CapGeometry(
        radius_of_curvature=g["radius_of_curvature_m"], in_plane_radius=g["in_plane_radius_m"],
        thickness=g["thickness_m"], surface=g["surface"], imperfection=cap_imperfection(g),
        sector_deg=float(g["sector_deg"])))
    material = _user("material", lambda: Steel304L(**config["material"]))
    preset = None if res["spacing_m"] is not None and res["layers"] is not None else res["preset"]
    disc = _user("resolution", lambda: geometry.build(preset, spacing=res["spacing_m"],
                                                      layers=res["layers"], density=material.density))
    drive_parameters = {k: v for k, v in config["drive"].items() if k != "mode"}
    c, c_fitted_at = cap_drive_parameters(config)
    if c is not None:
        drive_parameters["c"] = c
    drive = _user("drive", lambda: geometry.pressure_drive(disc, config["drive"]["mode"],
                                                           **drive_parameters))
    spacing = material_point_spacing(disc.material_points.x)
    erosion = None
    if ero["enabled"]:
        length = ero["macroscopic_length_m"] or geometry.thickness
        if ero["epsilon_rule"] == "geometric-mean":
            epsilon = _user("erosion", lambda: epsilon_geometric_mean(spacing, length))
        else:
            epsilon = ero["epsilon_over_spacing"] * spacing
        erosion = _user("erosion", lambda: Eigenerosion(material.G_c, ero["C"], epsilon=epsilon))
    problem = _user("solver", lambda: Problem(disc.nodes, disc.material_points, material,
                                              tractions=[drive], erosion=erosion,
                                              constraints=geometry.symmetry_planes(disc), **sol))
    audit = audit_drive(drive, disc.nodes.x, material.density, geometry.thickness,
                        t_end=config["run"]["t_end_s"])
    parameters = {
        "material": {**{name: getattr(material, name) for name in MATERIAL_PARAMETERS},
                     "erosion_energy": material.erosion_energy},
        "drive": {"mode": config["drive"]["mode"],
                  "surface": config["drive"]["surface"], "c_fitted_at": c_fitted_at,
                  **vars(drive.law)},
        "erosion": None if erosion is None else {"C": erosion.C, "epsilon_m": erosion.epsilon,
                                                 "epsilon_rule": ero["epsilon_rule"],
                                                 "points_per_ball_mean": points_per_ball(
                                                     disc.material_points.x, erosion.epsilon),
                                                 "G_c_N_per_m": erosion.critical_energy_release_rate},
        "imperfection": None if geometry.imperfection is None else {
            "thickness_rms": geometry.imperfection.rms,
            "wavelength_min_m": geometry.imperfection.wavelength_min,
            "wavelength_max_m": geometry.imperfection.wavelength_max,
            "seed": geometry.imperfection.seed, "modes": geometry.imperfection.modes},
        "sector_deg": geometry.sector_deg,
        "material_point_spacing_m": spacing,
        "mesh_volume_m3": float(disc.material_points.volume0.sum()),
        "analytic_volume_m3": geometry.volume(),
        "drive_audit": {"total_impulse_N_s": audit.total_impulse,
                        "rigid_impulse_kinetic_energy_J": audit.kinetic_energy,
                        "energy_ratio_to_explosive": audit.energy_ratio,
                        "exceeds_explosive_energy": audit.exceeds_explosive_energy},
    }
    observers = [WitnessVelocity(geometry.witness_nodes(disc), np.array([0.0, 0.0, 1.0])),
                 Fragments(), ErosionFractions()]
    return Case(name="cap", problem=problem, observers=observers, reference=REFERENCE,
                parameters=parameters, summary={"explosive_energy_J": audit.explosive_energy})

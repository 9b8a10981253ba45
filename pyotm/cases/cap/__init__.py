"""The cap case: the Campbell et al. (2007) explosively driven 304L spherical cap of Li,
Pandolfi & Ortiz (2014), §3-4 (``pyotm run cap``).

Its geometry and mesh are :mod:`pyotm.cases.cap.spherical_cap`, the build from a configuration
:mod:`pyotm.cases.cap.problem`, its observers (witness velocity, eq. 14; fragments, §4)
:mod:`pyotm.cases.cap.observers`; docs/cap_case.md says where its results stand.
"""

from __future__ import annotations

import math

from ...erosion import C_UNIFORM_STRAIN
from ..base import EROSION_TYPES, CaseDefinition, erosion_defaults, register, validate_erosion

DEFAULTS = {
    "resolution": {"preset": "default", "spacing_m": None, "layers": None},
    "geometry": {"radius_of_curvature_m": 0.200, "in_plane_radius_m": 0.092, "thickness_m": 0.003,
                 "surface": "mid", "thickness_imperfection_rms": 0.0,
                 "imperfection_wavelength_min_m": None, "imperfection_wavelength_max_m": None,
                 "imperfection_seed": 0, "sector_deg": 360.0},
    "drive": {"mode": "calibrated", "surface": "exposed"},
    "erosion": erosion_defaults(C_UNIFORM_STRAIN),
    "run": {"t_end_s": 40e-6},
}
TYPES = {"spacing_m": float, "layers": int, "imperfection_wavelength_min_m": float,
         "imperfection_wavelength_max_m": float, **EROSION_TYPES}


def validate(config: dict) -> None:
    from ...config import check
    from .spherical_cap import PRESETS

    check(config, "resolution", "preset", lambda v: v in PRESETS, f"one of {', '.join(PRESETS)}")
    check(config, "resolution", "spacing_m", lambda v: v > 0, "> 0 m")
    check(config, "resolution", "layers", lambda v: v >= 1, "an integer >= 1")
    from .spherical_cap import SECTORS_DEG

    for key in ("radius_of_curvature_m", "in_plane_radius_m", "thickness_m"):
        check(config, "geometry", key, lambda v: v > 0, "> 0 m")
    check(config, "geometry", "thickness_imperfection_rms", lambda v: 0 <= v < 0.2, "in [0, 0.2)")
    for key in ("imperfection_wavelength_min_m", "imperfection_wavelength_max_m"):
        check(config, "geometry", key, lambda v: v > 0, "> 0 m")
    check(config, "geometry", "imperfection_seed", lambda v: 0 <= v < 2**63,
          "an integer in [0, 2^63)")
    check(config, "geometry", "sector_deg", lambda v: v in SECTORS_DEG,
          f"one of {', '.join(f'{a:g}' for a in SECTORS_DEG)} (degrees)")
    validate_erosion(config)


def build(config: dict):
    from .problem import build as build_cap
    return build_cap(config)


def estimate_size(config: dict) -> tuple[int, int] | None:
    """(nodes, material points) the cap of ``config`` will have, estimated without building it:
    a hexagonal lattice of the spacing on the disk of radius R alpha plus its boundary ring,
    ``layers + 1`` node layers and 3 tetrahedra (one material point each) per prism.  None where
    the geometry is invalid (the build then says why)."""
    from .spherical_cap import PRESETS

    g, res = config["geometry"], config["resolution"]
    preset = PRESETS.get(res["preset"], {}) if res["spacing_m"] is None else {}
    h = res["spacing_m"] if res["spacing_m"] is not None else preset.get("spacing")
    layers = res["layers"] if res["layers"] is not None else preset.get("layers")
    R, r = g["radius_of_curvature_m"], g["in_plane_radius_m"]
    if h is None or layers is None or not 0 < r < R:
        return None
    disk = R * math.asin(r / R)
    if not 0 < h <= disk / 3:
        return None
    ring = math.ceil(2 * math.pi * disk / h)
    inside = math.pi * (disk - 0.5 * h) ** 2 / (math.sqrt(3) / 2 * h * h)
    surface = inside + ring
    triangles = 2 * surface - ring - 2  # Euler's formula of a triangulated disk
    share = float(g.get("sector_deg", 360.0)) / 360.0  # a sector model has its share of it
    return round(share * surface * (layers + 1)), round(share * 3 * triangles * layers)


def describe_resolution(config: dict) -> str:
    res = config["resolution"]
    if res["spacing_m"] is not None and res["layers"] is not None:
        return f"a spacing of {res['spacing_m'] * 1e3:g} mm with {res['layers']} layer(s)"
    return f"the {res['preset']!r} resolution"


def headline(summary: dict) -> str:
    v_mid = summary["v_mid_final_m_per_s"]  # rounded to an int: a ring at rest prints 0, not -0
    return (f"witness velocity {'n/a' if v_mid is None else f'{round(v_mid)} m/s'}"
            f"{' (witness ring eroded)' if summary['witness_eroded'] else ''}, "
            f"{summary['n_fragments']} fragments, eroded mass {summary['eroded_mass_fraction']:.1%}")


CAP = register(CaseDefinition(
    name="cap",
    description="Campbell et al. (2007) explosively driven 304L spherical cap: witness "
                "velocity, fragment sizes, eroded mass (Li, Pandolfi & Ortiz 2014)",
    defaults=DEFAULTS, types=TYPES, validate=validate, build=build,
    outputs=("velocity.csv", "erosion.csv", "fragments.csv"),
    headline=headline, estimate_size=estimate_size, describe_resolution=describe_resolution))

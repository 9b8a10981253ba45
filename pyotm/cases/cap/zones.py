"""Where the cap eroded and where its fragments came from: a run directory read by zones of the
reference in-plane radius r0 = sqrt(x0^2 + y0^2) of the material points.

The discretisation is rebuilt from the run's ``config.toml`` (it is deterministic; resume relies
on the same), which gives each material point its reference position; the frames give
``failed`` and ``mass`` over time and the last frame the ``fragment_id`` of each intact point
(a distributed run's ``.pvtu`` frames are read back in the order of the points).
``python examples/cap_zones.py RUN_DIR`` prints both tables.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ... import config as configuration
from ...errors import UserError
from ...fragments import REPORTED_MIN_POINTS
from ...output.series import read_csv_series
from ...output.vtk import read_frame, read_pvd
from .problem import build

#: zone edges [m]: the pulverised centre of the paper (40 % of the mass, r0 < 58 mm) and the ring
ZONE_EDGES_M = (0.0, 0.040, 0.060, 0.070, 0.080, 0.0921)


def reference_positions(run_dir) -> np.ndarray:
    """(M, 3) reference positions of the material points of the run [m]."""
    path = Path(run_dir) / "config.toml"
    if not path.is_file():
        raise UserError(f"{path} does not exist: not a run directory of the cap")
    config = configuration.validate(configuration.load_toml(path))
    if config["case"]["name"] != "cap":
        raise UserError(f"{path} is a run of case {config['case']['name']!r}, not 'cap'")
    return build(config).problem.material_points.x


def material_point_frames(run_dir, m: int):
    """``(time [s], point data)`` of each material-point frame of the run, in order; a frame
    whose point count is not the discretisation's ``m`` is a one-line UserError."""
    run_dir = Path(run_dir)
    for time, name, file in read_pvd(run_dir / "cap.pvd"):
        if name != "material_points":
            continue
        data = point_data(run_dir / file)
        if len(data["mass"]) != m:
            raise UserError(f"{file} has {len(data['mass'])} material points; the run's "
                            f"discretisation has {m}")
        yield time, data


def sphere_centre(run_dir) -> np.ndarray:
    """Centre (3,) of the cap's spheres [m] (docs/spherical_cap.md: the reference surface of
    radius R passes through the origin at the pole, the centre is at (0, 0, -R))."""
    config = configuration.validate(configuration.load_toml(Path(run_dir) / "config.toml"))
    return np.array([0.0, 0.0, -config["geometry"]["radius_of_curvature_m"]])


def plastic_stretches(x0: np.ndarray, centre: np.ndarray, Fp: np.ndarray) -> np.ndarray:
    """(M, 3) plastic log stretches ln |Fp e| of the reference fibres e along the meridian, the
    hoop and the shell normal at each reference position ``x0`` (M, 3) of a spherical shell of
    ``centre``; ``Fp`` (M, 3, 3). Plastic strains dominate the elastic ones by 10^2-10^3 in the
    cap, so these are its strain path: hoop-dominated where meridional / hoop < 1."""
    normal = x0 - centre
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    hoop = np.stack([-x0[:, 1], x0[:, 0], np.zeros(len(x0))], axis=1)
    length = np.linalg.norm(hoop, axis=1)
    at_axis = length < 1e-12 * np.linalg.norm(centre)
    hoop[at_axis] = (1.0, 0.0, 0.0)      # on the axis any tangent serves
    length[at_axis] = 1.0
    hoop /= length[:, None]
    meridian = np.cross(hoop, normal)
    return np.stack([np.log(np.linalg.norm(np.einsum("pij,pj->pi", Fp, e), axis=1))
                     for e in (meridian, hoop, normal)], axis=1)


def strain_path_by_zone(run_dir, x0: np.ndarray, edges=ZONE_EDGES_M) -> list[dict]:
    """For each material-point frame: ``t_s`` and ``zones``, one dict per zone of r0 with the
    mean plastic log strains of its intact points along the ``meridional``, ``hoop`` and
    ``normal`` directions (:func:`plastic_stretches`), their ``path_ratio`` (the minor over the
    major in-plane strain: 1 equibiaxial, 0 plane strain) and ``n_intact``."""
    run_dir = Path(run_dir)
    centre = sphere_centre(run_dir)
    r0 = np.hypot(x0[:, 0], x0[:, 1])
    zone = _zones(r0, np.asarray(edges))
    rows = []
    for time, data in material_point_frames(run_dir, len(x0)):
        strain = plastic_stretches(x0, centre, data["Fp"].reshape(-1, 3, 3))
        intact = ~data["failed"].astype(bool)
        zones = []
        for k in range(len(edges) - 1):
            sel = intact & (zone == k)
            mean = strain[sel].mean(axis=0) if sel.any() else np.full(3, np.nan)
            major, minor = max(mean[0], mean[1]), min(mean[0], mean[1])
            zones.append({"meridional": float(mean[0]), "hoop": float(mean[1]),
                          "normal": float(mean[2]), "n_intact": int(sel.sum()),
                          "path_ratio": float(minor / major) if major > 0 else float("nan")})
        rows.append({"t_s": time, "zones": zones})
    return rows


def reference_radius(run_dir) -> np.ndarray:
    """(M,) reference in-plane radius r0 of each material point of the run [m]."""
    x0 = reference_positions(run_dir)
    return np.hypot(x0[:, 0], x0[:, 1])


def point_data(path) -> dict[str, np.ndarray]:
    """The point data of the frame ``path`` (a ``.vtu``, or the ``.pvtu`` of a distributed
    run), in the order of the material points (:func:`pyotm.output.vtk.read_frame`)."""
    return read_frame(path)[1]


def _zones(r0: np.ndarray, edges) -> np.ndarray:
    """Zone index of each point: edges[k] <= r0 < edges[k+1] (the last zone includes the edge)."""
    return np.clip(np.searchsorted(edges, r0, side="right") - 1, 0, len(edges) - 2)


def erosion_by_zone(run_dir, r0: np.ndarray, edges=ZONE_EDGES_M) -> list[dict]:
    """For each material-point frame: ``t_s``, ``eroded_mass_fraction`` (whole cap) and
    ``zones``, the eroded mass fraction of each zone [-]."""
    zone = _zones(r0, np.asarray(edges))
    rows = []
    for time, data in material_point_frames(run_dir, len(r0)):
        mass, failed = data["mass"], data["failed"].astype(bool)
        total = np.bincount(zone, mass, minlength=len(edges) - 1)
        eroded = np.bincount(zone, mass * failed, minlength=len(edges) - 1)
        rows.append({"t_s": time, "eroded_mass_fraction": float(eroded.sum() / total.sum()),
                     "zones": eroded / total})
    return rows


def failure_strain_by_frame(run_dir, r0: np.ndarray) -> list[dict]:
    """Where and at what strain the points fail: for each pair of consecutive material-point
    frames with failures between them, ``t0_s``, ``t1_s``, ``n_failed`` (points that fail in
    between), ``r0_m`` (the 10th and 90th percentiles of their reference radius),
    ``failing_plastic_strain`` (their mean effective plastic strain at ``t0``) and
    ``intact_plastic_strain`` (that of the points of the same r0 range that stay intact), and
    ``n_intact``. Equal strains say that the points fail where their whole band has reached
    the failure strain (a front), not where the strain has localised."""
    rows, previous = [], None
    for time, data in material_point_frames(run_dir, len(r0)):
        failed = data["failed"].astype(bool)
        if previous is not None:
            t0, before = previous
            was = before["failed"].astype(bool)
            new = failed & ~was
            if new.any():
                low, high = np.percentile(r0[new], [10, 90])
                band = ~failed & (r0 >= low) & (r0 <= high)
                strain = before["plastic_strain"]
                rows.append({"t0_s": t0, "t1_s": time, "n_failed": int(new.sum()),
                             "r0_m": (float(low), float(high)),
                             "failing_plastic_strain": float(strain[new].mean()),
                             "intact_plastic_strain": float(strain[band].mean())
                             if band.any() else float("nan"),
                             "n_intact": int(band.sum())})
        previous = (time, data)
    return rows


def fragments_of_origin(run_dir, r0: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The run's ``fragments.csv`` columns and, for each of its rows, the fragment's zone of
    origin: the mass-weighted mean reference radius r0 of its points [m] (last frame)."""
    run_dir = Path(run_dir)
    last = [file for _, name, file in read_pvd(run_dir / "cap.pvd") if name == "material_points"][-1]
    data = point_data(run_dir / last)
    if "fragment_id" not in data:
        raise UserError(f"{last} has no fragment_id: the run did not finish")
    label, mass = data["fragment_id"], data["mass"]
    table = read_csv_series(run_dir / "fragments.csv")
    ids = table["fragment"].astype(int)
    intact = label >= 0
    weight = np.bincount(label[intact], mass[intact], minlength=len(ids))
    origin = np.bincount(label[intact], mass[intact] * r0[intact], minlength=len(ids)) / weight
    return table, origin[ids]


def fragments_by_zone(run_dir, r0: np.ndarray, edges=ZONE_EDGES_M,
                      min_points=REPORTED_MIN_POINTS) -> dict[int, list[dict]]:
    """For each ``min_points``: per zone of origin (the mass-weighted mean r0 of a fragment's
    points), the count and disk-radius mean and std [m] of the fragments of that size."""
    table, origin = fragments_of_origin(run_dir, r0)
    zone = _zones(origin, np.asarray(edges))
    result = {}
    for n in min_points:
        rows = []
        for k in range(len(edges) - 1):
            radius = table["disk_radius_m"][(zone == k) & (table["n_points"] >= n)]
            rows.append({"fragments": len(radius),
                         "disk_radius_mean_m": float(radius.mean()) if len(radius) else float("nan"),
                         "disk_radius_std_m": float(radius.std()) if len(radius) else float("nan")})
        result[n] = rows
    return result

"""Running a case to the end: time loop, observers, checkpoints, resume, and the run directory.

A :class:`Case` is what a case module (e.g. ``pyotm.cases.cap_problem``) builds from a
configuration: the :class:`~pyotm.solver.Problem`, the witness node set of eq. (14), the drive
audit and the experimental reference values. :func:`run_case` advances it and writes, in the run
directory: ``config.toml`` (the full effective configuration), ``run.log``, ``velocity.csv``,
``energies.csv``, ``erosion.csv``, frames (``frames/*.vtu`` + ``<case>.pvd``), ``checkpoint.npz``,
``fragments.csv``, ``summary.json`` and the plots of :mod:`pyotm.report`.
"""

from __future__ import annotations

import json
import logging
import time as wall_clock
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__, config as configuration, report
from .errors import SimulationError, UserError
from .fragments import REPORTED_MIN_POINTS, find_fragments
from .output.checkpoint import load_checkpoint, save_checkpoint
from .output.rundir import atomic_write, prepare_run_dir, setup_run_log
from .output.series import CsvSeries, read_csv_series
from .output.vtk import FrameWriter, material_point_fields, node_fields
from .assembly import interpolate_to_points
from .solver import Simulation

log = logging.getLogger("pyotm.run")

CHECKPOINT = "checkpoint.npz"
CONFIG = "config.toml"
VELOCITY_COLUMNS = ["t_s", "v_mid_m_per_s"]
ENERGY_COLUMNS = ["t_s", "kinetic_J", "internal_work_J", "discarded_kinetic_J", "drive_work_J",
                  "stored_W_J", "plastic_work_J", "eroded_W_J"]
EROSION_COLUMNS = ["t_s", "eroded_mass_fraction", "discarded_mass_fraction"]


@dataclass
class Case:
    """A problem plus what a run of it records and is compared with.

    witness_nodes : node ids of eq. (14); axis : unit vector of the axial velocity [-];
    reference : experimental values (SI) for the report; audit : the drive audit (or None);
    parameters : effective parameters of the case, recorded in ``summary.json``.
    """

    name: str
    problem: object
    witness_nodes: np.ndarray
    axis: np.ndarray
    reference: dict = field(default_factory=dict)
    audit: object = None
    parameters: dict = field(default_factory=dict)


def witness_velocity(sim: Simulation, case: Case) -> float:
    """Eq. (14): momentum-weighted axial velocity of the witness nodes [m/s]; NaN once no mass
    is left on them (the material of the witness ring has been eroded and discarded)."""
    a = case.witness_nodes
    m = sim.nodes.mass[a]
    total = np.sum(m)
    return float(np.sum(m * (sim.nodes.v[a] @ case.axis)) / total) if total > 0 else float("nan")


def energy_row(sim: Simulation) -> dict:
    """Energy balance at the start of the last step [J] (see ``Simulation.energies``).

    The balance is ``kinetic + internal_work + discarded_kinetic = drive_work``; the last three
    columns break the internal work down for information: the energy density W the material
    reports and the plastic work of the intact points, and W of the points when they failed.
    """
    e = sim.energies
    mp = sim.material_points
    intact = ~mp.failed
    plastic = mp.internal.get("plastic_work")
    return {"t_s": e["time"], "kinetic_J": e["kinetic"], "internal_work_J": e["internal_work"],
            "discarded_kinetic_J": e["discarded_kinetic"], "drive_work_J": e["external_work"],
            "stored_W_J": e["internal"],
            "plastic_work_J": 0.0 if plastic is None else float(np.dot(mp.volume0[intact],
                                                                       plastic[intact])),
            "eroded_W_J": sim.eroded_energy}


def erosion_row(sim: Simulation) -> dict:
    """Mass fractions of the failed (eroded, eq. 5) and of the discarded points at the end of the
    last step [-]."""
    mp = sim.material_points
    total = float(np.sum(mp.mass))
    return {"t_s": sim.time, "eroded_mass_fraction": float(np.sum(mp.mass[mp.failed])) / total,
            "discarded_mass_fraction": float(np.sum(mp.mass[sim.discarded])) / total}


def run_case(config: dict, build_case, out_dir, *, overwrite: bool = False, resume: bool = False,
             progress: bool = True) -> dict:
    """Run the case that ``build_case(config)`` builds; returns the summary (also in summary.json).

    ``resume=True`` continues the run in ``out_dir`` from its checkpoint with its recorded
    configuration (``config`` then only supplies ``run.threads``).
    """
    out = Path(out_dir)
    if resume:
        if not (out / CHECKPOINT).is_file():
            raise UserError(f"cannot resume: {out / CHECKPOINT} does not exist")
        threads = config["run"]["threads"]
        config = configuration.validate(configuration.load_toml(out / CONFIG))
        config["run"]["threads"] = threads
    else:
        out = prepare_run_dir(out, overwrite)
        with atomic_write(out / CONFIG, "w") as handle:
            handle.write(configuration.to_toml(config))
    setup_run_log(out)
    log.info("pyotm %s: %s %s", __version__, "resuming" if resume else "starting", out)
    case = build_case(config)
    threads = config["run"]["threads"]
    sim = Simulation(case.problem, threads=threads)
    if resume:
        nodes, mp, t, step, extra = load_checkpoint(out / CHECKPOINT)
        sim.restore(nodes, mp, t, step, extra)
        log.info("resumed at step %d, t = %.6e s", step, t)
    return _time_loop(sim, case, config, out, resume, progress)


def _time_loop(sim: Simulation, case: Case, config: dict, out: Path, resumed: bool, progress: bool) -> dict:
    t_end = config["run"]["t_end_s"]
    frame_times = np.linspace(0.0, t_end, config["run"]["frames"] + 1)
    start_time = sim.time if resumed else None
    velocity = CsvSeries(out / "velocity.csv", VELOCITY_COLUMNS, resume_from=start_time)
    # the balance a step records is at its start: the checkpoint's own time belongs to the next
    energies = CsvSeries(out / "energies.csv", ENERGY_COLUMNS,
                         resume_from=None if start_time is None else np.nextafter(start_time, -1.0))
    erosion = CsvSeries(out / "erosion.csv", EROSION_COLUMNS, resume_from=start_time)
    frames = FrameWriter(out, case.name, resume_from=start_time)
    next_frame = int(np.searchsorted(frame_times, sim.time, side="right")) if resumed else 0
    started = wall_clock.perf_counter()
    last_checkpoint = started
    steps_at_start = sim.step_count
    bar = _progress_bar(progress, t_end, sim.time)
    status, error = "finished", None
    witness_lost = False
    try:
        if not resumed:
            erosion.append(erosion_row(sim))
            _write_frame(sim, case, frames)
            next_frame = 1
            _checkpoint(sim, out)
        while sim.time < t_end * (1 - 1e-12):
            t_before = sim.time
            sim.step()
            v_mid = witness_velocity(sim, case)
            if np.isnan(v_mid) and not witness_lost:
                witness_lost = True
                log.warning("no mass is left on the witness nodes at t = %.3e s: their material "
                            "has been eroded and discarded; velocity.csv records NaN from now on",
                            sim.time)
            velocity.append({"t_s": 0.5 * (t_before + sim.time), "v_mid_m_per_s": v_mid})
            energies.append(energy_row(sim))
            fractions = erosion_row(sim)
            erosion.append(fractions)
            if next_frame < len(frame_times) and sim.time >= frame_times[next_frame] * (1 - 1e-12):
                if sim.time < t_end * (1 - 1e-12):  # the last frame, with fragments, comes below
                    _write_frame(sim, case, frames)
                next_frame += 1
                _checkpoint(sim, out)
                last_checkpoint = wall_clock.perf_counter()
            elif wall_clock.perf_counter() - last_checkpoint > config["run"]["checkpoint_interval_s"]:
                _checkpoint(sim, out)
                last_checkpoint = wall_clock.perf_counter()
            bar.update(min(sim.time, t_end) - min(t_before, t_end))  # the last step overshoots
            bar.set_postfix_str(f"step {sim.step_count}, eroded {fractions['eroded_mass_fraction']:.1%}")
    except SimulationError as exc:
        status, error = "failed", str(exc)
        log.error("simulation stopped: %s; the last good checkpoint and frames are kept", exc)
    finally:
        bar.close()
        velocity.close()
        energies.close()
        erosion.close()
    wall = wall_clock.perf_counter() - started
    if status == "failed":  # the state in memory is the broken one: use the last good one
        _, mp, _, _, _ = load_checkpoint(out / CHECKPOINT)
    else:
        mp = sim.material_points
    fragments = find_fragments(mp.x, mp.volume, mp.failed)
    if status == "finished":
        _write_frame(sim, case, frames, fragment_id=fragments.labels)
    summary = _summarise(sim, case, config, out, status, error, wall,
                         sim.step_count - steps_at_start, fragments)
    if status == "failed":
        raise SimulationError(error.rsplit(" (", 1)[0], step=sim.step_count, time=sim.time)
    return summary


def _progress_bar(enabled: bool, t_end: float, t_start: float):
    from tqdm import tqdm
    return tqdm(total=t_end, initial=t_start, disable=not enabled, unit="s", unit_scale=True,
                bar_format="{l_bar}{bar}| t = {n:.3g}/{total:.3g} s [{elapsed}<{remaining}] {postfix}")


def _point_velocity(sim: Simulation) -> np.ndarray:
    return interpolate_to_points(sim.shape, sim.nodes.v)


def _write_frame(sim: Simulation, case: Case, frames: FrameWriter, fragment_id=None) -> None:
    fields = material_point_fields(sim.material_points, velocity=_point_velocity(sim),
                                   fragment_id=fragment_id)
    frames.write(sim.time, sim.material_points, fields, sim.nodes, node_fields(sim.nodes))


def _checkpoint(sim: Simulation, out: Path) -> None:
    save_checkpoint(out / CHECKPOINT, nodes=sim.nodes, material_points=sim.material_points,
                    time=sim.time, step=sim.step_count, extra=sim.solver_state())


def _summarise(sim, case, config, out, status, error, wall, steps, fragments) -> dict:
    mp = sim.material_points
    fragments.table(out / "fragments.csv")
    stats = fragments.statistics()
    fractions = erosion_row(sim)
    rows = read_csv_series(out / "velocity.csv")["v_mid_m_per_s"]
    finite = rows[np.isfinite(rows)]
    summary = {
        "status": status, "error": error,
        "v_mid_final_m_per_s": float(finite[-1]) if len(finite) else None,
        "witness_eroded": bool(len(rows) and not np.isfinite(rows[-1])),
        "fragment_radius_mean_mm": stats["disk_radius_mean"] * 1e3,
        "fragment_radius_std_mm": stats["disk_radius_std"] * 1e3,
        "n_fragments": stats["fragments"],
        "n_single_point_fragments": stats["single_point_fragments"],
        "fragment_radius_volume_weighted_mm": stats["disk_radius_volume_weighted_mean"] * 1e3,
        "fragment_statistics_by_min_points": {n: _fragment_statistics_mm(fragments, n)
                                              for n in REPORTED_MIN_POINTS},
        "eroded_mass_fraction": fractions["eroded_mass_fraction"],
        "discarded_mass_fraction": fractions["discarded_mass_fraction"],
        "drive_work_J": sim.energies.get("external_work", 0.0),
        "explosive_energy_J": getattr(case.audit, "explosive_energy", None),
        "n_nodes": len(sim.nodes), "n_material_points": len(mp),
        "n_steps": sim.step_count, "t_end_s": sim.time, "wall_time_s": wall,
        "mp_steps_per_s": len(mp) * steps / wall if wall > 0 else None,
        "threads": sim.threads, "pyotm_version": __version__,
        "phase_seconds": dict(sim.timings),
        "neighbour_list_builds": sim.neighbourhoods.builds,
        "neighbour_list_checks": sim.neighbourhoods.checks,
        "epsilon_list_builds": (sim.problem.erosion.neighbours.builds
                                if sim.problem.erosion is not None else None),
        "reference": case.reference, "parameters": {"config": config, **case.parameters},
    }
    with atomic_write(out / "summary.json", "w") as handle:
        json.dump(summary, handle, indent=2, default=_json_default)
    report.make_report(out)
    log.info("run %s: %s", status, json.dumps({k: summary[k] for k in
                                                ("v_mid_final_m_per_s", "fragment_radius_mean_mm",
                                                 "n_fragments", "eroded_mass_fraction")}))
    return summary


def _fragment_statistics_mm(fragments, min_points: int) -> dict:
    """Count and disk-radius statistics [mm] of the fragments of at least ``min_points`` points."""
    stats = fragments.statistics(min_points)
    return {"fragments": stats["fragments"],
            **{f"{key}_mm": stats[key] * 1e3
               for key in ("disk_radius_mean", "disk_radius_std", "disk_radius_volume_weighted_mean")}}


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")

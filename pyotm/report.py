"""Plots and a short text report of a run directory, finished or partial (``pyotm report DIR``).

Reads ``velocity.csv``, ``energies.csv``, ``erosion.csv``, ``fragments.csv`` and ``summary.json``
where present and writes ``velocity.png`` (witness velocity, eq. 14, against the measured terminal
velocity), ``erosion.png`` (eroded and discarded mass fractions over time),
``fragments_3d.png`` (the intact points at the end coloured by fragment: those a finishing run
hands over, :class:`BodyView`, or else the last checkpoint's),
``fragments.png`` (disk-radius histogram against the experimental mean +- std), ``energies.png``
(energy budget over time) and ``report.txt``.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from .errors import UserError  # noqa: E402
from .fragments import REPORTED_MIN_POINTS, radius_statistics  # noqa: E402
from .output import rundir  # noqa: E402
from .output.checkpoint import find_checkpoint  # noqa: E402
from .output.series import read_csv_series  # noqa: E402

#: the files a report writes in the run directory
OUTPUTS = ("velocity.png", "energies.png", "erosion.png", "fragments.png", "fragments_3d.png",
           "report.txt")


class BodyView(NamedTuple):
    """What ``fragments_3d.png`` draws of the body, in global order: positions ``x (M, 3)``
    [m], ``volume (M,)`` [m^3], fragment ``labels (M,)`` (-1 for failed points), ``failed``
    and ``discarded (M,)`` bool, at ``time_s`` [s]. A run that finishes hands it to the
    report, so that the report neither reads the last checkpoint back nor labels the
    fragments again (a distributed run's rank 0 gathers these 42 bytes a point, not the
    checkpoint's whole body)."""
    x: np.ndarray
    volume: np.ndarray
    labels: np.ndarray
    failed: np.ndarray
    discarded: np.ndarray
    time_s: float


#: the columns the report reads from each series
_COLUMNS = {"velocity.csv": ("t_s", "v_mid_m_per_s"),
            "energies.csv": ("t_s", "kinetic_J", "internal_work_J", "discarded_kinetic_J",
                             "drive_work_J", "plastic_work_J"),
            "erosion.csv": ("t_s", "eroded_mass_fraction", "discarded_mass_fraction"),
            "fragments.csv": ("n_points", "volume_m3", "disk_radius_m")}


def _read_csv(path: Path) -> dict[str, np.ndarray] | None:
    """The columns of a CSV series, or None where it is missing or has no rows yet."""
    if not path.is_file():
        return None
    data = read_csv_series(path)
    missing = [c for c in _COLUMNS.get(path.name, ()) if c not in data]
    if missing:
        raise UserError(f"{path} lacks the column(s) {missing}: not a series pyotm wrote")
    return data if len(next(iter(data.values()))) else None


def energy_balance_error(energies: dict[str, np.ndarray]) -> np.ndarray:
    """(E - E_0 - drive work) / scale [-], E = kinetic + internal work + discarded kinetic,
    E_0 its first value (0 for a body at rest, the impact energy of a projectile); the scale is
    max |drive work|, or max |E| where nothing drives the body (the Taylor bar: the error is
    then the energy its rigid-wall contacts take)."""
    total = energies["kinetic_J"] + energies["internal_work_J"] + energies["discarded_kinetic_J"]
    scale = np.max(np.abs(energies["drive_work_J"]))
    if not scale > 0:
        scale = np.max(np.abs(total))
    return (total - total[0] - energies["drive_work_J"]) / max(scale, 1e-300)


def _read_summary(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise UserError(f"cannot read {path}: {error}") from None
    if not isinstance(summary, dict):
        raise UserError(f"cannot read {path}: it holds a JSON {type(summary).__name__}, not the "
                        f"object a run writes")
    return summary


def _recording(run_dir: Path):
    """The run directory's manifest for the files of the report: the active run directory's
    (a run writing its report) or the directory's own, opened without taking its lock (a report
    may be made while the run goes on)."""
    active = rundir._ACTIVE
    if active is not None and active.path == run_dir.absolute():
        return contextlib.nullcontext(active)
    return rundir.RunDirectory(run_dir, lock=False, adopt=OUTPUTS)


def make_report(run_dir, body: BodyView | None = None) -> Path:
    """Write the plots and ``report.txt`` of ``run_dir``; returns the path of the report.
    ``body``: the body at the end, for ``fragments_3d.png`` (default: the last checkpoint's)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"run directory {run_dir} does not exist")
    summary = _read_summary(run_dir / "summary.json")
    velocity = _read_csv(run_dir / "velocity.csv")
    energies = _read_csv(run_dir / "energies.csv")
    if velocity is None and energies is None:
        raise UserError(f"{run_dir} holds no velocity.csv or energies.csv: not a pyotm run directory")
    with _recording(run_dir):
        return _make_report(run_dir, summary, velocity, energies, body)


def _make_report(run_dir: Path, summary: dict, velocity, energies, body) -> Path:
    reference = summary.get("reference") if isinstance(summary.get("reference"), dict) else {}
    fragments = _read_csv(run_dir / "fragments.csv")
    erosion = _read_csv(run_dir / "erosion.csv")
    lines = [f"pyotm run {run_dir}", f"status: {summary.get('status', 'partial (no summary.json)')}"]
    if velocity is not None:
        _plot_velocity(run_dir / "velocity.png", velocity, reference)
        finite = np.isfinite(velocity["v_mid_m_per_s"])
        if finite.any():
            last = np.flatnonzero(finite)[-1]
            measured = reference.get("terminal_velocity_m_per_s")
            lines.append(f"witness velocity at t = {velocity['t_s'][last] * 1e6:.2f} us: "
                         f"{velocity['v_mid_m_per_s'][last]:.1f} m/s" +
                         ("" if measured is None else f" (measured terminal {measured:.0f} m/s)"))
        if not finite[-1]:
            lines.append("the witness ring was eroded away (no mass left on its nodes) after "
                         f"t = {velocity['t_s'][last if finite.any() else 0] * 1e6:.2f} us")
    if energies is not None:
        _plot_energies(run_dir / "energies.png", energies)
        error = energy_balance_error(energies)
        lines.append(f"drive work {energies['drive_work_J'][-1]:.4g} J; energy balance error "
                     f"{error[-1]:+.2%} at the end, max |error| {np.max(np.abs(error)):.2%}")
    if erosion is not None:
        _plot_erosion(run_dir / "erosion.png", erosion, reference)
        lines.append(_erosion_history(erosion))
    if fragments is not None:
        radius = fragments["disk_radius_m"][fragments["n_points"] > 1]
        _plot_fragments(run_dir / "fragments.png", radius, reference)
        if "fragment_radius_mean_m" in reference and "fragment_radius_std_m" in reference:
            lines.append(f"experiment: disk radius {reference['fragment_radius_mean_m'] * 1e3:.2f}"
                         f" +- {reference['fragment_radius_std_m'] * 1e3:.2f} mm")
        for n in REPORTED_MIN_POINTS:
            lines.append(_fragment_line(fragments, n))
    if erosion is not None and find_checkpoint(run_dir) is not None:  # a case with fracture
        lines.append(_render_fragments(run_dir, body))
    for key in ("eroded_mass_fraction", "discarded_mass_fraction", "n_material_points", "n_steps",
                "wall_time_s", "mp_steps_per_s"):
        if isinstance(summary.get(key), (int, float)) and not isinstance(summary[key], bool):
            lines.append(f"{key}: {summary[key]:.4g}")
    path = run_dir / "report.txt"
    with rundir.atomic_write(path, "w", encoding="utf-8") as handle:
        handle.write("\n".join(lines) + "\n")
    return path


def _fragment_line(fragments, n: int) -> str:
    """Count and disk-radius statistics of the fragments of at least ``n`` points; the count
    alone where there are none (no mean of an empty class)."""
    stats = radius_statistics(fragments["n_points"], fragments["volume_m3"],
                              fragments["disk_radius_m"], n)
    if not stats["fragments"]:
        return f"fragments of >= {n} points: 0"
    return (f"fragments of >= {n} points: {stats['fragments']}, disk radius "
            f"{stats['disk_radius_mean'] * 1e3:.2f} +- {stats['disk_radius_std'] * 1e3:.2f} mm, "
            f"volume-weighted mean {stats['disk_radius_volume_weighted_mean'] * 1e3:.2f} mm")


def _save(fig, path) -> None:
    """Save a figure as PNG atomically (recorded in the run directory's manifest)."""
    with rundir.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def _render_fragments(run_dir: Path, body: BodyView | None) -> str:
    """``fragments_3d.png``: the whole cap at the end (``body``, or the last checkpoint's),
    plan and side views with axes in mm, fragments of at least two points coloured, failed
    points grey (``pyotm.output.fragments_figure``)."""
    from .output.fragments_figure import plot_fragments

    if body is None:
        body = last_checkpoint_body(run_dir)
    plot_fragments(run_dir / "fragments_3d.png", body.x, body.volume, body.labels, body.failed,
                   body.discarded, body.time_s)
    return (f"fragments_3d.png: the cap at t = {body.time_s * 1e6:.2f} us, fragments coloured, "
            f"axes in mm")


def last_checkpoint_body(run_dir: Path) -> BodyView:
    """The :class:`BodyView` of the last checkpoint of ``run_dir`` (read whole: one file, or a
    distributed run's pieces), its fragments labelled."""
    from .fragments import find_fragments
    from .output.checkpoint import load_checkpoint

    _, mp, t, _, _ = load_checkpoint(run_dir)
    labels = find_fragments(mp.x, mp.volume, mp.failed).labels
    return BodyView(mp.x, mp.volume, labels, mp.failed, mp.discarded, t)


def _plot_velocity(path, velocity, reference):
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(velocity["t_s"] * 1e6, velocity["v_mid_m_per_s"] / 1e3, label="pyotm, eq. (14)")
    if "terminal_velocity_m_per_s" in reference:
        ax.axhline(reference["terminal_velocity_m_per_s"] / 1e3, color="k", ls="--",
                   label="measured terminal velocity")
    ax.set(xlabel="time [µs]", ylabel="witness axial velocity [km/s]")
    ax.legend()
    fig.tight_layout()
    _save(fig, path)


def _plot_energies(path, energies):
    fig, ax = plt.subplots(figsize=(6, 4))
    t = energies["t_s"] * 1e6
    for key, label in (("drive_work_J", "drive work"), ("kinetic_J", "kinetic"),
                       ("internal_work_J", "work on the material"),
                       ("plastic_work_J", "plastic work (intact points)"),
                       ("discarded_kinetic_J", "kinetic of discarded points")):
        ax.plot(t, energies[key] / 1e3, label=label)
    ax.set(xlabel="time [µs]", ylabel="energy [kJ]")
    ax.legend()
    fig.tight_layout()
    _save(fig, path)


def _erosion_history(erosion, parts: int = 4) -> str:
    """The eroded mass fraction at ``parts`` equal fractions of the recorded time."""
    t, eroded = erosion["t_s"], erosion["eroded_mass_fraction"]
    at = [int(np.searchsorted(t, t[-1] * k / parts * (1 - 1e-9))) for k in range(1, parts + 1)]
    return "eroded mass fraction: " + ", ".join(f"{eroded[i]:.1%} at {t[i] * 1e6:.1f} us"
                                                for i in at)


def _plot_erosion(path, erosion, reference):
    fig, ax = plt.subplots(figsize=(6, 4))
    t = erosion["t_s"] * 1e6
    ax.plot(t, erosion["eroded_mass_fraction"] * 100, label="eroded (failed, eq. 5)")
    ax.plot(t, erosion["discarded_mass_fraction"] * 100, label="discarded (connected to no node)")
    if "paper_eroded_mass_fraction" in reference:
        ax.axhline(reference["paper_eroded_mass_fraction"] * 100, color="k", ls="--",
                   label="paper's eroded mass")
    ax.set(xlabel="time [µs]", ylabel="mass fraction [%]", ylim=(0, 100))
    ax.legend()
    fig.tight_layout()
    _save(fig, path)


def _plot_fragments(path, radius, reference):
    fig, ax = plt.subplots(figsize=(6, 4))
    if len(radius):
        ax.hist(radius * 1e3, bins=max(5, min(40, len(radius) // 3)), color="C0", alpha=0.8,
                label=f"pyotm ({len(radius)} fragments)")
    if "fragment_radius_mean_m" in reference:
        mean, std = reference["fragment_radius_mean_m"] * 1e3, reference["fragment_radius_std_m"] * 1e3
        ax.axvline(mean, color="k", label="experiment mean")
        ax.axvspan(mean - std, mean + std, color="k", alpha=0.15, label="experiment ± std")
    ax.set(xlabel="fragment disk radius [mm]", ylabel="count")
    ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))  # counts are whole
    ax.legend()
    fig.tight_layout()
    _save(fig, path)

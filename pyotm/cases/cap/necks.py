"""Localisation before fracture: plastic strain and thickness along a circumference of the cap.

The paper (§4, Fig. 6) sees the plastic strain cover the cap, then localise along the meridians
into a periodic structure whose bands become radial cracks. :func:`circumference_profiles` reads
a run's frames and, for the material points whose reference in-plane radius r0 lies in a band,
bins them by their reference azimuth θ0: per bin, the mass-weighted mean effective plastic
strain, the thinnest thickness (the reference thickness, the seeded plate's local one where it
has an imperfection, times the smallest principal stretch of Fp, the plastic thinning) and the
failed mass fraction. :func:`dominant_mode` is the
circumferential mode number n of the largest Fourier amplitude of the plastic strain: n necks
around the circumference, the count the radial fragments of a ring would have.
``python examples/cap_necks.py RUN_DIR`` prints the table and writes ``cap_necks.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import UserError
from ...output.vtk import read_frame, read_pvd
from .zones import reference_positions


@dataclass
class CircumferenceProfile:
    """One frame's profile along the band, ``bins`` azimuthal bins (SI units)."""

    t_s: float
    theta: np.ndarray            # (bins,) bin centres [rad]
    plastic_strain: np.ndarray   # (bins,) mass-weighted mean effective plastic strain
    thickness_m: np.ndarray      # (bins,) thinnest point of the bin: t0 lambda_min(Fp) [m]
    failed_fraction: np.ndarray  # (bins,) failed mass fraction
    sector_deg: float = 360.0    # the bins cover the azimuths [0, sector_deg] of the model


def full_circle(signal: np.ndarray, sector_deg: float) -> np.ndarray:
    """A profile over a sector of mirror symmetry (``sector_deg`` dividing 180) extended to the
    whole circumference: mirrored about the sector's far edge, then repeated; unchanged for
    360. Its circumferential modes are then those of the whole cap."""
    signal = np.asarray(signal, dtype=float)
    if sector_deg == 360.0:
        return signal
    copies = 180.0 / sector_deg
    if abs(copies - round(copies)) > 1e-9:
        raise ValueError(f"sector_deg = {sector_deg} must divide 180 to unfold")
    return np.tile(np.concatenate([signal, signal[::-1]]), int(round(copies)))


def dominant_mode(signal: np.ndarray, max_mode: int | None = None) -> tuple[int, float]:
    """(n, relative amplitude) of the largest circumferential Fourier mode n >= 1 of a periodic
    ``signal`` sampled on equal bins: the amplitude of cos(n θ) relative to the mean."""
    signal = np.asarray(signal, dtype=float)
    if signal.ndim != 1 or len(signal) < 4 or not np.all(np.isfinite(signal)):
        raise ValueError("signal must be a finite 1-D array of at least 4 bins")
    spectrum = np.fft.rfft(signal) / len(signal)
    top = len(spectrum) - 1 if max_mode is None else min(max_mode, len(spectrum) - 1)
    amplitude = 2 * np.abs(spectrum[1:top + 1])
    n = int(np.argmax(amplitude)) + 1
    mean = abs(spectrum[0].real)
    return n, float(amplitude[n - 1] / mean) if mean > 0 else float("inf")


def circumference_profiles(run_dir, band_m=(0.070, 0.075), bins: int = 360,
                           t_range_s=(20e-6, 30e-6), thickness_m: float | None = None
                           ) -> list[CircumferenceProfile]:
    """The profiles of the frames of ``run_dir`` with ``t_range_s[0] <= t <= t_range_s[1]``,
    over the points with ``band_m[0] <= r0 < band_m[1]``."""
    run_dir = Path(run_dir)
    x0 = reference_positions(run_dir)
    r0 = np.hypot(x0[:, 0], x0[:, 1])
    in_band = (r0 >= band_m[0]) & (r0 < band_m[1])
    if np.count_nonzero(in_band) < bins:
        raise UserError(f"the band r0 in [{band_m[0] * 1e3:g}, {band_m[1] * 1e3:g}) mm holds "
                        f"{np.count_nonzero(in_band)} points, fewer than the {bins} bins")
    from ... import config as configuration
    config = configuration.validate(configuration.load_toml(run_dir / "config.toml"))
    if thickness_m is None:
        thickness_m = config["geometry"]["thickness_m"]
    sector = float(config["geometry"]["sector_deg"])
    reference_thickness = np.full(int(np.count_nonzero(in_band)), thickness_m)
    if config["geometry"]["thickness_imperfection_rms"] > 0:  # the seeded plate's own thickness
        from .problem import cap_imperfection
        from .spherical_cap import CapGeometry
        g = config["geometry"]
        geometry = CapGeometry(radius_of_curvature=g["radius_of_curvature_m"],
                               in_plane_radius=g["in_plane_radius_m"], thickness=thickness_m,
                               surface=g["surface"], imperfection=cap_imperfection(g),
                               sector_deg=sector)
        reference_thickness = geometry.local_thickness(x0[in_band])
    span = np.radians(sector)
    theta0 = np.arctan2(x0[in_band, 1], x0[in_band, 0]) % (2 * np.pi)
    if sector < 360.0:  # a point on the far cut edge may read 2 pi - 0
        theta0 = np.where(theta0 > 0.5 * (span + 2 * np.pi), 0.0, theta0)
    k = np.clip((theta0 / span * bins).astype(int), 0, bins - 1)
    if np.bincount(k, minlength=bins).min() == 0:
        raise UserError(f"some of the {bins} azimuthal bins hold no point: use fewer bins")
    centres = (np.arange(bins) + 0.5) * span / bins
    profiles = []
    for t, name, file in read_pvd(run_dir / "cap.pvd"):
        if name != "material_points" or not (t_range_s[0] * (1 - 1e-9) <= t <= t_range_s[1] * (1 + 1e-9)):
            continue
        data = read_frame(run_dir / file)[1]  # a .vtu, or a distributed run's .pvtu
        if len(data["mass"]) != len(r0):
            raise UserError(f"{file} has {len(data['mass'])} material points; the run has {len(r0)}")
        mass = data["mass"][in_band]
        failed = data["failed"][in_band].astype(bool)
        fp = data["Fp"][in_band].reshape(-1, 3, 3)
        stretch = np.sqrt(np.linalg.eigvalsh(np.swapaxes(fp, 1, 2) @ fp)[:, 0])
        weight = np.bincount(k, mass, minlength=bins)
        eps = np.bincount(k, mass * data["plastic_strain"][in_band], minlength=bins) / weight
        thinnest = np.full(bins, np.inf)
        np.minimum.at(thinnest, k, reference_thickness * stretch)
        profiles.append(CircumferenceProfile(
            t_s=t, theta=centres, plastic_strain=eps, thickness_m=thinnest,
            failed_fraction=np.bincount(k, mass * failed, minlength=bins) / weight,
            sector_deg=sector))
    if not profiles:
        raise UserError(f"{run_dir} has no frame between {t_range_s[0] * 1e6:g} and "
                        f"{t_range_s[1] * 1e6:g} us")
    return profiles


def plot_profiles(profiles: list[CircumferenceProfile], path, title: str = "") -> Path:
    """Plastic strain and thinnest thickness against the azimuth, one curve per frame."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for p in profiles:
        label = f"{p.t_s * 1e6:.1f} µs"
        axes[0].plot(np.degrees(p.theta), p.plastic_strain, lw=0.8, label=label)
        axes[1].plot(np.degrees(p.theta), p.thickness_m * 1e3, lw=0.8, label=label)
    axes[0].set_ylabel("effective plastic strain")
    axes[1].set_ylabel("thinnest thickness [mm]")
    axes[1].set_xlabel("reference azimuth θ0 [deg]")
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

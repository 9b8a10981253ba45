"""Mesh-convergence study of the cap: the headline quantities of several run directories side by
side, the observed order of convergence of the witness velocity, and the plot.

``python examples/cap_convergence.py RUN_DIR [RUN_DIR ...]`` prints the markdown table of
docs/cap_case.md and writes ``docs/images/cap_convergence.png`` (any ``--png``).
The quantities (paper §4 and shared/design/VALIDATION.md §1): witness terminal velocity, eroded
mass fraction at 10/20/30/40 µs, fragment count and mean disk radius over fragments of at least
2, 10 and 100 points, the thickness of the edge fragments and the strains it implies, and the
largest energy-balance error.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from ...errors import UserError
from ...fragments import REPORTED_MIN_POINTS
from ...output.series import read_csv_series
from ...report import energy_balance_error
from .zones import fragments_of_origin, reference_radius

#: times at which the eroded mass fraction is tabulated [s]
EROSION_TIMES_S = (10e-6, 20e-6, 30e-6, 40e-6)
#: edge fragments: mass-weighted reference radius of origin at least this [m], >= 10 points
EDGE_ORIGIN_M = 0.080
EDGE_MIN_POINTS = 10


def observed_order(h, v) -> float:
    """Order p of ``v(h) = v_inf + A h^p`` through three (spacing, value) pairs, any ratios of h:
    the root of ``(v1 - v2)/(v2 - v3) = (h1^p - h2^p)/(h2^p - h3^p)`` (h sorted coarse to fine);
    NaN where the differences do not shrink monotonically (no asymptotic range)."""
    h = np.asarray(h, dtype=float)
    v = np.asarray(v, dtype=float)
    if h.shape != (3,) or v.shape != (3,):
        raise ValueError("observed_order needs exactly three (h, v) pairs")
    order = np.argsort(-h)
    h, v = h[order], v[order]
    ratio = (v[0] - v[1]) / (v[1] - v[2]) if v[1] != v[2] else math.inf
    if not (np.all(np.diff(h) < 0) and math.isfinite(ratio) and ratio > 0):
        return math.nan

    def f(p):
        return (h[0]**p - h[1]**p) / (h[1]**p - h[2]**p) - ratio

    lo, hi = 1e-3, 10.0
    if f(lo) * f(hi) > 0:
        return math.nan
    return float(brentq(f, lo, hi, xtol=1e-12))


def run_metrics(run_dir) -> dict:
    """The study's quantities of one finished run directory of the cap (SI units)."""
    run_dir = Path(run_dir)
    path = run_dir / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise UserError(f"{path}: cannot read the run's summary ({error})") from None
    if summary.get("status") != "finished":
        raise UserError(f"{run_dir} did not finish (status {summary.get('status')!r})")
    erosion = read_csv_series(run_dir / "erosion.csv")
    energies = read_csv_series(run_dir / "energies.csv")
    balance = np.abs(energy_balance_error(energies))
    t, eroded = erosion["t_s"], erosion["eroded_mass_fraction"]
    thickness0 = summary["parameters"]["config"]["geometry"]["thickness_m"]
    table, origin = fragments_of_origin(run_dir, reference_radius(run_dir))
    edge = (origin >= EDGE_ORIGIN_M) & (table["n_points"] >= EDGE_MIN_POINTS)
    t_edge = table["thickness_m"][edge]
    mean_t = float(t_edge.mean()) if len(t_edge) else math.nan
    return {
        "run": str(run_dir),
        "n_material_points": summary["n_material_points"],
        "spacing_m": summary["parameters"]["material_point_spacing_m"],
        "epsilon_m": (summary["parameters"]["erosion"] or {}).get("epsilon_m", math.nan),
        "witness_velocity_m_per_s": summary["v_mid_final_m_per_s"],
        "eroded_at": {f"{ti * 1e6:.0f}": float(np.interp(ti, t, eroded)) if ti <= t[-1] * (1 + 1e-9)
                      else math.nan for ti in EROSION_TIMES_S},
        "eroded_30_to_40": (float(np.interp(40e-6, t, eroded) - np.interp(30e-6, t, eroded))
                            if t[-1] >= 40e-6 * (1 - 1e-6) else math.nan),
        "fragments": {int(n): summary["fragment_statistics_by_min_points"][str(n)]
                      for n in REPORTED_MIN_POINTS},
        "edge_fragments": int(edge.sum()),
        "edge_thickness_mean_m": mean_t,
        "edge_thickness_std_m": float(t_edge.std()) if len(t_edge) else math.nan,
        # nominal strains, as the paper (1.0 mm of 3 mm: 0.67 through the thickness, 0.33 uniform)
        "through_thickness_strain": 1 - mean_t / thickness0,
        "uniform_strain": 0.5 * (1 - mean_t / thickness0),
        "energy_balance_error_max": float(balance.max()),
        "wall_time_s": summary["wall_time_s"],
        "n_steps": summary["n_steps"],
    }


def _mm(x, digits=2):
    return "–" if not math.isfinite(x) else f"{x * 1e3:.{digits}f}"


def markdown_table(rows: list[dict]) -> str:
    """The docs/cap_case.md table of the runs (coarse to fine), with the observed order of the
    witness velocity over the three finest when there are three or more."""
    rows = sorted(rows, key=lambda r: -r["spacing_m"])
    head = ("| run | points | s / ε [mm] | witness [m/s] | eroded 10/20/30/40 µs [%] | "
            "30→40 µs [%] | fragments ≥2: n, mean ± std [mm] | ≥10 | ≥100 | "
            "edge fragments: n, t [mm] | strain thr. / uniform | energy error [%] | steps, wall [s] |")
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for r in rows:
        e = r["eroded_at"]
        fr = []
        for n in REPORTED_MIN_POINTS:
            s = r["fragments"][n]
            fr.append(f"{s['fragments']}, {s['disk_radius_mean_mm']:.2f} ± {s['disk_radius_std_mm']:.2f}"
                      if s["fragments"] else "0")
        lines.append(
            f"| {Path(r['run']).name} | {r['n_material_points']:,} | {_mm(r['spacing_m'], 3)} / "
            f"{_mm(r['epsilon_m'], 3)} | {r['witness_velocity_m_per_s']:.0f} | "
            + "/".join("–" if not math.isfinite(v) else f"{100 * v:.1f}" for v in e.values())
            + f" | {100 * r['eroded_30_to_40']:.1f} | " + " | ".join(fr)
            + f" | {r['edge_fragments']}, {_mm(r['edge_thickness_mean_m'])} ± "
              f"{_mm(r['edge_thickness_std_m'])} | {r['through_thickness_strain']:.2f} / "
              f"{r['uniform_strain']:.2f} | {100 * r['energy_balance_error_max']:.2f} | "
              f"{r['n_steps']:,}, {r['wall_time_s']:.0f} |")
    if len(rows) >= 3:
        finest = rows[-3:]
        p = observed_order([r["spacing_m"] for r in finest],
                           [r["witness_velocity_m_per_s"] for r in finest])
        lines.append("")
        lines.append(f"Observed order of the witness velocity over the three finest runs: "
                     f"{'none (no monotone asymptotic range)' if not math.isfinite(p) else f'{p:.2f}'}"
                     " (paper: 1.58).")
    return "\n".join(lines)


def plot(rows: list[dict], path, reference: dict | None = None) -> Path:
    """Witness velocity, eroded fraction at 40 µs and mean fragment radius against the spacing."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(rows, key=lambda r: -r["spacing_m"])
    h = np.array([r["spacing_m"] for r in rows]) * 1e3
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    axes[0].plot(h, [r["witness_velocity_m_per_s"] for r in rows], "o-", label="pyotm")
    axes[0].axhspan(1620, 1980, color="0.85", label="experiment 1.8 km/s ± 10 %")
    axes[0].set_ylabel("witness terminal velocity [m/s]")
    for t in ("20", "30", "40"):
        axes[1].plot(h, [100 * r["eroded_at"][t] for r in rows], "o-", label=f"{t} µs")
    axes[1].axhline(40, color="k", ls="--", label="paper ≈ 40 %")
    axes[1].set_ylabel("eroded mass [%]")
    for n in REPORTED_MIN_POINTS:
        axes[2].plot(h, [r["fragments"][n]["disk_radius_mean_mm"] for r in rows], "o-",
                     label=f"≥ {n} points")
    axes[2].axhspan(6.95 - 2.47, 6.95 + 2.47, color="0.85", label="experiment 6.95 ± 2.47 mm")
    axes[2].set_ylabel("mean fragment disk radius [mm]")
    for ax in axes:
        ax.set_xlabel("material-point spacing s [mm]")
        ax.invert_xaxis()
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

"""Fit the decay constant c of the calibrated drive (eq. 8) so that the witness terminal
velocity, eq. (14), is the measured 1.8 km/s (Campbell et al. 2007), by the secant method on
full simulations (scipy.optimize.root_scalar).

    python examples/calibrate_drive.py --resolution default --out runs/calibration
    python examples/calibrate_drive.py --config my.toml   # e.g. another [erosion] or [material]

Each evaluation is one run of the cap to --t-end with the configuration of --config (default:
pyotm's defaults) and the drive's c set; the terminal velocity is the mean witness velocity over
the last 10% of the time its nodes carry mass. The result goes into pyotm/drive.py
(CALIBRATED_C) and docs/drive.md, with the runs it took.
"""

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.optimize import root_scalar

from pyotm import config as configuration
from pyotm.cases.cap import problem as cap_problem
from pyotm.drive import CALIBRATED_C
from pyotm.output.series import read_csv_series
from pyotm.run import run_case

TARGET = 1800.0  # m/s


def terminal_velocity(run_dir: Path) -> float:
    """Mean witness velocity over the last 10 % of the time the witness nodes carry mass (the
    velocity is NaN once every point around them has been discarded)."""
    series = read_csv_series(run_dir / "velocity.csv")
    t, v = series["t_s"], series["v_mid_m_per_s"]
    carried = np.isfinite(v)
    if not carried.any():
        raise SystemExit(f"{run_dir}: the witness nodes never carried mass")
    return float(v[carried & (t >= 0.9 * t[carried][-1])].mean())


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", help="TOML configuration of the runs (docs/config.md)")
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--t-end", type=float, default=40.0, help="µs")
    parser.add_argument("--threads", type=int)
    parser.add_argument("--out", default="runs/calibration")
    parser.add_argument("--c0", type=float, default=CALIBRATED_C, help="first guess of c")
    args = parser.parse_args()
    out = Path(args.out)
    history = []

    def velocity_of(c: float) -> float:
        config = configuration.load_toml(args.config) if args.config else configuration.defaults()
        config["resolution"]["preset"] = args.resolution
        config["drive"].update(mode="paper-literal", c=float(c))
        config["run"].update(t_end_s=args.t_end * 1e-6, frames=1, threads=args.threads)
        run_dir = out / f"c_{c:.2f}"
        run_case(configuration.validate(config), cap_problem.build, run_dir, overwrite=True, progress=False)
        v = terminal_velocity(run_dir)
        history.append({"c": float(c), "terminal_velocity_m_per_s": v, "run": str(run_dir),
                        "config": args.config, "resolution": args.resolution})
        print(f"c = {c:.3f}: terminal witness velocity {v:.1f} m/s")
        (out / "calibration.json").write_text(json.dumps(history, indent=2))
        return v - TARGET

    result = root_scalar(velocity_of, x0=args.c0, x1=0.8 * args.c0, method="secant", xtol=1.0, rtol=1e-3)
    print(f"fitted c = {result.root:.2f} after {len(history)} runs ({'converged' if result.converged else result.flag})")


if __name__ == "__main__":
    main()

"""The throughput of a finished (or stopped) run, window by window between its frames.

    python benchmarks/run_windows.py RUN_DIR [--every 2]

A window's wall time is the time between the files of two frames (their modification times),
its steps those of ``energies.csv`` in it; ``--every k`` joins k frame intervals into one
window. Besides the material-point steps per second of the whole body (the figure of
``summary.json``), it prints those of the live points: a discarded point leaves every kernel's
loop, so a run that erodes more is cheaper per material point of the body, and two
resolutions compare only per live point. The live fraction of a step is one minus the
discarded fraction of ``erosion.csv`` (of the mass, which the cap's points share about
equally). The last window holds the end-of-run analysis of a finished run.
"""

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def windows(run: Path, every: int = 1) -> list[dict]:
    summary = run / "summary.json"
    frames = sorted((run / "frames").glob("*_nodes_*.vtu"))
    if len(frames) < 2:
        raise SystemExit(f"{run}: fewer than two frames")
    wall = np.array([f.stat().st_mtime for f in frames])
    frame_times = np.array([_frame_time(run, f) for f in frames])
    step_times = _column(run / "energies.csv", "t_s")[1:]  # the row at t = 0 is no step
    erosion_t = _column(run / "erosion.csv", "t_s")
    discarded = _column(run / "erosion.csv", "discarded_mass_fraction")
    live = 1.0 - np.interp(step_times, erosion_t, discarded)
    n_points = (json.loads(summary.read_text())["n_material_points"] if summary.is_file()
                else _points_of_frame(frames[0]))
    rows = []
    for i in range(0, len(frames) - 1, every):
        j = min(i + every, len(frames) - 1)
        t0, t1 = frame_times[i], frame_times[j]
        inside = (step_times > t0 * (1 + 1e-12)) & (step_times <= t1 * (1 + 1e-12))
        seconds = wall[j] - wall[i]
        steps = int(np.count_nonzero(inside))
        rows.append({"t0_us": t0 * 1e6, "t1_us": t1 * 1e6, "steps": steps, "wall_s": seconds,
                     "mp_steps_per_s": n_points * steps / seconds,
                     "live_mp_steps_per_s": n_points * float(live[inside].sum()) / seconds,
                     "live_fraction": float(live[inside].mean()) if steps else float("nan")})
    return rows


def _column(path: Path, name: str) -> np.ndarray:
    with open(path, newline="") as handle:
        return np.array([float(row[name]) for row in csv.DictReader(handle)])


def _frame_time(run: Path, frame: Path) -> float:
    """The time of ``frame`` from the run's .pvd (the collection lists every frame's file)."""
    import xml.etree.ElementTree as ET

    for pvd in run.glob("*.pvd"):
        for data in ET.parse(pvd).getroot().iter("DataSet"):
            if Path(data.get("file")).name == frame.name:
                return float(data.get("timestep"))
    raise SystemExit(f"{frame.name} is not in the run's .pvd")


def _points_of_frame(frame: Path) -> int:
    """The material points of a run without summary.json, from the XML header of its first
    material-point frame (one process's ``.vtu``)."""
    import re

    mp = frame.with_name(frame.name.replace("_nodes_", "_mp_"))
    header = mp.read_bytes()[:4096].decode("ascii", "replace")
    return int(re.search(r'NumberOfPoints="(\d+)"', header)[1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--every", type=int, default=1, help="frame intervals per window")
    args = parser.parse_args(argv)
    rows = windows(args.run, args.every)
    print("| window [µs] | steps | wall [s] | MP-steps/s [10⁵] | live MP-steps/s [10⁵] | live |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['t0_us']:.0f}-{r['t1_us']:.0f} | {r['steps']} | {r['wall_s']:.1f} | "
              f"{r['mp_steps_per_s'] / 1e5:.2f} | {r['live_mp_steps_per_s'] / 1e5:.2f} | "
              f"{r['live_fraction']:.3f} |")
    steps = sum(r["steps"] for r in rows)
    wall = sum(r["wall_s"] for r in rows)
    mean = lambda key: sum(r[key] * r["wall_s"] for r in rows) / wall
    print(f"\nbetween the first and the last frame: {steps} steps in {wall:.1f} s, "
          f"{mean('mp_steps_per_s') / 1e5:.2f} × 10⁵ MP-steps/s, "
          f"{mean('live_mp_steps_per_s') / 1e5:.2f} × 10⁵ live")


if __name__ == "__main__":
    main()

"""The Kalthoff–Winkler plate's observer: the crack that leaves the notch tip."""

from __future__ import annotations

import math

import numpy as np

from ...output.rundir import atomic_path
from ...output.series import CsvSeries, read_csv_series

CRACK_COLUMNS = ["t_s", "x_m", "y_m"]


class CrackPath:
    """``crack.csv``: time and in-plane position (at failure) of every point that fails after
    t = 0 (in the brittle plate the points move by ~v0 t, about 1 mm, while the crack runs
    tens of mm); at the end ``crack_path.png``.

    The failed points are sorted by where they are relative to the notch tip (x_t, y_t) and the
    notch row (|y - y_t| < h/2, h the cell spacing): *flank* points (x < x_t: along the notch's
    faces), the *lower* ones (x >= x_t, below the notch row: towards the symmetry plane) and the
    *upper* ones (x >= x_t, above it: the unstruck side, where the experiment's crack runs). The
    *crack* is the upper points connected to the tip: seeded by those within 2 h of the tip,
    grown through upper points closer than ``link`` (the ball radius eps) to one already in it.

    Summary: ``crack_initiation_time_us`` (the first failure within 2 h of the tip, any side),
    ``first_failure_time_us`` (the first failure anywhere), ``crack_angle_deg`` (the direction,
    from the notch direction +x, of the line through the tip that fits the crack's points best in
    least squares: the principal axis of sum d d^T, d = point - tip), ``crack_angle_near_tip_deg``
    (the same over the crack's points within ``NEAR_TIP`` of the tip), ``crack_length_mm`` (the
    farthest crack point from the tip), ``crack_end_x_mm``, ``crack_end_y_mm`` (that point),
    ``crack_chord_angle_deg`` (of the chord from the tip to it),
    ``n_crack_points``, and the counts ``n_failed_upper``, ``n_failed_lower``,
    ``n_failed_flanks``."""

    outputs = ("crack.csv", "crack_path.png")
    #: radius of the near-tip angle fit [m]
    NEAR_TIP = 0.02

    def __init__(self, tip, size: float, spacing: float, notch_xy: np.ndarray,
                 link: float | None = None):
        self.tip, self.size, self.spacing = np.asarray(tip, dtype=float), size, spacing
        self.link = float(spacing if link is None else link)
        self.notch_xy = np.asarray(notch_xy, dtype=float).copy()

    def start(self, sim, out, resume_from):
        self.series = CsvSeries(out / "crack.csv", CRACK_COLUMNS, resume_from=resume_from)
        self.failed = sim.material_points.failed.copy()

    def after_step(self, sim, t_before):
        mp = sim.material_points
        new = np.flatnonzero(mp.failed & ~self.failed)
        # every rank's new failures, in the order of the body's points
        ids = sim.ranks.concatenate(sim.global_ids(new))
        x, y = (sim.ranks.concatenate(mp.x[new, k]) for k in (0, 1))
        for i in np.argsort(ids, kind="stable"):
            self.series.append({"t_s": sim.time, "x_m": x[i], "y_m": y[i]})
        self.failed = mp.failed.copy()

    def close(self):
        self.series.close()

    def sides(self, xy: np.ndarray) -> dict[str, np.ndarray]:
        """Bool masks ``flanks``, ``lower``, ``upper`` of the points ``xy`` (N, 2) [m]."""
        ahead = xy[:, 0] >= self.tip[0]
        return {"flanks": ~ahead, "lower": ahead & (xy[:, 1] < self.tip[1] - 0.5 * self.spacing),
                "upper": ahead & (xy[:, 1] > self.tip[1] + 0.5 * self.spacing)}

    def crack(self, xy: np.ndarray) -> np.ndarray:
        """Bool mask of the points of ``xy`` (N, 2) [m] of the crack (the class's docstring)."""
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        upper = self.sides(xy)["upper"]
        on = np.zeros(len(xy), dtype=bool)
        seeds = upper & (np.hypot(*(xy - self.tip).T) <= 2.0 * self.spacing)
        if not seeds.any():
            return on
        pts = xy[upper]
        graph = cKDTree(pts).sparse_distance_matrix(cKDTree(pts), self.link,
                                                    output_type="coo_matrix")
        _, label = connected_components(graph, directed=False)
        on[upper] = np.isin(label, np.unique(label[seeds[upper]]))
        return on

    @staticmethod
    def fit_angle(d: np.ndarray) -> float | None:
        """Angle [deg] from +x of the line through the origin fitting the points ``d`` (N, 2)
        best (least squares, perpendicular distances), oriented towards the points."""
        if len(d) < 2:
            return None
        _, v = np.linalg.eigh(d.T @ d)
        direction = v[:, -1] * (np.sign(np.sum(d @ v[:, -1])) or 1.0)
        return math.degrees(math.atan2(direction[1], direction[0]))

    def finish(self, sim, end):
        rows = read_csv_series(end.out / "crack.csv")
        t, xy = rows["t_s"], np.column_stack([rows["x_m"], rows["y_m"]])
        d = xy - self.tip
        r = np.hypot(*d.T)
        near = r <= 2.0 * self.spacing
        crack = self.crack(xy)
        end_point = xy[crack][np.argmax(r[crack])] if crack.any() else (None, None)
        summary = {"crack_initiation_time_us": float(t[near].min() * 1e6) if near.any() else None,
                   "first_failure_time_us": float(t.min() * 1e6) if len(t) else None,
                   "crack_angle_deg": self.fit_angle(d[crack]),
                   "crack_angle_near_tip_deg": self.fit_angle(d[crack & (r <= self.NEAR_TIP)]),
                   "crack_length_mm": float(r[crack].max() * 1e3) if crack.any() else 0.0,
                   "crack_end_x_mm": None if end_point[0] is None else float(end_point[0] * 1e3),
                   "crack_end_y_mm": None if end_point[1] is None else float(end_point[1] * 1e3),
                   "crack_chord_angle_deg": None if end_point[0] is None else math.degrees(
                       math.atan2(end_point[1] - self.tip[1], end_point[0] - self.tip[0])),
                   "n_crack_points": int(crack.sum()),
                   **{f"n_failed_{k}": int(m.sum()) for k, m in self.sides(xy).items()}}
        self._plot(end.out / "crack_path.png", t, xy, crack, summary)
        return summary

    def _plot(self, path, t, xy, crack, summary):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 5))
        notch = self.notch_xy * 1e3
        ax.plot(notch[:, 0], notch[:, 1], "s", color="0.6", ms=2, label="notch (eroded at t = 0)")
        if len(t):
            sc = ax.scatter(xy[crack, 0] * 1e3, xy[crack, 1] * 1e3, c=t[crack] * 1e6, s=6,
                            cmap="viridis", vmin=t.min() * 1e6, vmax=t.max() * 1e6,
                            label="crack (upper side, from the tip)")
            if (~crack).any():
                ax.scatter(xy[~crack, 0] * 1e3, xy[~crack, 1] * 1e3, c=t[~crack] * 1e6, s=6,
                           marker="x", cmap="viridis", vmin=t.min() * 1e6, vmax=t.max() * 1e6,
                           label="other failed points")
            fig.colorbar(sc, ax=ax, label="failure time [µs]", shrink=0.8)
        for angle, style, label in ((70.0, "k--", "experiment, 70°"),
                                    (summary["crack_angle_deg"], "r:", "fit to the crack")):
            if angle is not None:
                end = self.tip + self.size * np.array([math.cos(math.radians(angle)),
                                                       math.sin(math.radians(angle))])
                ax.plot([self.tip[0] * 1e3, end[0] * 1e3], [self.tip[1] * 1e3, end[1] * 1e3],
                        style, lw=1, label=label)
        ax.set(xlim=(0, self.size * 1e3), ylim=(0, self.size * 1e3), aspect="equal",
               xlabel="x [mm] (struck edge at x = 0)", ylabel="y [mm] (symmetry plane y = 0)",
               title="Kalthoff-Winkler: crack path (positions at failure)")
        ax.legend(loc="upper left", fontsize=7)
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)

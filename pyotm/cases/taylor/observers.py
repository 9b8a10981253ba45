"""The Taylor bar's observers (:mod:`pyotm.observers` protocol): the force of the rigid wall and
the shape of the bar (length, impact-face radius, final profile)."""

from __future__ import annotations

import numpy as np

from ...output.rundir import atomic_path, atomic_write
from ...output.series import CsvSeries, read_csv_series

WALL_COLUMNS = ["t_s", "wall_force_N", "wall_impulse_N_s"]
SHAPE_COLUMNS = ["t_s", "length_m", "impact_face_radius_m"]


class WallForce:
    """``wall_force.csv``: the wall's normal force on the body, mean over each step [N] (at the
    step's middle), and its impulse since t = 0 [N s], both times ``scale`` (the symmetry factor
    of a model of part of the body); summary: ``wall_impulse_N_s`` and ``peak_wall_force_N``."""

    outputs = ("wall_force.csv",)

    def __init__(self, wall, scale: float = 1.0):
        self.wall, self.scale = wall, scale

    def start(self, sim, out, resume_from):
        self.series = CsvSeries(out / "wall_force.csv", WALL_COLUMNS, resume_from=resume_from)
        self.impulse = 0.0
        if resume_from is not None:  # the impulse up to the checkpoint is the last kept row's
            kept = read_csv_series(out / "wall_force.csv")["wall_impulse_N_s"]
            self.impulse = float(kept[-1]) if len(kept) else 0.0

    def after_step(self, sim, t_before):
        n = self.wall.normal
        self.impulse += self.scale * float(self.wall.step_impulse @ n)
        self.series.append({"t_s": 0.5 * (t_before + sim.time),
                            "wall_force_N": self.scale * float(self.wall.force @ n),
                            "wall_impulse_N_s": self.impulse})

    def close(self):
        self.series.close()

    def finish(self, sim, end):
        rows = read_csv_series(end.out / "wall_force.csv")
        force = rows["wall_force_N"]
        return {"wall_impulse_N_s": float(rows["wall_impulse_N_s"][-1]) if len(force) else 0.0,
                "peak_wall_force_N": float(force.max()) if len(force) else 0.0}


def bar_shape(nodes, wall, face: np.ndarray) -> tuple[float, float]:
    """(length, impact-face radius) [m] of the bar: the distance from its lowest to its highest
    node along the wall normal (nodes that carry mass), and the largest distance from the axis
    (the wall normal through the origin) of the nodes ``face`` of the initial impact face (the
    radius of its outer edge, on the wall or, where the rim curls or the bar springs back off
    the wall, just above it)."""
    carried = nodes.mass > 0
    gap = wall.gap(nodes.x[carried])
    n = wall.normal
    x = nodes.x[face]
    r = np.linalg.norm(x - np.outer(x @ n, n), axis=1)
    return float(gap.max() - gap.min()), float(r.max())


def profile(nodes, wall, layer: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bar's outline, one point per layer of nodes of the mesh (``layer`` (N,): the layer of
    each node, counted from the impact face): the distance from the wall and the distance from
    the axis of the layer's node farthest from the axis [m], layers with no mass left out."""
    n = wall.normal
    x = nodes.x
    z = wall.gap(x)
    r = np.linalg.norm(x - np.outer(x @ n, n), axis=1)
    carried = nodes.mass > 0
    points = []
    for k in np.unique(layer[carried]):
        members = np.flatnonzero((layer == k) & carried)
        outer = members[np.argmax(r[members])]
        points.append((z[outer], r[outer]))
    points = np.array(points).reshape(-1, 2)
    return points[:, 0], points[:, 1]


class TaylorShape:
    """``shape.csv``: the bar's length and impact-face radius after every step (:func:`bar_shape`);
    at the end ``profile.csv`` and ``profile.png`` (the final outline, :func:`profile` over the
    node layers ``layer``, against the initial one);
    summary: ``final_length_mm``, ``impact_face_radius_mm``, ``max_plastic_strain``."""

    outputs = ("shape.csv", "profile.csv", "profile.png")

    def __init__(self, wall, length0: float, radius0: float, layer: np.ndarray):
        self.wall, self.length0, self.radius0 = wall, length0, radius0
        self.layer = layer
        self.face = np.flatnonzero(layer == 0)

    def start(self, sim, out, resume_from):
        self.series = CsvSeries(out / "shape.csv", SHAPE_COLUMNS, resume_from=resume_from)
        self.last = self.length0

    def after_step(self, sim, t_before):
        sim.whole_nodes()  # the shape reads every node
        length, face = bar_shape(sim.nodes, self.wall, self.face)
        self.series.append({"t_s": sim.time, "length_m": length, "impact_face_radius_m": face})
        self.last = length

    def progress(self) -> str:
        return f"length {self.last * 1e3:.2f} mm"

    def close(self):
        self.series.close()

    def on_every_rank_at_end(self, sim):
        """The largest plastic strain of the points of every rank (None for a material without
        one), the entry of a run that finished."""
        eps = sim.material_points.internal.get("plastic_strain")
        largest = float(eps.max()) if eps is not None and len(eps) else -np.inf
        self.max_plastic_strain = None if eps is None else -sim.ranks.min(-largest)

    def finish(self, sim, end):
        if end.status == "finished":
            max_plastic_strain = self.max_plastic_strain
        else:  # the last good state's, the whole body
            eps = end.material_points.internal.get("plastic_strain")
            max_plastic_strain = None if eps is None else float(eps.max())
        length, face = bar_shape(sim.nodes, self.wall, self.face)
        z, r = profile(sim.nodes, self.wall, self.layer)
        with atomic_write(end.out / "profile.csv", "w", encoding="utf-8") as handle:
            handle.write("z_m,radius_m\n" + "".join(f"{float(a)!r},{float(b)!r}\n"
                                                  for a, b in zip(z, r)))
        self._plot(end.out / "profile.png", z, r, sim.time)
        return {"final_length_mm": length * 1e3, "impact_face_radius_mm": face * 1e3,
                "max_plastic_strain": max_plastic_strain}

    def _plot(self, path, z, r, t):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(4, 6))
        for sign in (1, -1):
            ax.plot(sign * r * 1e3, z * 1e3, "C0", label="pyotm" if sign > 0 else None)
            ax.plot(sign * np.array([self.radius0, self.radius0]) * 1e3,
                    [0, self.length0 * 1e3], "k:", label="initial" if sign > 0 else None)
        ax.axhline(0, color="k", lw=2)
        ax.set(xlabel="radius [mm]", ylabel="distance from the wall [mm]", aspect="equal",
               title=f"Taylor bar at t = {t * 1e6:.1f} µs")
        ax.legend(loc="upper right")
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)

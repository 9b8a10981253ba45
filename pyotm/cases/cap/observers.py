"""The cap's own observers (:mod:`pyotm.observers` protocol): the witness velocity of eq. (14)
and the fragments of paper §4."""

from __future__ import annotations

import logging

import numpy as np

from ...distributed_fragments import body_fragments
from ...fragments import REPORTED_MIN_POINTS, find_fragments
from ...output.rundir import atomic_write
from ...output.series import CsvSeries, read_csv_series

log = logging.getLogger("pyotm.run")

VELOCITY_COLUMNS = ["t_s", "v_mid_m_per_s"]


def witness_velocity(sim, nodes: np.ndarray, axis: np.ndarray) -> float:
    """Eq. (14): momentum-weighted axial velocity of the witness ``nodes`` [m/s] along the unit
    vector ``axis``; NaN once no mass is left on them (the material of the witness ring has been
    eroded and discarded). Every rank calls it: each adds up the nodes it owns."""
    own = nodes[sim.owns_nodes(nodes)]
    m = sim.nodes.mass[own]
    total, momentum = sim.ranks.sums(np.sum(m), np.sum(m * (sim.nodes.v[own] @ axis)))
    return momentum / total if total > 0 else float("nan")


class WitnessVelocity:
    """``velocity.csv``: the witness velocity of eq. (14) at the middle of every step; summary:
    ``v_mid_final_m_per_s`` (the last finite value) and ``witness_eroded``."""

    outputs = ("velocity.csv",)

    def __init__(self, nodes: np.ndarray, axis: np.ndarray):
        self.nodes, self.axis = nodes, axis

    def start(self, sim, out, resume_from):
        self.series = CsvSeries(out / "velocity.csv", VELOCITY_COLUMNS, resume_from=resume_from)
        self.lost = False

    def after_step(self, sim, t_before):
        v_mid = witness_velocity(sim, self.nodes, self.axis)
        if np.isnan(v_mid) and not self.lost:
            self.lost = True
            log.warning("no mass is left on the witness nodes at t = %.3e s: their material has "
                        "been eroded and discarded; velocity.csv records NaN from now on",
                        sim.time)
        self.series.append({"t_s": 0.5 * (t_before + sim.time), "v_mid_m_per_s": v_mid})

    def close(self):
        self.series.close()

    def finish(self, sim, end):
        rows = read_csv_series(end.out / "velocity.csv")["v_mid_m_per_s"]
        finite = rows[np.isfinite(rows)]
        return {"v_mid_final_m_per_s": float(finite[-1]) if len(finite) else None,
                "witness_eroded": bool(len(rows) and not np.isfinite(rows[-1]))}


class Fragments:
    """``fragments.csv`` at the end of the run (paper §4, :mod:`pyotm.fragments`) from the last
    good state, the fragment of each point in the last frame (``fragment_id``); summary: the
    count and disk-radius statistics [mm], overall and by fragment size. A distributed run
    that finishes labels the fragments across its ranks and makes their table from the ranks'
    own points (every rank holds it, and the labels of its points for its piece of the last
    frame); rank 0 writes it."""

    outputs = ("fragments.csv",)

    def start(self, sim, out, resume_from):
        self.final_frame_fields = {}
        self.fragments = None

    def after_step(self, sim, t_before):
        pass

    def close(self):
        pass

    def on_every_rank_at_end(self, sim):
        """In a distributed run, the fragments of the ranks' points labelled across the ranks
        (:func:`pyotm.distributed_fragments.fragment_components`) and their table
        (``find_fragments(..., ranks=...)``)."""
        if not sim.distributed:
            return
        self.fragments = body_fragments(sim)
        self.final_frame_fields = {"fragment_id": self.fragments.labels}

    def finish(self, sim, end):
        fragments = self.fragments if end.status == "finished" else None
        if fragments is None:  # one process, or the last good state of a failed run: whole
            mp = end.material_points
            fragments = find_fragments(mp.x, mp.volume, mp.failed)
            self.final_frame_fields = {"fragment_id": fragments.labels}
        with atomic_write(end.out / "fragments.csv", "w", encoding="utf-8") as handle:
            handle.write(fragments.table())
        stats = fragments.statistics()
        return {
            "fragment_radius_mean_mm": stats["disk_radius_mean"] * 1e3,
            "fragment_radius_std_mm": stats["disk_radius_std"] * 1e3,
            "n_fragments": stats["fragments"],
            "n_single_point_fragments": stats["single_point_fragments"],
            "fragment_radius_volume_weighted_mm": stats["disk_radius_volume_weighted_mean"] * 1e3,
            "fragment_statistics_by_min_points": {n: _statistics_mm(fragments, n)
                                                  for n in REPORTED_MIN_POINTS},
        }


def _statistics_mm(fragments, min_points: int) -> dict:
    """Count and disk-radius statistics [mm] of the fragments of at least ``min_points`` points."""
    stats = fragments.statistics(min_points)
    return {"fragments": stats["fragments"],
            **{f"{key}_mm": stats[key] * 1e3
               for key in ("disk_radius_mean", "disk_radius_std", "disk_radius_volume_weighted_mean")}}

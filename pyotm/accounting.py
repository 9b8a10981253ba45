"""What a run costs, over all its parts and all its ranks: wall time, phase times and the
neighbour-list counters of ``summary.json`` and of the run record in each checkpoint.

Each rank times its own phases and counts its own list builds (a rank rebuilds the nodal lists
of its own points when they go stale). The run's figure is the largest over the ranks: the
slowest rank's time in each phase, which the others wait for at the next collective, and the
counts of the rank that rebuilt most, so that one rank gives what one process gives.
``per_mpi_rank`` keeps every rank's own figures beside them. A resumed run adds these figures
to those its checkpoint recorded; the ranks' own figures carry on where the resume has the
ranks of the checkpoint, and count from the resume (``since_s``, the simulated time they start
at) where it has another number.
"""

from __future__ import annotations

import time as wall_clock

#: the counters a rank keeps of its own lists
COUNTERS = ("neighbour_list_builds", "neighbour_list_checks", "epsilon_list_builds",
            "neighbour_list_partial_builds")


def combined(base: dict, parts: list[dict]) -> dict:
    """The run's figures: ``base`` (what a checkpoint recorded, :meth:`RunAccounting.from_record`)
    plus, for each figure, the largest of the ranks' ``parts`` (each with ``wall_time_s``,
    ``phase_seconds`` and the :data:`COUNTERS`; a counter None where the run has no such lists).
    The phases in the order they first appear in the base, then in the parts."""
    phases = dict(base["phase_seconds"])
    for part in parts:
        for phase in part["phase_seconds"]:
            phases.setdefault(phase, 0.0)
    for phase in phases:
        phases[phase] += max(part["phase_seconds"].get(phase, 0.0) for part in parts)
    totals = {"wall_time_s": base["wall_time_s"] + max(part["wall_time_s"] for part in parts),
              "phase_seconds": phases}
    for key in COUNTERS:
        counts = [part[key] for part in parts if part[key] is not None]
        totals[key] = None if not counts else (base.get(key) or 0) + max(counts)
    return totals


def per_rank(base: dict | None, parts: list[dict], since_s: float) -> dict:
    """Every rank's own figures, lists in rank order: ``base`` (the recorded ``per_mpi_rank`` of
    as many ranks, or None: they count from ``since_s``) plus the ranks' ``parts``."""
    size = len(parts)
    if base is None:
        base = {"since_s": since_s, "wall_time_s": [0.0] * size, "phase_seconds": {},
                **{key: [0] * size for key in COUNTERS}}
    phases = {phase: list(seconds) for phase, seconds in base["phase_seconds"].items()}
    for part in parts:
        for phase in part["phase_seconds"]:
            phases.setdefault(phase, [0.0] * size)
    for phase, seconds in phases.items():
        phases[phase] = [s + part["phase_seconds"].get(phase, 0.0)
                         for s, part in zip(seconds, parts)]
    own = {"since_s": base["since_s"],
           "wall_time_s": [w + part["wall_time_s"] for w, part in zip(base["wall_time_s"], parts)],
           "phase_seconds": phases}
    for key in COUNTERS:
        own[key] = (None if parts[0][key] is None else
                    [(b or 0) + part[key] for b, part in zip(base.get(key, [0] * size), parts)])
    return own


class RunAccounting:
    """The figures of a run (``sim``, a Simulation) resumed from the run ``record`` of its
    checkpoint (None: a new run), to which this process adds its own since it started."""

    def __init__(self, sim, record: dict | None):
        self.sim = sim
        self.base = self.from_record(record)
        recorded = (record or {}).get("per_mpi_rank")
        same_ranks = recorded is not None and len(recorded["wall_time_s"]) == sim.ranks.size
        self.base_per_rank = recorded if same_ranks else None
        self.since_s = sim.time
        self.started = wall_clock.perf_counter()

    @staticmethod
    def from_record(record: dict | None) -> dict:
        record = record or {}
        return {"wall_time_s": float(record.get("wall_time_s", 0.0)),
                "phase_seconds": dict(record.get("phase_seconds", {})),
                **{key: record.get(key, 0) for key in COUNTERS}}

    def own(self) -> dict:
        """This process's figures since it started."""
        sim = self.sim
        erosion = sim.problem.erosion
        return {"wall_time_s": wall_clock.perf_counter() - self.started,
                "phase_seconds": dict(sim.timings),
                "neighbour_list_builds": sim.neighbourhoods.builds,
                "neighbour_list_checks": sim.neighbourhoods.checks,
                "epsilon_list_builds": None if erosion is None else erosion.neighbours.builds,
                "neighbour_list_partial_builds": sim.neighbourhoods.partial_builds}

    def totals(self, collective: bool = True) -> dict:
        """The run's figures (:func:`combined`), with ``per_mpi_rank`` (:func:`per_rank`; None
        on one rank). Every rank calls it at the same point of the run, for it gathers every
        rank's figures; ``collective=False`` on a rank that stops alone (the others wait in a
        collective of the step): its own figures, without ``per_mpi_rank``."""
        ranks = self.sim.ranks
        parts = ranks.allgather(self.own()) if collective else [self.own()]
        totals = combined(self.base, parts)
        totals["per_mpi_rank"] = (per_rank(self.base_per_rank, parts, self.since_s)
                                  if collective and ranks.size > 1 else None)
        return totals

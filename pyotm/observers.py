"""Observers: what a run records, as small objects the time loop calls (after PySPH's
``Tool`` / ``post_step`` hooks).

An observer implements

- ``start(sim, out, resume_from)``: open its files in the run directory ``out``; ``resume_from``
  is the time of the checkpoint a resumed run continues from (its rows after that time are
  dropped), or None for a new run at t = 0;
- ``after_step(sim, t_before)``: record the step from ``t_before`` to ``sim.time`` [s];
- ``close()``: release its files (called however the loop ends);
- ``finish(sim, end) -> dict``: the entries it adds to ``summary.json`` (units in the names) at
  the end of a run (:class:`RunEnd`); it may write its own tables and plots there.

In a distributed run (:mod:`pyotm.distributed`) every rank calls ``start``, ``after_step`` and
``close`` with its own points (a sum over them goes through ``sim.ranks.sums``), rank 0 alone
``finish``. ``end.material_points`` is the whole body in one process and, where a run failed,
the last good checkpoint's whole body; at the end of a distributed run that finished it is None
(no rank holds the body): what an observer needs of every rank's points it reduces in
``on_every_rank_at_end``.
Optional: ``final_frame_fields`` (a dict of material-point fields added to the last VTK frame:
of the whole body, set by ``finish``, in one process; of this rank's points, set by
``on_every_rank_at_end``, on every rank of a distributed run, each of which writes its piece of
that frame before rank 0's ``finish``), ``progress() -> str`` (shown after the progress bar) and
``on_every_rank_at_end(sim)``: called on every rank, with its own points, after the last step of
a run that finished and before rank 0's ``finish`` (the place for a collective over the ranks'
points, such as the fragments' labels and table across ranks; one process calls it too).
This module holds the observers every case may use: the energy balance (``energies.csv``,
always recorded) and the eroded and discarded mass fractions (``erosion.csv``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from .output.series import CsvSeries, read_csv_series

ENERGY_COLUMNS = ["t_s", "kinetic_J", "internal_work_J", "discarded_kinetic_J", "drive_work_J",
                  "stored_W_J", "plastic_work_J", "eroded_W_J"]
EROSION_COLUMNS = ["t_s", "eroded_mass_fraction", "discarded_mass_fraction"]


@dataclass
class RunEnd:
    """How a run ended: ``status`` ("finished" or "failed"), ``material_points`` of the last good
    state, the whole body (the last checkpoint's where the simulation failed; None at the end
    of a distributed run that finished), the run directory ``out``."""

    status: str
    material_points: object
    out: Path


class Observer(Protocol):
    def start(self, sim, out: Path, resume_from: float | None) -> None: ...

    def after_step(self, sim, t_before: float) -> None: ...

    def close(self) -> None: ...

    def finish(self, sim, end: RunEnd) -> dict: ...


def energy_row(sim) -> dict:
    """Energy balance at the start of the last step [J] (see ``Simulation.energies``).

    The balance is ``kinetic + internal_work + discarded_kinetic = drive_work`` (the work of
    the tractions and of the prescribed velocities, plus the initial energy); the last three
    columns break the internal work down for information: the energy density W the material
    reports and the plastic work of the intact points, and W of the points when they failed.
    """
    e = sim.energies
    mp = sim.material_points
    intact = ~mp.failed
    plastic = mp.internal.get("plastic_work")
    plastic = 0.0 if plastic is None else float(np.dot(mp.volume0[intact], plastic[intact]))
    plastic, eroded = sim.ranks.sums(plastic, sim.eroded_energy)  # every rank's points
    return {"t_s": e["time"], "kinetic_J": e["kinetic"], "internal_work_J": e["internal_work"],
            "discarded_kinetic_J": e["discarded_kinetic"], "drive_work_J": e["external_work"],
            "stored_W_J": e["internal"], "plastic_work_J": plastic, "eroded_W_J": eroded}


def erosion_row(sim) -> dict:
    """Mass fractions of the failed (eroded, eq. 5) and of the discarded points at the end of the
    last step [-]."""
    mp = sim.material_points
    total, failed, discarded = sim.ranks.sums(  # every rank's points
        np.sum(mp.mass), np.sum(mp.mass[mp.failed]), np.sum(mp.mass[sim.discarded]))
    return {"t_s": sim.time, "eroded_mass_fraction": failed / total,
            "discarded_mass_fraction": discarded / total}


class EnergyBalance:
    """``energies.csv``: the energy balance at the start of every step (:func:`energy_row`);
    summary: ``drive_work_J``, the work of the tractions and prescribed velocities at the last
    row."""

    outputs = ("energies.csv",)

    def start(self, sim, out, resume_from):
        # the balance a step records is at its start: the checkpoint's own time belongs to the next
        self.series = CsvSeries(out / "energies.csv", ENERGY_COLUMNS,
                                resume_from=None if resume_from is None
                                else np.nextafter(resume_from, -1.0))

    def after_step(self, sim, t_before):
        self.series.append(energy_row(sim))

    def close(self):
        self.series.close()

    def finish(self, sim, end):
        drive_work = read_csv_series(end.out / "energies.csv")["drive_work_J"]
        return {"drive_work_J": float(drive_work[-1]) if len(drive_work) else 0.0}


class ErosionFractions:
    """``erosion.csv``: eroded and discarded mass fractions at t = 0 and after every step
    (:func:`erosion_row`); summary: their values at the end."""

    outputs = ("erosion.csv",)

    def start(self, sim, out, resume_from):
        self.series = CsvSeries(out / "erosion.csv", EROSION_COLUMNS, resume_from=resume_from)
        self.last = erosion_row(sim)
        if resume_from is None:
            self.series.append(self.last)

    def after_step(self, sim, t_before):
        self.last = erosion_row(sim)
        self.series.append(self.last)

    def close(self):
        self.series.close()

    def progress(self) -> str:
        return f"eroded {self.last['eroded_mass_fraction']:.1%}"

    def finish(self, sim, end):
        # the row of the last step: the state has not changed since (and rank 0 alone
        # finishes a distributed run, so nothing here may gather from the ranks)
        return {"eroded_mass_fraction": self.last["eroded_mass_fraction"],
                "discarded_mass_fraction": self.last["discarded_mass_fraction"]}

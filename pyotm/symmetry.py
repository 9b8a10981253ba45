"""Symmetry planes: the nodes of a plane of mirror symmetry keep zero normal velocity.

A constraint of the :class:`~pyotm.solver.Problem` (``constraints``, the protocol of
:mod:`pyotm.rigid_wall`): a model of one sector of a body with mirror symmetry (the cap's
60-degree wedge, ``CapGeometry(sector_deg=60)``) is the whole body when the nodes on each cut
plane move in it, v . n = 0, and are free along it (the mirror image's tangential motion is the
same as theirs). Unlike a rigid wall, the constraint is bilateral: the plane holds tension
(the hoop stress of an expanding shell) as well as compression. It does no work (the normal
displacement of the nodes is zero), so the energy balance is unchanged; the reaction impulse it
applies is kept in :attr:`impulse` for the record.
"""

from __future__ import annotations

import numpy as np

from .rigid_wall import unit_normal


class SymmetryPlane:
    """The nodes ``nodes`` (ids) lie on a plane of mirror symmetry with unit ``normal``."""

    def __init__(self, nodes, normal):
        self.normal = unit_normal(normal, "SymmetryPlane")
        self.nodes = np.asarray(nodes, dtype=np.intp).reshape(-1)
        self.impulse = np.zeros(3)  # total reaction impulse on the body [N s]

    def constrain(self, x: np.ndarray, v: np.ndarray, mass: np.ndarray, dt: float,
                  owned=None) -> None:
        """Remove the normal component of the step's velocity ``v`` (N, 3) of the plane's nodes
        (in place) and book the impulse that takes at the nodes ``owned`` (N,) bool (None:
        all; :meth:`sum_over_ranks` adds the ranks')."""
        a = self.nodes
        vn = v[a] @ self.normal
        v[a] -= vn[:, None] * self.normal
        booked = a if owned is None else a[owned[a]]
        booked_vn = vn if owned is None else vn[owned[a]]
        self._step_normal_impulse = -float(np.sum(mass[booked] * booked_vn))
        self.impulse = self.impulse + self._step_normal_impulse * self.normal

    def sum_over_ranks(self, ranks) -> None:
        """The impulse of the last step summed over the ``ranks`` (each booked its own nodes')."""
        (total,) = ranks.sums(self._step_normal_impulse)
        self.impulse = self.impulse + (total - self._step_normal_impulse) * self.normal
        self._step_normal_impulse = total

"""A rigid, fixed, frictionless wall: the plane ``n . x = d`` that no node may cross.

A constraint of the :class:`~pyotm.solver.Problem` (``constraints``): in the nodal update of
Algorithm 1 (lines 2-3), after the velocities of the interval ``(t_k, t_k+1)`` are known and
before the nodes move, :meth:`RigidWall.constrain` raises the normal velocity of every node that
would end the step beyond the plane to the value that puts it on the plane,
``v . n = -(n . x - d) / dt`` (0 for a node on the plane), and leaves the tangential velocity as
it is (no friction). The mass-weighted velocity change is the impulse the wall applies to the
body in that step; :attr:`impulse` accumulates it, :attr:`force` is its mean over the last step.
The constraint is inelastic node by node: the normal velocity a node brings into contact is
lost, a discretisation loss of energy that vanishes with the node spacing (it appears in the
energy balance; tests/test_rigid_wall.py measures it on an elastic bar's bounce).
"""

from __future__ import annotations

import numpy as np


def unit_normal(normal, owner: str) -> np.ndarray:
    """``normal`` (3,) scaled to unit length; a zero or non-finite one is refused, naming
    ``owner`` (the constraint it is the plane of)."""
    normal = np.asarray(normal, dtype=np.float64).reshape(3)
    length = float(np.linalg.norm(normal))
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"{owner}: normal = {normal.tolist()} must be a non-zero vector")
    return normal / length


class RigidWall:
    """The plane through ``point`` [m] with unit ``normal`` pointing into the body's side."""

    def __init__(self, point, normal):
        self.normal = unit_normal(normal, "RigidWall")
        self.point = np.asarray(point, dtype=np.float64).reshape(3)
        self.offset = float(self.normal @ self.point)
        self.impulse = np.zeros(3)       # total impulse on the body [N s]
        self.step_impulse = np.zeros(3)  # impulse of the last step [N s]
        self.force = np.zeros(3)         # mean force of the last step on the body [N]
        self.contacts = 0                # nodes constrained in the last step

    def gap(self, x: np.ndarray) -> np.ndarray:
        """Signed distance of the points ``x`` (N,3) from the plane [m], > 0 on the body's side."""
        return x @ self.normal - self.offset

    def constrain(self, x: np.ndarray, v: np.ndarray, mass: np.ndarray, dt: float,
                  owned=None) -> None:
        """Make the velocities ``v`` (N,3) of the step ``dt`` [s] from the positions ``x`` keep
        every node on the body's side of the plane (in place); book the impulse of the nodes
        ``owned`` (N,) bool (None: all; a rank of a distributed run books its own nodes', and
        :meth:`sum_over_ranks` adds the ranks')."""
        vn = v @ self.normal
        floor = -self.gap(x) / dt
        hit = np.flatnonzero(vn < floor)
        dv = floor[hit] - vn[hit]
        v[hit] += dv[:, None] * self.normal
        if owned is not None:
            keep = owned[hit]
            hit, dv = hit[keep], dv[keep]
        m = mass[hit]
        self._step_normal_impulse = float(np.sum(m * dv))
        self.step_impulse = self._step_normal_impulse * self.normal
        self.impulse = self.impulse + self.step_impulse
        self.force = self.step_impulse / dt
        self.contacts = len(hit)
        self._dt = dt

    def sum_over_ranks(self, ranks) -> None:
        """The impulse, force and contacts of the last step summed over the ``ranks`` (each
        booked its own nodes'), the same on every rank."""
        normal_impulse, contacts = ranks.sums(self._step_normal_impulse, float(self.contacts))
        self.impulse = self.impulse - self.step_impulse + normal_impulse * self.normal
        self.step_impulse = normal_impulse * self.normal
        self.force = self.step_impulse / self._dt
        self.contacts = int(contacts)

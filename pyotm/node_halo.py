"""Ghost nodes of a distributed run (issue 12; docs/parallel.md, "Ghost nodes"): the exchanges
of a step in which each node is moved by one rank, its owner, instead of by every rank.

Nodes keep their global numbering on every rank; what a rank holds current is its own nodes
and its ghosts. :class:`NodeHalo` makes the two exchanges of a step, and a third at the steps
that need every node (:meth:`NodeHalo.gather_owned`):

- **forward** (:meth:`NodeHalo.forward`): each owner sends the values of its nodes (positions,
  velocities, ...) that lie within ``reach`` of the box bounding another rank's live points to
  that rank. With ``reach`` the Verlet radius of the nodal lists, these are all the nodes that
  the lists of that rank's points can hold now, and all that their displacement bound reads
  (a node within ``reach`` of a point in the box is within ``reach`` of the box): the same
  exact superset that :class:`~pyotm.distributed.PointHalo` sends of the points for eq. (3),
  taken at every step, so that a node that comes within reach is seen whatever it did before
  (the trap of a halo fixed at the last build, docs/parallel.md).
- **reverse** (:meth:`NodeHalo.sum_to_owners`): each rank sends its partial sums (the mass and
  force its points lump) at the nodes it touched and does not own to their owners, which add
  them in rank order: the same bits whatever the number of threads, and the sum of one process
  to round-off.

Every rank calls each, in the same order. They use the picklable collectives of
:class:`~pyotm.distributed.Ranks` (``allgather``, ``alltoall``), so that thread ranks test
them without MPI (tests/test_node_halo.py).
"""

from __future__ import annotations

import numpy as np

from . import _kernels


class NodeHalo:
    """Ghost nodes of this rank of ``ranks``: ``owner (N,)`` is the rank that owns each node
    (np.intc, the same on every rank), ``reach`` [m] the distance from the box of a rank's live
    points within which it needs the nodes. ``ghosts``: the global ids of the ghosts of the
    last :meth:`forward` (increasing)."""

    def __init__(self, ranks, owner: np.ndarray, reach: float):
        owner = np.asarray(owner)
        if owner.ndim != 1 or (len(owner) and not 0 <= owner.min() <= owner.max() < ranks.size):
            raise ValueError(f"owner must give each node a rank in [0, {ranks.size})")
        if not (np.isfinite(reach) and reach >= 0):
            raise ValueError(f"reach = {reach!r} must be a finite length >= 0 [m]")
        self.ranks, self.reach = ranks, float(reach)
        self.owner = np.ascontiguousarray(owner, dtype=np.intc)
        self.owned_mask = self.owner == ranks.rank
        self.owned = np.flatnonzero(self.owned_mask)
        self.ghosts = np.zeros(0, dtype=np.intp)
        self.payload_bytes = 0  # the records this rank received, over the calls

    def forward(self, x_points: np.ndarray, live: np.ndarray, x_nodes: np.ndarray,
                *values: np.ndarray) -> np.ndarray:
        """Bring this rank's ghosts up to date: the owners' ``x_nodes (N, 3)`` and each of
        ``values`` (arrays of N rows) at the nodes within ``reach`` of the box of this rank's
        ``live (m,)`` points ``x_points (m, 3)`` that other ranks own, written in place into
        the same rows here. Returns the (N,) bool mask of the nodes current here (owned and
        ghosts). A rank without live points has no ghosts."""
        ranks = self.ranks
        box = _box(x_points, live)
        boxes = ranks.allgather(box)
        mine = self.owned
        x_mine = np.ascontiguousarray(x_nodes[mine])
        every = np.ones(len(mine), dtype=np.intc)
        inside = np.empty(len(mine), dtype=np.intc)
        outgoing = []
        for r, other in enumerate(boxes):  # what each rank needs of this rank's nodes
            if r == ranks.rank or other is None or not len(mine):
                outgoing.append(None)
                continue
            _kernels.flagged_in_box(x_mine.T, every, other[0] - self.reach,
                                    other[1] + self.reach, inside)
            near = mine[inside != 0]
            outgoing.append((near, x_nodes[near], *(v[near] for v in values)) if len(near)
                            else None)
        received = [part for part in ranks.alltoall(outgoing) if part is not None]
        ghosts = [part[0] for part in received]
        self.ghosts = np.sort(np.concatenate(ghosts)) if ghosts else np.zeros(0, dtype=np.intp)
        for part in received:
            ids = part[0]
            x_nodes[ids] = part[1]
            for target, got in zip(values, part[2:]):
                target[ids] = got
            self.payload_bytes += sum(a.nbytes for a in part)
        current = self.owned_mask.copy()
        current[self.ghosts] = True
        return current

    def sum_to_owners(self, touched: np.ndarray, *sums: np.ndarray) -> None:
        """Add, at every node this rank owns, the partial ``sums`` (arrays of N rows, float64)
        of every rank in rank order, in place: each rank sends its rows at the ``touched (N,)``
        nodes that others own to their owners (and then holds a partial there no longer
        meaningful). Every rank's own partial at a node it does not touch is taken as zero;
        so where only the owner touches a node, its sum is the owner's partial, bitwise."""
        ranks = self.ranks
        touched = np.asarray(touched, dtype=bool)
        foreign = np.flatnonzero(touched & ~self.owned_mask)  # none is this rank's
        owners = self.owner[foreign]
        outgoing = []
        for r in range(ranks.size):
            ids = foreign[owners == r]
            outgoing.append((ids, *(s[ids] for s in sums)) if len(ids) else None)
        received = ranks.alltoall(outgoing)
        own = [s[self.owned].copy() for s in sums]
        for s in sums:
            s[self.owned] = 0.0
        for r, part in enumerate(received):  # in rank order, this rank's own at its turn
            if r == ranks.rank:
                for s, mine in zip(sums, own):
                    s[self.owned] += mine
                continue
            if part is None:
                continue
            ids = part[0]
            for s, got in zip(sums, part[1:]):
                s[ids] += got
            self.payload_bytes += sum(a.nbytes for a in part)

    def gather_owned(self, values: np.ndarray) -> None:
        """``values`` (N rows) made current at every node on every rank, in place, from each
        owner's rows (the positions of every node at a step where a rank builds or checks its
        nodal lists, the nodes of a frame or a checkpoint)."""
        parts = self.ranks.allgather(np.ascontiguousarray(values[self.owned]))
        for r, part in enumerate(parts):
            if r != self.ranks.rank:
                values[self.owner == r] = part
                self.payload_bytes += part.nbytes


def _box(x: np.ndarray, live: np.ndarray):
    """(low, high) of the live points ``x``, or None where there are none."""
    live = np.ascontiguousarray(live, dtype=np.intc)
    if not live.any():
        return None
    low, high = _kernels.bounding_box(np.ascontiguousarray(x).T, live)
    return np.asarray(low), np.asarray(high)

"""Ghost nodes of a distributed run (issue 12; docs/parallel.md, "Ghost nodes"): the exchanges
of a step in which each node is moved by one rank, its owner, instead of by every rank.

Nodes keep their global numbering on every rank; what a rank holds current is its own nodes
and its ghosts. :class:`NodeHalo` makes the two exchanges of a step, and a third at the steps
that need every node (:meth:`NodeHalo.gather_owned`):

- **forward** (:meth:`NodeHalo.forward`): each owner sends the values of its nodes (positions,
  velocities, ...) to every rank within ``reach`` of the box bounding whose live points the
  node lies, or the position that rank holds of it (the last it was sent) lies. With ``reach``
  the Verlet radius of the nodal lists and the step's motion, these are all the nodes that the
  lists of that rank's points can hold now, and all that their searches and displacement
  bounds can meet (a node within ``reach`` of a point in the box is within ``reach`` of the
  box): a node that comes within reach is seen whatever it did before (the trap of a halo
  fixed at the last build, docs/parallel.md), and a node a rank holds stale lies beyond reach
  of its points both where it is and where the rank holds it.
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
    points within which it needs the nodes (a default; :meth:`forward` takes the step's).
    ``ghosts``: the global ids of the ghosts of the last :meth:`forward` (increasing).

    **What a rank holds of a node it neither owns nor received** is the value it last
    received (or the whole value of the last :meth:`reset`): stale, and its owner knows it.
    :meth:`forward` sends a node to a rank where its position *or the position that rank holds
    of it* lies within reach of the rank's box, so that on every rank every node whose stored
    position lies within reach is current, and a stale node lies beyond reach both where it is
    and where the rank holds it: it can neither be in a support nor be found by a search of
    the lists there (docs/parallel.md, "Ghost nodes")."""

    def __init__(self, ranks, owner: np.ndarray, reach: float = 0.0):
        owner = np.asarray(owner)
        if owner.ndim != 1 or (len(owner) and not 0 <= owner.min() <= owner.max() < ranks.size):
            raise ValueError(f"owner must give each node a rank in [0, {ranks.size})")
        self.ranks, self.reach = ranks, _checked_reach(reach)
        self.owner = np.ascontiguousarray(owner, dtype=np.intc)
        self.owned_mask = self.owner == ranks.rank
        self.owned = np.flatnonzero(self.owned_mask)
        self.ghosts = np.zeros(0, dtype=np.intp)
        self.payload_bytes = 0  # the records this rank received, over the calls
        self._held = None  # where the other ranks hold the owned nodes (HeldPositions)

    def reset(self, x_nodes: np.ndarray) -> None:
        """Every node is current on every rank at ``x_nodes (N, 3)`` (a construction, a
        restore, :meth:`gather_owned` of every node): what the ranks hold of this rank's nodes
        is that, until :meth:`forward` sends them more."""
        self._held = HeldPositions(x_nodes[self.owned])

    def forward(self, x_points: np.ndarray, live: np.ndarray, x_nodes: np.ndarray,
                *values: np.ndarray, reach: float | None = None,
                extra: dict | None = None) -> np.ndarray:
        """Bring this rank's ghosts up to date: the owners' ``x_nodes (N, 3)`` and each of
        ``values`` (arrays of N rows) at the nodes that other ranks own and whose position, or
        the position this rank holds of them, lies within ``reach`` (default: the halo's) of
        the box of this rank's ``live (m,)`` points ``x_points (m, 3)``, written in place into
        the same rows here; ``extra``: {rank: ids of this rank's nodes} sent as well (the
        vertices of the loaded facets that share a facet with a node of that rank); with
        ``x_points`` None (on every rank), only those, without the boxes' exchange. Returns
        the (N,) bool mask of the nodes current here (owned and ghosts). Without a
        :meth:`reset` before, every rank is taken to hold ``x_nodes`` whole."""
        ranks = self.ranks
        reach = self.reach if reach is None else _checked_reach(reach)
        if self._held is None:
            self.reset(x_nodes)
        boxes = ([None] * ranks.size if x_points is None else
                 ranks.allgather(_box(x_points, live)))
        mine = self.owned
        x_mine = np.ascontiguousarray(x_nodes[mine])
        every = np.ones(len(mine), dtype=np.intc)
        mine_box = _box(x_mine, every)
        outgoing = []
        for r, other in enumerate(boxes):  # what each rank needs of this rank's nodes
            wanted = np.zeros(len(mine), dtype=bool)
            if r != ranks.rank and other is not None and len(mine):
                self._held.within(r, x_mine, every, mine_box, other[0] - reach,
                                  other[1] + reach, wanted)
            if r != ranks.rank and extra and r in extra and len(extra[r]):
                rows = np.searchsorted(mine, extra[r])
                if not np.array_equal(mine[np.minimum(rows, len(mine) - 1)], extra[r]):
                    raise ValueError(f"forward: extra nodes for rank {r} that this rank "
                                     f"({ranks.rank}) does not own")
                wanted[rows] = True
            rows = np.flatnonzero(wanted)
            if not len(rows):
                outgoing.append(None)
                continue
            self._held.sent(r, rows, x_mine[rows])
            near = mine[rows]
            outgoing.append((near, x_nodes[near], *(v[near] for v in values)))
        received = [part for part in ranks.alltoall(outgoing) if part is not None]
        ghosts = [part[0] for part in received]
        self.ghosts = np.sort(np.concatenate(ghosts)) if ghosts else np.zeros(0, dtype=np.intp)
        for part in received:
            ids = part[0]
            x_nodes[ids] = part[1]
            for target, got in zip(values, part[2:]):
                target[ids] = got
            self._count(sum(a.nbytes for a in part))
        current = self.owned_mask.copy()
        current[self.ghosts] = True
        return current

    def sum_to_owners(self, touched: np.ndarray, *sums: np.ndarray) -> list:
        """Add, at every node this rank owns, the partial ``sums`` (arrays of N rows, float64)
        of every rank in rank order, in place: each rank sends its rows at the ``touched (N,)``
        nodes that others own to their owners (and then holds a partial there no longer
        meaningful). Every rank's own partial at a node it does not touch is taken as zero;
        so where only the owner touches a node, its sum is the owner's partial, bitwise.
        Returns, for each rank, the ids of this rank's nodes that it sent partials of."""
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
            self._count(sum(a.nbytes for a in part))
        return [None if part is None or r == ranks.rank else part[0]
                for r, part in enumerate(received)]

    def sum_at_touched(self, touched: np.ndarray, *sums: np.ndarray) -> None:
        """:meth:`sum_to_owners`, and then the owners' sums back to every rank that touched the
        node: at every node this rank owns or touches, the sums of every rank's partials (in
        rank order, the owner's bits), in place. For what a rank's own points read back from
        the nodes they lump on (the live nodes of the discard test, the nodal volumes of the
        averaged pressure)."""
        senders = self.sum_to_owners(touched, *sums)
        outgoing = [None if ids is None else (ids, *(s[ids] for s in sums)) for ids in senders]
        for part in self.ranks.alltoall(outgoing):
            if part is None:
                continue
            ids = part[0]
            for s, got in zip(sums, part[1:]):
                s[ids] = got
            self._count(sum(a.nbytes for a in part))

    def gather_owned(self, values: np.ndarray) -> None:
        """``values`` (N rows) made current at every node on every rank, in place, from each
        owner's rows (the nodes of a frame or a checkpoint; with the positions, follow it by
        :meth:`reset`)."""
        parts = self.ranks.allgather(np.ascontiguousarray(values[self.owned]))
        for r, part in enumerate(parts):
            if r != self.ranks.rank:
                values[self.owner == r] = part
                self._count(part.nbytes, step=False)

    def _count(self, nbytes: int, step: bool = True) -> None:
        """Count ``nbytes`` received; those of the ``step``'s exchanges also in the run's
        figure (``pyotm.distributed.Ranks.payload_bytes``, not the frames' gathers)."""
        self.payload_bytes += nbytes
        if step and hasattr(self.ranks, "payload_bytes"):
            self.ranks.payload_bytes += nbytes


class HeldPositions:
    """Where each other rank holds this rank's items (nodes, or material points): at ``whole
    (n, 3)``, their positions when every rank last held them all, or where they were last
    sent to it; with the bounding box of each, so that a rank whose reach misses both this
    rank's items and what it holds of them costs no pass over them."""

    def __init__(self, whole: np.ndarray):
        self._whole = np.array(whole, dtype=np.float64)
        self._whole_box = _box(self._whole, np.ones(len(self._whole), dtype=np.intc))
        self._held, self._boxes = {}, {}

    def within(self, rank: int, x: np.ndarray, mask: np.ndarray, box, low, high,
               wanted: np.ndarray) -> None:
        """Set ``wanted (n,)`` where an item flagged in ``mask`` (np.intc) lies, at ``x (n, 3)``
        (within ``box``, their bounding box) or where ``rank`` holds it, in ``[low, high]``."""
        inside = np.empty(len(x), dtype=np.intc)
        for where, bounds in ((x, box), (self._held.get(rank, self._whole),
                                         self._boxes.get(rank, self._whole_box))):
            if bounds is None or np.any(bounds[0] > high) or np.any(bounds[1] < low):
                continue
            _kernels.flagged_in_box(np.ascontiguousarray(where).T, mask, low, high, inside)
            wanted |= inside != 0

    def sent(self, rank: int, rows: np.ndarray, x_rows: np.ndarray) -> None:
        """``rank`` now holds the items ``rows`` at ``x_rows``."""
        if rank not in self._held:
            self._held[rank] = self._whole.copy()
        self._held[rank][rows] = x_rows
        box = self._boxes.get(rank, self._whole_box)
        sent = _box(x_rows, np.ones(len(x_rows), dtype=np.intc))
        if box is None or sent is None:
            box = box if sent is None else sent
        else:
            box = (np.minimum(box[0], sent[0]), np.maximum(box[1], sent[1]))
        self._boxes[rank] = box


def _checked_reach(reach) -> float:
    if not (np.isfinite(reach) and reach >= 0):
        raise ValueError(f"reach = {reach!r} must be a finite length >= 0 [m]")
    return float(reach)


def _box(x: np.ndarray, live: np.ndarray):
    """(low, high) of the live points ``x``, or None where there are none."""
    live = np.ascontiguousarray(live, dtype=np.intc)
    if not live.any():
        return None
    low, high = _kernels.bounding_box(np.ascontiguousarray(x).T, live)
    return np.asarray(low), np.asarray(high)

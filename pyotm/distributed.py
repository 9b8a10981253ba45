"""A run on several MPI ranks (mpi4py): the material points and the nodes split between the
ranks, each rank exchanging its halos (docs/parallel.md, "The distributed step"; the ghost
nodes: :mod:`pyotm.node_halo`).

:class:`Ranks` is the communicator of a run: mpi4py's ``COMM_WORLD`` under ``mpiexec -n R``, or
one rank without MPI, for which every operation is the identity, so that a one-rank run takes
exactly the code path (and gives bitwise the results) of a run without MPI. Every collective
gives the same bits on every rank: a rank's nodes are moved by the same forces as another's
only if they are equal to the last bit, so sums are reduced to rank 0 in MPI's fixed order for
R ranks and broadcast from there, never all-reduced (whose result MPI does not promise to be
the same on every rank).

:class:`Partition` says which material points a rank owns: the recursive coordinate bisection
of their positions weighted by the live points (:class:`pyotm.decomposition.Bisection`),
computed alike on every rank from the same data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels
from .decomposition import Bisection
from .errors import UserError
from .launch import launched_ranks
from .node_halo import HeldPositions
from .state import MaterialPoints


class Ranks:
    """The ranks of a run; ``comm``: an mpi4py communicator, or None for one rank.

    ``payload_bytes`` counts the data of the collectives of the steps (the buffer a rank adds
    in or receives, once per call; not the frames' and checkpoints' gathers): what a step
    moves, whatever MPI's algorithm makes of it on the wire."""

    def __init__(self, comm=None):
        self.comm = comm
        self.size = 1 if comm is None else comm.Get_size()
        self.rank = 0 if comm is None else comm.Get_rank()
        self.payload_bytes = 0

    @classmethod
    def of_launch(cls) -> "Ranks":
        """The ranks this process was started on: one without ``mpiexec`` (mpi4py is not
        imported), ``COMM_WORLD`` with it. A launch on several ranks without mpi4py is a
        UserError naming the extra that brings it."""
        size, _ = launched_ranks()
        if size == 1:
            return cls()
        try:
            from mpi4py import MPI
        except ImportError:
            raise UserError(f"pyotm was started on {size} MPI ranks, but mpi4py is not installed: "
                            f"pip install \"pyotm[mpi]\" (or mpi4py built on your MPI), or run "
                            f"without mpiexec") from None
        comm = MPI.COMM_WORLD
        if comm.Get_size() != size:
            raise UserError(f"the launcher says {size} MPI ranks but MPI has {comm.Get_size()}: "
                            f"mpi4py is built on another MPI than mpiexec's (docs/parallel.md)")
        return cls(comm)

    @property
    def is_root(self) -> bool:
        return self.rank == 0

    # ------------------------------------------------------------------ collectives
    def sum_to_all(self, array: np.ndarray) -> None:
        """Replace the C-contiguous float64 ``array`` by its sum over the ranks, the same bits
        on every rank (reduced to rank 0, then broadcast)."""
        if self.comm is None:
            return
        from mpi4py import MPI
        self.payload_bytes += array.nbytes
        if self.is_root:
            self.comm.Reduce(MPI.IN_PLACE, array, op=MPI.SUM, root=0)
        else:
            self.comm.Reduce(array, None, op=MPI.SUM, root=0)
        self.comm.Bcast(array, root=0)

    def any_to_all(self, flags: np.ndarray) -> None:
        """Replace the np.intc 0/1 ``flags`` by their logical or over the ranks (exact)."""
        if self.comm is None:
            return
        from mpi4py import MPI
        self.payload_bytes += flags.nbytes
        self.comm.Allreduce(MPI.IN_PLACE, flags, op=MPI.MAX)

    def min(self, value: float) -> float:
        """The least ``value`` over the ranks (exact, so the same everywhere)."""
        if self.comm is None:
            return value
        from mpi4py import MPI
        return float(self.comm.allreduce(float(value), op=MPI.MIN))

    def sums(self, *values: float) -> tuple[float, ...]:
        """The sums over the ranks of a few scalars, added in rank order on every rank (so the
        same bits everywhere, and the same order whatever MPI's algorithm); one rank: the values
        themselves."""
        if self.comm is None:
            return tuple(float(v) for v in values)
        parts = self.comm.allgather([float(v) for v in values])
        self.payload_bytes += 8 * len(values) * self.size
        totals = list(parts[0])
        for part in parts[1:]:
            totals = [a + b for a, b in zip(totals, part)]
        return tuple(totals)

    def concatenate(self, array: np.ndarray) -> np.ndarray:
        """Every rank's ``array`` (1-D), in rank order, on every rank."""
        if self.comm is None:
            return array
        whole = np.concatenate(self.comm.allgather(np.ascontiguousarray(array)))
        self.payload_bytes += whole.nbytes
        return whole

    def cores_per_rank(self) -> int:
        """The cores of this machine shared among the ranks running on it (at least 1)."""
        from .binding import usable_cores

        cores = usable_cores()
        on_this_machine = 1
        if self.comm is not None:
            from mpi4py import MPI
            local = self.comm.Split_type(MPI.COMM_TYPE_SHARED)
            on_this_machine = local.Get_size()
            local.Free()
        return max(1, cores // on_this_machine)

    def gather(self, value) -> list | None:
        """Every rank's ``value`` in a list on rank 0 (None on the others)."""
        return [value] if self.comm is None else self.comm.gather(value, root=0)

    def allgather(self, value) -> list:
        """Every rank's ``value`` (a picklable object) in a list, in rank order, on every rank."""
        return [value] if self.comm is None else self.comm.allgather(value)

    def alltoall(self, values: list) -> list:
        """``values[q]`` (picklable objects, one for each rank q) sent to rank q: the list of
        what every rank sent this one, in rank order."""
        return list(values) if self.comm is None else self.comm.alltoall(values)

    def bcast(self, value):
        return value if self.comm is None else self.comm.bcast(value, root=0)

    def barrier(self) -> None:
        if self.comm is not None:
            self.comm.Barrier()

    def abort(self, status: int) -> None:
        """End every rank with ``status`` (MPI_Abort): what a rank does that cannot go on while
        the others wait for it in a collective."""
        if self.comm is not None:
            self.comm.Abort(status)


def check_ranks(size: int, live_points: int) -> None:
    """A UserError where ``size`` ranks are more than the ``live_points`` to share."""
    if size > live_points:
        raise UserError(f"the run has {size} MPI ranks but only {live_points} live material "
                        f"points: use at most that many ranks (each rank needs points to work "
                        f"on)")


class Partition:
    """The material points each of ``ranks`` owns: the bisection of ``positions (M, 3)`` into
    ``ranks.size`` parts of equal numbers of ``live (M,)`` points (a discarded point costs no
    work). ``owned``: the sorted global ids of this rank's points; ``order``: every rank's
    owned ids, rank after rank (``counts`` each), the order of :meth:`gather_all`."""

    def __init__(self, ranks: Ranks, positions: np.ndarray, live: np.ndarray):
        check_ranks(ranks.size, int(np.count_nonzero(live)))
        self.bisection = Bisection(positions, ranks.size, weights=live.astype(np.float64))
        self._split(ranks, self.bisection.part)

    def node_owner(self, x_nodes: np.ndarray) -> np.ndarray:
        """The rank (np.intc) that owns each of the nodes at ``x_nodes (N, 3)``: the part of the
        bisection's cuts in which it lies, so a rank owns the nodes among its points."""
        if getattr(self, "bisection", None) is None:
            raise ValueError("node_owner: this partition was given its parts, not cut")
        return self.bisection.parts_of(x_nodes)

    @classmethod
    def of_parts(cls, ranks: Ranks, part: np.ndarray) -> "Partition":
        """The partition in which rank ``part[p]`` owns point p (a split made elsewhere: the
        pieces of a checkpoint as the ranks read them)."""
        partition = cls.__new__(cls)
        partition.bisection = None
        partition._split(ranks, np.asarray(part))
        return partition

    def _split(self, ranks: Ranks, part: np.ndarray) -> None:
        self.ranks = ranks
        self.n_points = len(part)
        self.order = np.argsort(part, kind="stable")
        self.counts = np.bincount(part, minlength=ranks.size)
        self.starts = np.concatenate([[0], np.cumsum(self.counts)])
        self.owned = self.owned_by(ranks.rank)
        self.owned_mask = np.zeros(self.n_points, dtype=bool)
        self.owned_mask[self.owned] = True

    def owned_by(self, rank: int) -> np.ndarray:
        """The sorted global ids of the points that ``rank`` owns."""
        return self.order[self.starts[rank]:self.starts[rank + 1]]

    def local_of(self, ids: np.ndarray) -> np.ndarray:
        """The local indices of the global ``ids``, which this rank owns."""
        return np.searchsorted(self.owned, ids).astype(np.intp)

    def gather_all(self, local: np.ndarray, out: np.ndarray) -> None:
        """``out[owned of each rank] = local of that rank`` on every rank: the per-point array
        ``local`` (owned points first axis, C-contiguous float64) made global."""
        comm = self.ranks.comm
        if comm is None:
            out[...] = local
            return
        from mpi4py import MPI
        width = int(np.prod(local.shape[1:], dtype=np.int64))
        gathered = np.empty((self.n_points,) + local.shape[1:])
        self.ranks.payload_bytes += gathered.nbytes
        comm.Allgatherv(np.ascontiguousarray(local, dtype=np.float64),
                        [gathered, self.counts * width, self.starts[:-1] * width, MPI.DOUBLE])
        out[self.order] = gathered

    def gather_to_root(self, local: np.ndarray, everywhere: bool = False) -> np.ndarray | None:
        """The per-point array ``local`` of every rank in global order on rank 0 (None on the
        others), or with ``everywhere`` on every rank."""
        comm = self.ranks.comm
        if comm is None:
            return local.copy() if everywhere else local
        local = np.ascontiguousarray(local)
        parts = comm.allgather(local) if everywhere else comm.gather(local, root=0)
        if parts is None:
            return None
        full = np.empty((self.n_points,) + local.shape[1:], dtype=local.dtype)
        full[self.order] = np.concatenate(parts)
        return full


def owned_points(mp: MaterialPoints, ids: np.ndarray) -> MaterialPoints:
    """The material points ``ids`` of ``mp``: every per-point array taken at them (copies)."""
    fields = {name: getattr(mp, name)[ids].copy() for name in _per_point_fields()}
    return MaterialPoints(internal={k: v[ids].copy() for k, v in mp.internal.items()}, **fields)


def moved_points(mp: MaterialPoints, old: Partition, new: Partition) -> tuple[MaterialPoints, int]:
    """This rank's material points under the partition ``new``, from its points ``mp`` under
    ``old``: the points that change rank go to their new owners (every per-point array, the
    internal state included, ``MPI_Alltoall``), the others stay; in global order, bitwise
    ``owned_points(body, new.owned)`` of the whole body. Also the number of points this rank
    sent away. Every rank calls it."""
    ranks = old.ranks
    owner = np.empty(old.n_points, dtype=np.intp)
    for rank in range(ranks.size):
        owner[new.owned_by(rank)] = rank
    going_to = owner[old.owned]  # the new owner of each of this rank's points

    def rows_of(rows):
        return ({name: getattr(mp, name)[rows] for name in _per_point_fields()},
                {name: values[rows] for name, values in mp.internal.items()})

    outgoing = [None if rank == ranks.rank else
                (old.owned[rows], *rows_of(rows))
                for rank, rows in ((r, np.flatnonzero(going_to == r)) for r in range(ranks.size))]
    kept = np.flatnonzero(going_to == ranks.rank)
    parts = [(old.owned[kept], *rows_of(kept)),
             *(part for part in ranks.alltoall(outgoing) if part is not None)]
    ids = np.concatenate([part[0] for part in parts])
    order = np.argsort(ids, kind="stable")
    if not np.array_equal(ids[order], new.owned):
        raise RuntimeError("moved_points: the points received are not those of the new partition")

    def whole(pick):
        return np.concatenate([pick(part) for part in parts])[order]

    fields = {name: whole(lambda part: part[1][name]) for name in _per_point_fields()}
    internal = {name: whole(lambda part: part[2][name]) for name in sorted(mp.internal)}
    sent = int(len(old.owned) - len(kept))
    return MaterialPoints(internal=internal, **fields), sent


def _per_point_fields() -> tuple[str, ...]:
    import dataclasses
    return tuple(f.name for f in dataclasses.fields(MaterialPoints) if f.name != "internal")


@dataclass
class GlobalPoints:
    """What eq. (3) reads of the material points, indexed as the whole body on every rank:
    positions ``x (M, 3)`` [m], ``mass (M,)`` [kg], ``energy_density (M,)`` [J/m^3] and
    ``failed (M,)``. The failures are gathered as they happen; the positions and W are current
    at this rank's own points and its ghosts (:class:`PointHalo`), and at every point after
    :meth:`Partition.gather_all`."""

    x: np.ndarray
    mass: np.ndarray
    energy_density: np.ndarray
    failed: np.ndarray

    @classmethod
    def of(cls, mp: MaterialPoints) -> "GlobalPoints":
        return cls(x=mp.x.copy(), mass=mp.mass.copy(), energy_density=mp.energy_density.copy(),
                   failed=mp.failed.copy())


#: columns of a ghost's record in :meth:`PointHalo.exchange`: global id, x (3), W
_GHOST_WIDTH = 5


class PointHalo:
    """The ghost material points of eq. (3) on this rank: the intact points of the other ranks
    that may lie within ``reach`` [m] of one of this rank's intact points, that is, within
    ``reach`` of the box that bounds them (a superset, exact: a point within ``reach`` of a
    point in the box is within ``reach`` of the box), where they are or where this rank holds
    them. With ``reach`` the radius of the epsilon-list (epsilon plus its skin) these are all
    the points that the rows of this rank's points can hold, and all that the balls of eq. (3),
    the list's searches and its displacement bound can meet.

    What a rank holds of a point that is neither its own nor a ghost is the value it was last
    sent (or the whole body's, at the split): stale, and the owner knows it, so it also sends
    a point whose held position has come within reach. A stale point thus lies beyond reach
    both where it is and where it is held, and the epsilon-lists, built and checked on what a
    rank holds, are exact without every point's position (the trap of a halo fixed at the
    last build, docs/parallel.md).

    :meth:`exchange` sends them every step, positions and W, instead of every point of the body
    (``MPI_Alltoallv``; the boxes by ``MPI_Allgather``): what moves is the surface layer of
    each rank's part of the body, ``reach`` thick."""

    def __init__(self, partition: Partition, reach: float):
        self.partition = partition
        self.reach = float(reach)
        self.ghosts = np.zeros(0, dtype=np.intp)  # global ids of the last exchange's ghosts
        self._held = None  # where the other ranks hold this rank's points (HeldPositions)

    def exchange(self, x: np.ndarray, energy_density: np.ndarray, intact: np.ndarray,
                 body: GlobalPoints) -> np.ndarray:
        """Write this rank's points (``x (m, 3)``, ``energy_density (m,)``, ``intact (m,)``
        bool, the owned points in order) and its ghosts' current values into ``body``; return
        the (M,) bool mask of the points whose values there are current (own and ghosts)."""
        partition = self.partition
        ranks, owned = partition.ranks, partition.owned
        if self._held is None:  # where every rank holds them: the body of the split
            self._held = HeldPositions(body.x[owned])
        body.x[owned], body.energy_density[owned] = x, energy_density
        current = partition.owned_mask.copy()
        if ranks.comm is None:
            return current
        from mpi4py import MPI
        comm, size = ranks.comm, ranks.size
        live = np.ascontiguousarray(intact, dtype=np.intc)
        any_live = bool(live.any())
        box = np.empty(6)
        if any_live:  # one pass each in the kernels: numpy's reductions along the points'
            box[:3], box[3:] = _kernels.bounding_box(x.T, live)  # axis are strided
        else:
            box[:3], box[3:] = np.inf, -np.inf
        boxes = np.empty((size, 6))
        comm.Allgather(box, boxes)
        counts = np.zeros(size, dtype=np.int64)
        records = []
        own_box = (box[:3], box[3:]) if any_live else None
        for r in range(size):  # in rank order: the order of the send buffer
            lo, hi = boxes[r, :3] - self.reach, boxes[r, 3:] + self.reach
            if r == ranks.rank or not any_live or np.any(lo > hi):
                continue  # this rank, or an empty one (or no intact point of ours to send)
            wanted = np.zeros(len(live), dtype=bool)
            self._held.within(r, x, live, own_box, lo, hi, wanted)
            near = np.flatnonzero(wanted)
            if not len(near):
                continue
            self._held.sent(r, near, x[near])
            counts[r] = len(near)
            records.append(np.column_stack([owned[near].astype(np.float64), x[near],
                                            energy_density[near]]))
        send = np.concatenate(records) if records else np.empty((0, _GHOST_WIDTH))
        received_counts = np.empty(size, dtype=np.int64)
        comm.Alltoall(counts, received_counts)
        received = np.empty((int(received_counts.sum()), _GHOST_WIDTH))
        comm.Alltoallv([send, counts * _GHOST_WIDTH, _starts(counts) * _GHOST_WIDTH, MPI.DOUBLE],
                       [received, received_counts * _GHOST_WIDTH,
                        _starts(received_counts) * _GHOST_WIDTH, MPI.DOUBLE])
        ranks.payload_bytes += boxes.nbytes + received_counts.nbytes + received.nbytes
        self.ghosts = received[:, 0].astype(np.intp)
        body.x[self.ghosts], body.energy_density[self.ghosts] = received[:, 1:4], received[:, 4]
        current[self.ghosts] = True
        return current


def _starts(counts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)

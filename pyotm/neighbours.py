"""Nodal neighbourhoods of the material points (Algorithm 1, line 9) as Verlet lists.

A material point's list holds every node within ``support + skin`` of it, in increasing node
order, found through a cell list of the nodes by two OpenMP passes of ``fortran/neighbours.f90``
(count, then fill) straight into CSR: the sets a cKDTree range search gives
(tests/test_cell_lists.py). The lists stay valid while no node has moved relative to a
material point by more than the skin allows since the last build: a node that was farther than ``support + skin`` can
have come within ``support`` only if ``|u_a - u_p| > skin``, and
``|u_a - u_p| <= max_a |u_a - u_mean| + |u_p - u_mean|`` for any common translation ``u_mean``
(the mean nodal displacement, so that a body in flight does not trigger rebuilds). Only where
that bound exceeds what is left of a point's skin (its support radius may grow), and so does
a local one (the displacements of the nodes near each point only, ``local_displacement_bound``;
both in one kernel, ``displacement_exceeds``), are lists checked exactly, and only the rows
whose bound proves less of them than a check would:
``fortran/neighbours.f90`` counts, through a cell list of the nodes, the nodes within
``support (1 + skin/2)`` of each of those points that are missing from its list. Every other
row is complete within its reference radius less its own bound (a node within ``r_ref - b_p`` now
was within ``r_ref`` then), so the bound starts again from the current positions with each
row's radius what was proved of it;
the rows that lack a node are built again and spliced into the others (all of them,
where they are more than ``PARTIAL_REBUILD_FRACTION`` of the rows): the rows are those of a
full build either way, and a fracturing body, whose crack faces open past the skin here and
there, rebuilds a few rows instead of every list. The global bound (the fastest node counts against every point) fails
at almost every step once fragments fly apart; the local one only where nodes move past a point
faster than its skin allows. The exact check, a small fraction of the cost of a rebuild
(benchmarks/bench_neighbours.py), keeps the lists while no node has really entered a support. Points that are skipped (discarded) get empty rows at a build. The transposed lists
(node -> CSR entries, a counting sort) are kept for the race-free nodal gather of
``fortran/assembly.f90``.
"""

from __future__ import annotations

import numpy as np

from . import _kernels
from ._threads import using_threads


class CellList:
    """Targets (nodes, or material points) binned in cubic cells, for ``fortran/neighbours.f90``.

    The axes are taken in the order ``axes`` (thinnest extent first; 1-based for Fortran):
    cell ``(i, j, l) = floor((x[axes - 1] - origin) / cell)``, ``0 <= (i, j, l) < dims``. The
    occupied cells are sorted by ``(l, j, i)``; pencil ``j + dims[1] l`` holds the cells
    ``pencil_ptr[q]:pencil_ptr[q + 1]``, whose ``i`` are ``cell_i``; the targets of cell ``c``
    are ``order[start[c]:start[c + 1]]`` (increasing ids; ``ids[order]`` if ``ids`` is given)
    and ``xs`` their coordinates in that order. ``cell`` [m] is the requested side, doubled
    while there would be more than ``max(8 n, 2^20)`` pencils (targets spread very far).
    """

    def __init__(self, x: np.ndarray, cell: float, ids: np.ndarray | None = None):
        if not (np.isfinite(cell) and cell > 0):
            raise ValueError(f"cell = {cell!r} must be a finite length > 0")
        if len(x) == 0:
            raise ValueError("a cell list needs at least one target")
        low = x.min(axis=0)
        extent = x.max(axis=0) - low
        axes = np.argsort(extent, kind="stable")
        limit = max(8 * len(x), 2**20)
        while (np.floor(extent[axes[1]] / cell) + 1) * (np.floor(extent[axes[2]] / cell) + 1) > limit:
            cell *= 2.0
        self.cell = float(cell)
        self.axes = (axes + 1).astype(np.intc)
        self.origin = np.ascontiguousarray(low[axes])
        ijk = np.floor((x[:, axes] - self.origin) / self.cell).astype(np.int64)
        dims = ijk.max(axis=0) + 1
        self.dims = dims.astype(np.intc)
        key = ijk[:, 0] + dims[0] * (ijk[:, 1] + dims[1] * ijk[:, 2])
        order = np.argsort(key, kind="stable")
        self.xs = np.ascontiguousarray(x[order])
        key = key[order]
        first = np.flatnonzero(np.concatenate(([True], key[1:] != key[:-1])))
        cells = key[first]
        self.start = np.append(first, len(key)).astype(np.intc)
        self.cell_i = (cells % dims[0]).astype(np.intc)
        pencil = cells // dims[0]
        self.pencil_ptr = np.searchsorted(pencil, np.arange(dims[1] * dims[2] + 1)).astype(np.intc)
        self.order = (order if ids is None else ids[order]).astype(np.intc)

    def visiting_order(self, x: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """The points ``ids`` (np.intc) sorted by the cell of ``x[ids]`` in this grid (points
        outside it go to the nearest cell): the order in which the kernels search them, so
        that consecutive searches read the same cells."""
        ijk = np.floor((x[ids][:, self.axes - 1] - self.origin) / self.cell)
        ijk = np.clip(ijk, 0, self.dims - 1).astype(np.int64)
        key = ijk[:, 0] + self.dims[0] * (ijk[:, 1] + self.dims[1].astype(np.int64) * ijk[:, 2])
        return np.ascontiguousarray(ids[np.argsort(key, kind="stable")], dtype=np.intc)

    def arguments(self) -> tuple:
        """The cell-list arguments of the kernels, in their order."""
        return (self.axes, self.origin, self.cell, self.dims, self.pencil_ptr, self.cell_i,
                self.start)


def within_radius(cells: CellList, x: np.ndarray, radius: np.ndarray, skip: np.ndarray | None = None,
                  exclude_self: bool = False, visit: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """CSR ``(indptr, indices)`` (np.intc, rows increasing) of the targets of ``cells`` within
    ``radius (M,)`` of each point ``x (M, 3)``: ``|x_t - x_p|^2 <= radius_p^2`` as cKDTree
    tests it. Rows of ``skip`` points are empty; with ``exclude_self`` (targets = the points)
    a point is not listed in its own row. ``visit``: the points not skipped, in the order to
    search them (default: ``cells.visiting_order``). Two OpenMP passes: count, then fill and
    sort."""
    m = len(x)
    if visit is None:
        ids = np.arange(m, dtype=np.intc) if skip is None else np.flatnonzero(~skip).astype(np.intc)
        visit = cells.visiting_order(x, ids)
    if m == 0 or len(visit) == 0:
        return np.zeros(m + 1, dtype=np.intc), np.zeros(0, dtype=np.intc)
    counts = np.empty(m, dtype=np.intc)
    _kernels.count_within(x.T, cells.xs.T, cells.order, radius, visit, int(exclude_self),
                          *cells.arguments(), counts)
    indptr = np.zeros(m + 1, dtype=np.intc)
    np.cumsum(counts, out=indptr[1:])
    indices = np.empty(max(int(indptr[-1]), 1), dtype=np.intc)  # f2py needs a non-empty array
    _kernels.fill_within(x.T, cells.xs.T, cells.order, radius, visit, int(exclude_self),
                         *cells.arguments(), indptr, indices)
    return indptr, indices[:indptr[-1]]


def count_missing(cells: CellList, x: np.ndarray, x_targets: np.ndarray, radius: np.ndarray,
                  indptr: np.ndarray, indices: np.ndarray, visit: np.ndarray,
                  target_skip: np.ndarray, exclude_self: bool = False) -> np.ndarray:
    """Number (M,) of the targets in ``cells`` within ``radius`` of each point that its CSR row
    lacks (``fortran/neighbours.f90``, count_missing), for the points ``visit`` (np.intc ids, in
    the order to search them); 0 for the others. ``x_targets`` are all targets' coordinates by
    id, ``target_skip`` those not in ``cells``."""
    missing = np.zeros(len(x), dtype=np.intc)
    if len(visit) == 0:
        return missing
    indices = indices if len(indices) else np.zeros(1, dtype=np.intc)
    _kernels.count_missing(x.T, cells.xs.T, cells.order, x_targets.T, radius, indptr, indices,
                           np.ascontiguousarray(visit, dtype=np.intc),
                           np.ascontiguousarray(target_skip, dtype=np.intc), int(exclude_self),
                           *cells.arguments(), missing)
    return missing


def transposed(indptr: np.ndarray, indices: np.ndarray, n: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(node_ptr (n+1,), entry (nnz,), entry_row (nnz,))``: for target ``a`` the CSR entries
    ``entry[node_ptr[a]:node_ptr[a+1]]`` that refer to it, increasing, and their rows."""
    nnz = len(indices)
    node_ptr = np.zeros(n + 1, dtype=np.intc)
    entry = np.empty(nnz, dtype=np.intc)
    entry_row = np.empty(nnz, dtype=np.intc)
    if nnz:
        _kernels.transpose_csr(indptr, indices, node_ptr, entry, entry_row)
    return node_ptr, entry, entry_row


def local_displacement_bound(x_targets: np.ndarray, u_targets: np.ndarray, x: np.ndarray,
                             u: np.ndarray, reach: float) -> np.ndarray:
    """``b (M,)``: an upper bound, for each point ``x (M, 3)`` with displacement ``u (M, 3)``, of
    ``|u_t - u_p|`` over every target (``x_targets (N, 3)``, displacements ``u_targets``) now
    within ``reach`` [m] of it. The targets are binned in cubic cells of side >= ``reach``
    (doubled while the grid would exceed ``max(2 N, 4096)`` cells, so that debris flying far
    costs memory and time in proportion to N, at the price of a looser bound); every target within
    ``reach`` of a point lies in the 27 cells around the point's cell, so the farthest corner,
    from ``u_p``, of the box that bounds the targets' displacements over those 27 cells bounds
    ``|u_t - u_p|`` (``fortran/neighbours.f90``, displacement_bound: one serial pass over the
    targets, one OpenMP loop over the points). 0 where no target is near. A list is complete while this bound is within
    its skin (``NodalNeighbourhoods``): unlike a bound by the fastest target of the whole body,
    fragments that fly apart far from a point do not count against it."""
    m = len(x)
    if m == 0 or len(x_targets) == 0:
        return np.zeros(m)
    low, cell, dims, lo, hi = _bound_grid(x_targets.min(axis=0), x_targets.max(axis=0), reach,
                                          len(x_targets))
    bound = np.empty(m)
    _kernels.displacement_bound(np.ascontiguousarray(x_targets).T, np.ascontiguousarray(u_targets).T,
                                np.ascontiguousarray(x).T, np.ascontiguousarray(u).T, low, cell,
                                dims, lo.T, hi.T, bound)
    return bound


def _bound_grid(low, high, reach: float, n: int, work: "BoxWork | None" = None):
    """The cells of :func:`local_displacement_bound` over the box [low, high] of n targets:
    ``low``, the side (``reach``, doubled while the grid would exceed ``max(2 n, 4096)``
    cells), the dims (one empty cell of padding each side) and the boxes' work arrays (from
    ``work`` where given)."""
    extent = high - low
    cell = float(reach)
    limit = max(2 * n, 4096)
    while np.prod(np.floor(extent / cell) + 3) > limit:
        cell *= 2.0
    dims = (np.floor(extent / cell) + 3).astype(np.intc)  # one empty cell of padding each side
    ncell = int(np.prod(dims.astype(np.int64)))
    lo, hi = (np.empty((ncell, 3)), np.empty((ncell, 3))) if work is None else work.boxes(ncell)
    return low, cell, dims, lo, hi


class BoxWork:
    """The boxes of :func:`displacement_exceeds` kept between its calls (the largest grid so
    far, up to 2 x 48 B a target), with its targets' cells and its points' bounds: a fresh
    array, tens of MB on the cap, has its pages faulted in and zeroed by the system, on one
    core, at every call."""

    def __init__(self):
        self.lo = self.hi = np.empty((0, 3))
        self._cells = np.empty(0, dtype=np.intc)
        self._bounds = np.empty(0)

    def boxes(self, ncell: int) -> tuple[np.ndarray, np.ndarray]:
        """C-contiguous (ncell, 3) views of the two work arrays."""
        if len(self.lo) < ncell:
            self.lo = self.hi = None  # the old pair goes before the new one is made
            self.lo, self.hi = np.empty((ncell, 3)), np.empty((ncell, 3))
        return self.lo[:ncell], self.hi[:ncell]

    def cells(self, n: int) -> np.ndarray:
        """(n,) np.intc: the cell of each of n targets (work of the kernel)."""
        if len(self._cells) < n:
            self._cells = None
            self._cells = np.empty(n, dtype=np.intc)
        return self._cells[:n]

    def bounds(self, m: int) -> np.ndarray:
        """(m,) float64: each of m points' bound (the ``bounds`` of the kernel)."""
        if len(self._bounds) < m:
            self._bounds = None
            self._bounds = np.empty(m)
        return self._bounds[:m]


def displacement_exceeds(x_targets, x_targets_reference, x, x_reference, reach: float, slack,
                         targets=None, points=None, work: BoxWork | None = None,
                         bounds: np.ndarray | None = None) -> int:
    """How many ``points`` (M,) bool (default all) of ``x (M, 3)`` some target (``targets``
    (N,) bool of ``x_targets (N, 3)``, default all) now within ``reach`` [m] may have moved
    towards by more than ``slack`` (float, or (M,)) since the references (``x_reference``,
    ``x_targets_reference``): the displacements are taken from the positions, and each point's
    bound is the smaller of the global one (the targets' largest displacement from their mean,
    plus the point's) and :func:`local_displacement_bound`'s (``fortran/neighbours.f90``,
    displacement_exceeds: the same cells and boxes). 0 means that no
    pair closer than ``reach`` now was farther than ``reach + slack`` at the references.
    ``work``: the boxes' arrays to reuse (:class:`BoxWork`; new ones where None). ``bounds``
    (M,) float64, optional: where the return is > 0, each of ``points``' bound (the smaller of
    the two, which holds for the targets within ``reach`` of it), so that a caller can check
    only the points whose bound proves too little; nothing to use where it is 0."""
    n, m = len(x_targets), len(x)
    targets = np.ones(n, dtype=np.intc) if targets is None else targets.astype(np.intc)
    points = np.ones(m, dtype=np.intc) if points is None else points.astype(np.intc)
    if not (m and targets.any() and points.any()):
        return 0
    low, high = _kernels.bounding_box(x_targets.T, targets)  # of the targets, in parallel
    low, cell, dims, lo, hi = _bound_grid(low, high, reach, n, work)
    slack = np.ascontiguousarray(np.atleast_1d(np.asarray(slack, dtype=np.float64)))
    exceeded = np.zeros(1, dtype=np.intc)
    cells = np.empty(n, dtype=np.intc) if work is None else work.cells(n)
    if bounds is None:
        bounds = np.zeros(1)
    elif bounds.shape != (m,) or bounds.dtype != np.float64 or not bounds.flags.c_contiguous:
        raise ValueError(f"bounds: a contiguous float64 array of shape ({m},) is needed, "
                         f"not {bounds.dtype} {bounds.shape}")
    _kernels.displacement_exceeds(x_targets.T, x_targets_reference.T, targets, x.T,
                                  x_reference.T, points, slack, low, cell, dims, lo.T, hi.T,
                                  cells, bounds, exceeded)
    return int(exceeded[0])


#: Side of the cells as a fraction of the typical (median) search radius. On the cap (a shell a
#: few cells thick) 1 beats 0.7, 0.5 and 0.33 for both lists, with 5 or 36 points per
#: epsilon-ball and 44 nodes per support: a search then visits 9 pencils (benchmarks/RESULTS.md).
CELL_FRACTION = 1.0

#: Where the exact check finds more than this fraction of the needed points' lists incomplete,
#: all of them are built again; otherwise only those rows, spliced into the others. A full
#: build searches every point, a partial one the incomplete points and copies the other rows,
#: so it is the cheaper while the rows it searches are fewer than about all of them; half
#: keeps the copy well below the search it saves.
PARTIAL_REBUILD_FRACTION = 0.5


class NodalNeighbourhoods:
    """Verlet lists of nodes around material points, in CSR form (0-based, ``np.intc``).

    Attributes after :meth:`update`: ``indptr (M+1,)``, ``indices (nnz,)`` node ids of each
    material point in increasing order; ``node_ptr (N+1,)``, ``entry (nnz,)``, ``entry_row (nnz,)``:
    for node ``a`` the CSR entries ``entry[node_ptr[a]:node_ptr[a+1]]`` that refer to it, and
    their material points ``entry_row`` (increasing), made on first use after a build (the
    solver's step needs no transposed lists). ``builds`` counts rebuilds (``partial_builds`` of
    them of the incomplete rows only, ``rows_rebuilt`` rows in all), ``checks`` the exact
    checks that kept the lists.
    """

    def __init__(self, skin: float = 0.3, threads: int | None = None):
        if not skin >= 0:
            raise ValueError(f"skin = {skin!r} must be >= 0 (a fraction of the support radius)")
        self.skin = float(skin)
        self.threads = threads
        self.builds = 0
        self.checks = 0
        self.partial_builds = 0  # of the builds, those of the incomplete rows only
        self.rows_rebuilt = 0  # the rows they made
        self.rows_checked = 0  # the rows the exact checks searched
        self._x_nodes = self._x_points = self._radius = None
        self._box_work = BoxWork()  # the bound's boxes, kept between checks

    def release(self) -> None:
        """Let the lists go; the next :meth:`update` builds them again."""
        self.indptr = self.indices = self._transposed = self._visit = None
        self._x_nodes = self._x_points = self._radius = self._unchecked = None
        self._box_work = BoxWork()

    def _transposed_lists(self):
        if self._transposed is None:
            self._transposed = transposed(self.indptr, self.indices, self._n_nodes)
        return self._transposed

    node_ptr = property(lambda self: self._transposed_lists()[0])
    entry = property(lambda self: self._transposed_lists()[1])
    entry_row = property(lambda self: self._transposed_lists()[2])

    def update(self, x_nodes: np.ndarray, x_points: np.ndarray, support_radius: np.ndarray,
               skip: np.ndarray | None = None) -> bool:
        """Make the lists valid for the current positions; return True if they were rebuilt
        (all of them, or the rows that the exact check found incomplete).

        ``support_radius (M,)`` [m]: the max-ent support radius of each material point.
        ``skip (M,)`` bool, optional: points whose lists are not needed now (discarded points).
        Their lists may be left stale; a skipped point that is needed again forces a rebuild.
        """
        skip = np.zeros(len(x_points), dtype=bool) if skip is None else np.asarray(skip, dtype=bool)
        if self._x_nodes is None or self._unreliable(x_nodes, x_points, skip):
            self._build(x_nodes, x_points, support_radius, skip)
            return True
        bounds = self._box_work.bounds(len(x_points))
        if self._within_bound(x_nodes, x_points, support_radius, skip, bounds):
            return False
        needed = ~skip
        # each row is complete within what its own bound proves (a node within r_ref - b_p now
        # was within r_ref then); the rows for which that is less than an exact check would
        # prove are checked, the others keep it
        check_radius = support_radius * (1 + 0.5 * self.skin)
        flagged = needed & (self._radius - bounds < check_radius)
        with using_threads(self.threads):
            incomplete, cells = self._incomplete(x_nodes, x_points, check_radius, skip, flagged)
        if len(incomplete) > PARTIAL_REBUILD_FRACTION * np.count_nonzero(needed):
            self._build(x_nodes, x_points, support_radius, skip)
            return True
        radius = np.where(needed & ~flagged, self._radius - bounds, check_radius)
        self.rows_checked += int(np.count_nonzero(flagged))
        if len(incomplete):
            with using_threads(self.threads):
                self._rebuild_rows(incomplete, cells, x_points, support_radius)
            radius[incomplete] = support_radius[incomplete] * (1 + self.skin)
            self._set_reference(x_nodes, x_points, radius, skip)
            self.builds += 1
            self.partial_builds += 1
            self.rows_rebuilt += len(incomplete)
            return True
        self._set_reference(x_nodes, x_points, radius, skip)
        self.checks += 1
        return False

    def _unreliable(self, x_nodes, x_points, skip) -> bool:
        """Lists of another size, or a point needed again that was not covered by the last check."""
        return (len(x_nodes) != len(self._x_nodes) or len(x_points) != len(self._x_points)
                or bool(np.any(self._unchecked & ~skip)))

    def _within_bound(self, x_nodes, x_points, support_radius, skip, bounds) -> bool:
        """Whether no node can have entered a support since the reference, by the smaller at
        each point of the global bound (the fastest node against the point) and the local one
        (the nodes near it): :func:`displacement_exceeds`, which leaves each point's bound in
        ``bounds`` where it is not. The bound's reach covers every reference radius, so that
        it holds for every node a row may be said to hold."""
        needed = ~skip
        # what is left of each point's skin once the growth of its own support radius is paid for
        slack = self._radius - support_radius
        reach = float(max(support_radius.max(where=needed, initial=0.0),
                          self._radius.max(where=needed, initial=0.0)))
        return displacement_exceeds(x_nodes, self._x_nodes, x_points, self._x_points, reach,
                                    slack, points=needed, work=self._box_work,
                                    bounds=bounds) == 0

    def _incomplete(self, x_nodes, x_points, radius, skip, check
                    ) -> tuple[np.ndarray, CellList | None]:
        """The points of ``check`` (not skipped; np.intc, increasing) whose lists lack a node
        within ``radius`` of them, and the cell list of the nodes that found them."""
        if np.all(skip) or not check.any():
            return np.zeros(0, dtype=np.intc), None
        cells = CellList(x_nodes, CELL_FRACTION * float(np.median(radius[~skip])))
        visit = self._visit[check[self._visit]]  # the build's order: any order gives the counts
        if len(visit) != np.count_nonzero(check):  # a point skipped at the build is needed
            visit = cells.visiting_order(x_points, np.flatnonzero(check).astype(np.intc))
        missing = count_missing(cells, x_points, x_nodes, radius, self.indptr, self.indices,
                                visit, np.zeros(len(x_nodes), dtype=np.intc))
        return np.flatnonzero(missing).astype(np.intc), cells

    def _rebuild_rows(self, rows, cells: CellList, x_points, support_radius) -> None:
        """The lists of the points ``rows`` made again (every node within ``support_radius
        (1 + skin)``, found through ``cells``) and spliced into the others
        (``fortran/csr.f90``, splice_rows): the rows of a full build, the cost of a search of
        these points and a copy of the rest."""
        x = np.ascontiguousarray(x_points[rows])
        radius = np.asarray(support_radius, dtype=np.float64)[rows] * (1 + self.skin)
        visit = cells.visiting_order(x, np.arange(len(rows), dtype=np.intc))
        new_ptr, new_indices = within_radius(cells, x, radius, visit=visit)
        old_ptr, old_indices = self.indptr, self.indices
        nout = len(old_indices) - int(np.sum(old_ptr[rows + 1] - old_ptr[rows])) + len(new_indices)
        out_ptr = np.empty_like(old_ptr)
        out_indices = np.empty(max(nout, 1), dtype=np.intc)
        _kernels.splice_rows(old_ptr, old_indices if len(old_indices) else np.zeros(1, np.intc),
                             rows, new_ptr, new_indices if len(new_indices) else
                             np.zeros(1, np.intc), out_ptr, out_indices)
        self.indptr, self.indices = out_ptr, out_indices[:nout]
        self._transposed = None

    def _set_reference(self, x_nodes, x_points, radius, skip) -> None:
        """The lists are complete within ``radius`` of the current positions (skipped points aside)."""
        self._x_nodes, self._x_points = x_nodes.copy(), x_points.copy()
        self._radius = np.array(radius, dtype=np.float64)
        self._unchecked = skip.copy()

    def _build(self, x_nodes, x_points, support_radius, skip=None) -> None:
        """Lists of every node within ``support_radius (1 + skin)`` of each point; ``skip``
        points get empty rows (and are marked unchecked: needing one again rebuilds)."""
        skip = np.zeros(len(x_points), dtype=bool) if skip is None else skip
        radius = np.asarray(support_radius, dtype=np.float64) * (1 + self.skin)
        self.indptr = self.indices = self._transposed = None  # released before the new lists
        if np.all(skip) or len(x_nodes) == 0:
            self.indptr = np.zeros(len(x_points) + 1, dtype=np.intc)
            self.indices = np.zeros(0, dtype=np.intc)
            self._visit = np.zeros(0, dtype=np.intc)
        else:
            cells = CellList(x_nodes, CELL_FRACTION * float(np.median(radius[~skip])))
            self._visit = cells.visiting_order(x_points, np.flatnonzero(~skip).astype(np.intc))
            with using_threads(self.threads):
                self.indptr, self.indices = within_radius(cells, x_points, radius,
                                                          visit=self._visit)
        self._n_nodes = len(x_nodes)
        self._transposed = None
        self._set_reference(x_nodes, x_points, radius, skip)
        self.builds += 1

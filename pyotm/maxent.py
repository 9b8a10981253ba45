"""Local maximum-entropy shape functions (Arroyo & Ortiz 2006) at material points.

The formulas, parameters and defaults are in ``docs/maxent.md``; the kernel is
``fortran/maxent.f90`` (one OpenMP iteration per point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels
from ._threads import using_threads
from .neighbours import CELL_FRACTION, CellList, within_radius

# Newton on log Z stops when |r|/h <= RESIDUAL_TOL (r = sum_a N_a (x - x_a), the first-order
# consistency residual), so that sum N_a x_a = x holds to ~1e-13 h; MAX_ITERATIONS bounds it
# (measured: a point on a face, edge or vertex of the hull needs ~30 from a cold start, an
# interior point 3 to 4).
RESIDUAL_TOL = 1e-13
MAX_ITERATIONS = 100

STATUS_TEXT = {
    1: "Newton on log Z did not converge in {it} iterations: the point is outside (or on the "
       "boundary of) the convex hull of its neighbours, or they are coplanar",
    2: "the line search of Newton on log Z stalled: the point is outside the convex hull of "
       "its neighbours, or they are coplanar",
    3: "the Hessian J of log Z is singular at the solution: the neighbours are coplanar",
    4: "fewer than 4 of its neighbours lie within the support radius",
    5: "its row of the compact output is shorter than its support",  # only inside shape_functions
}


@dataclass(frozen=True)
class ShapeFunctions:
    """Max-ent shape functions at M points as CSR rows, one row a point.

    indptr : (M+1,) np.intc and indices : (nnz,) np.intc, 0-based node ids of each row;
    values : (nnz,) N_a(x_p);
    gradient_matrix : (M, 3, 3) symmetric G_p [1/m^2] and gradient_offset : (M, 3) g_p [1/m],
    the coefficients of the gradients, ``grad N_a(x_p) = N_a (G_p (x_p - x_a) + g_p)`` (A&O
    eq. 39; docs/maxent.md, "Stored gradients"): twelve numbers a point instead of three a
    node, and the kernels form each gradient where they read it (:attr:`gradients` gives them
    all, for inspection and tests);
    points : (M, 3) and nodes : (N, 3), the positions x_p and x_a the functions were evaluated
    at [m] (copies: the gradients hold while the bodies move on);
    lam : (M, 3) Lagrange multipliers lambda [1/m] (pass as ``lam0`` to warm-start the next call);
    iterations : (M,) np.intc, Newton iterations used at each point;
    status : (M,) np.intc, 0 where the point converged, else a key of ``STATUS_TEXT`` (only
    with ``strict=False``; its row is then all zeros);
    support_size : (M,) np.intc, the nodes within the support of each point (0 where skipped).
    """

    indptr: np.ndarray
    indices: np.ndarray
    values: np.ndarray
    gradient_matrix: np.ndarray
    gradient_offset: np.ndarray
    points: np.ndarray
    nodes: np.ndarray
    lam: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    support_size: np.ndarray | None = None

    @property
    def gradients(self) -> np.ndarray:
        """grad N_a(x_p) [1/m] of every slot, (nnz, 3), formed from the coefficients (a new
        array; zero where N_a = 0)."""
        rows = np.repeat(np.arange(len(self.indptr) - 1), np.diff(self.indptr))
        d = self.points[rows] - self.nodes[self.indices]
        affine = np.einsum("kij,kj->ki", self.gradient_matrix[rows], d)
        return self.values[:, None] * (affine + self.gradient_offset[rows])


def support_radius(spacing, gamma: float = 1.8, tol0: float = 1e-6):
    """Radius h sqrt(-ln tol0 / gamma) [m] beyond which the prior exp(-beta |x - x_a|^2) < tol0."""
    return np.asarray(spacing, dtype=np.float64) * np.sqrt(-np.log(tol0) / gamma)


def ball_neighbours(nodes: np.ndarray, points: np.ndarray, radius) -> tuple[np.ndarray, np.ndarray]:
    """CSR ``(indptr, indices)`` (np.intc) of the nodes within ``radius`` (float or (M,)) of each
    point, rows in increasing node order: the cell-list search of ``pyotm.neighbours``, on the
    current OpenMP threads (the sets of a cKDTree ``query_ball_point``)."""
    radius = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=np.float64),
                                                  (len(points),)))
    cells = CellList(nodes, CELL_FRACTION * float(np.median(radius)) if len(radius) else 1.0)
    return within_radius(cells, points, radius)


def shape_functions(nodes, points, spacing, gamma=1.8, tol0=1e-6, *, neighbours=None, lam0=None,
                    lam_retry=None, threads=None, strict=True, skip=None, out=None,
                    metric=None, capacity=None) -> ShapeFunctions:
    """Local max-ent shape functions N_a and gradients grad N_a at ``points``.

    N_a(x) = exp(-beta |x - x_a|^2 + lam . (x - x_a)) / Z(x, lam), beta = gamma / h^2, with lam
    minimising log Z (first-order consistency, sum_a N_a x_a = x), found by Newton's method to
    |r|/h <= 1e-13; grad N_a = -N_a J^-1 (x - x_a) at constant beta.

    Parameters
    ----------
    nodes : (N, 3) float array, nodal positions x_a [m].
    points : (M, 3) float array, evaluation points x_p [m].
    spacing : float or (M,) array, nodal spacing h at each point [m], > 0.
    gamma : float > 0, locality parameter (beta = gamma / h^2); default 1.8 (docs/maxent.md).
    tol0 : float in (0, 1), prior cut-off: the nodes of a point are those within
        h sqrt(-ln tol0 / gamma) of it.
    neighbours : optional CSR ``(indptr (M+1,), indices (nnz,))`` of 0-based node ids per point
        (e.g. a Verlet list): candidates. Only those within the support radius take part; the
        others get N_a = 0 and grad N_a = 0 in the returned rows, so the result is bitwise that
        of the exact support, whatever the skin of the list.
    lam0 : optional (M, 3) warm start for the multipliers [1/m] (``ShapeFunctions.lam`` of a
        previous call); default zero.
    lam_retry : optional (M, 3) second start [1/m]: where Newton fails from ``lam0`` (no
        convergence, or a stalled line search), it starts again from ``lam_retry`` (the solver
        passes the last multipliers when ``lam0`` is extrapolated from them; ``iterations`` then
        counts both tries).
    threads : optional number of OpenMP threads for this call (and of the neighbour search); default
        the current OpenMP setting.
    skip : optional (M,) bool, points not to compute (their rows are zeros, status 0), e.g.
        points that have left the simulation.
    strict : if False, a point where Newton fails (or with fewer than 4 nodes within its support)
        does not raise: its row is all zeros and ``status`` says why (``STATUS_TEXT``).
    out : optional buffers to write the result into, so that a time loop allocates nothing
        per step: ``(values, indices, gradient_matrix, gradient_offset, points, nodes)``,
        C-contiguous arrays of the dtypes and trailing shapes of the result's fields, at least
        as long (views of their first entries are used; ``indices`` is only used, and may be
        None, without ``capacity``). Every entry of the views is written; a buffer that does not
        fit is ignored (a new array is made).
    capacity : optional (M,) integer array >= 0: compact rows. Row p then holds
        ``capacity[p]`` slots: the nodes within its support first (in the order of its
        candidates; their N_a and the coefficients bitwise those of the full rows), then slots
        of value zero (on the id of its last node). A row too short for its support is
        lengthened to it and the call made again, so that any capacity gives the same
        functions; the solver passes each point's last support size with ``CAPACITY_SLACK``
        slots more, so that the rows hold ~45 instead of the ~65 candidates of a Verlet list.
    metric : optional (M, 3, 3) C-contiguous float array T_p: distances are measured as
        |T_p (x - x_a)| / h, an ellipsoidal support (docs/maxent.md, "Deformed supports"; the
        solver's ``support = "deformed"`` passes ``T_p = lambda_max F_p^-1``). The functions are
        the isotropic ones of the coordinates T_p x, so consistency holds as without it; with
        singular values of T_p >= 1 the support lies inside the ball of radius
        h sqrt(-ln tol0 / gamma). ``lam`` is then the multiplier of those coordinates.

    Returns
    -------
    ShapeFunctions (CSR rows, one per point).

    Raises
    ------
    ValueError naming the argument, or the index of the point, that is bad: non-finite or
    wrongly shaped input, spacing or gamma not > 0, tol0 outside (0, 1), a point with fewer
    than 4 neighbours, or a point where Newton fails (outside the convex hull of its neighbours).
    """
    nodes = _coordinates("nodes", nodes)
    points = _coordinates("points", points)
    m = len(points)
    gamma = _positive_scalar("gamma", gamma)
    tol0 = float(tol0)
    if not 0.0 < tol0 < 1.0:
        raise ValueError(f"tol0 must lie in (0, 1), got {tol0!r}")
    h = _spacing(spacing, m)
    lam = np.zeros((m, 3)) if lam0 is None else _lam0(lam0, m)
    capacity = None if capacity is None else _capacity(capacity, m)
    retry = _NO_RETRY if lam_retry is None else _multipliers(lam_retry, m, "lam_retry")
    with using_threads(threads):
        if neighbours is None:
            indptr, indices = ball_neighbours(nodes, points, support_radius(h, gamma, tol0))
        else:
            indptr, indices = _csr(neighbours, m, len(nodes))
        if strict:
            _check_neighbour_counts(indptr, support_radius(h, gamma, tol0))
        iterations = np.zeros(m, dtype=np.intc)
        status = np.zeros(m, dtype=np.intc)
        kept = np.zeros(m, dtype=np.intc)
        active = np.ones(m, dtype=np.intc) if skip is None else _skip_mask(skip, m)
        transform = _NO_METRIC if metric is None else _metric(metric, m)
        buffers = (None,) * 6 if out is None else tuple(out)
        if len(buffers) != 6:
            raise ValueError(f"out must hold 6 buffers, got {len(buffers)}")
        matrix = _buffer(buffers[2], (m, 3, 3), np.float64)
        offset = _buffer(buffers[3], (m, 3), np.float64)
        at_points = _buffer(buffers[4], (m, 3), np.float64)
        at_nodes = _buffer(buffers[5], (len(nodes), 3), np.float64)
        np.copyto(at_points, points)
        np.copyto(at_nodes, nodes)
        while True:
            if capacity is None:
                out_ptr, out_indices = indptr, _NO_INDICES
                values = _buffer(buffers[0], (len(indices),), np.float64)
            else:
                out_ptr = np.zeros(m + 1, dtype=np.intc)
                np.cumsum(capacity, out=out_ptr[1:])
                nout = max(int(out_ptr[-1]), 1)
                values = _buffer(buffers[0], (nout,), np.float64)
                out_indices = _buffer(buffers[1], (nout,), np.intc)
            _kernels.maxent_shape_functions(points.T, nodes.T, h, gamma, -np.log(tol0) / gamma,
                                            indptr, indices, active, int(metric is not None),
                                            transform.T, RESIDUAL_TOL, MAX_ITERATIONS,
                                            int(lam_retry is not None), retry.T,
                                            int(capacity is not None), out_ptr, out_indices,
                                            lam.T, values, matrix.T, offset.T, kept, iterations,
                                            status)
            short = status == 5
            if not short.any():
                break
            capacity = np.where(short, kept, capacity)  # the same call with longer rows
            lam = np.zeros((m, 3)) if lam0 is None else _lam0(lam0, m)
        if capacity is not None:  # the kernel had at least one slot; the rows have out_ptr[-1]
            nout = int(out_ptr[-1])
            indptr, indices, values = out_ptr, out_indices[:nout], values[:nout]
    failed = np.flatnonzero(status)
    if failed.size and strict:
        p = int(failed[0])
        reason = STATUS_TEXT[int(status[p])].format(it=MAX_ITERATIONS)
        raise ValueError(f"point {p} (x = {points[p].tolist()}): {reason}; "
                         f"{failed.size} points failed")
    return ShapeFunctions(indptr, indices, values, matrix, offset, at_points, at_nodes, lam,
                          iterations, status, kept)


#: the kernel's metric, retry and compact-index arguments where there are none (not read)
_NO_METRIC = np.zeros((1, 3, 3))
_NO_RETRY = np.zeros((1, 3))
_NO_INDICES = np.zeros(1, dtype=np.intc)


def _capacity(capacity, m):
    capacity = np.asarray(capacity)
    if capacity.shape != (m,) or not np.issubdtype(capacity.dtype, np.integer):
        raise ValueError(f"capacity must be an integer array of shape ({m},), got "
                         f"{capacity.dtype} {capacity.shape}")
    if len(capacity) and capacity.min() < 0:
        raise ValueError(f"capacity must be >= 0, got {capacity.min()}")
    if capacity.sum(dtype=np.int64) >= np.iinfo(np.intc).max:
        raise ValueError("capacity: more slots in all than a 32-bit index can hold")
    return capacity


def _buffer(array, shape, dtype):
    """The first ``shape[0]`` rows of ``array`` if it is a C-contiguous array of ``dtype`` and
    trailing shape ``shape[1:]`` with at least that many, else a new array of ``shape``."""
    if (isinstance(array, np.ndarray) and array.dtype == dtype and array.shape[1:] == shape[1:]
            and len(array) >= shape[0] and array.flags.c_contiguous):
        return array[:shape[0]]
    return np.empty(shape, dtype=dtype)


def _metric(metric, m):
    metric = np.asarray(metric)
    if metric.shape != (m, 3, 3) or metric.dtype != np.float64 or not metric.flags.c_contiguous:
        raise ValueError(f"metric must be a C-contiguous float64 array of shape ({m}, 3, 3), got "
                         f"{metric.dtype} {metric.shape}")
    if not np.isfinite(metric).all():
        bad = int(np.flatnonzero(~np.isfinite(metric).reshape(m, 9).all(1))[0])
        raise ValueError(f"metric must be finite; metric[{bad}] is not")
    return metric


def _check_neighbour_counts(indptr, radius):
    counts = np.diff(indptr)
    few = np.flatnonzero(counts < 4)
    if few.size:
        p = int(few[0])
        raise ValueError(f"point {p} has {int(counts[p])} neighbours (at least 4 non-coplanar "
                         f"ones are needed; support radius {radius[p]:.3g} m); {few.size} points "
                         f"have fewer than 4")


def _skip_mask(skip, m):
    skip = np.asarray(skip)
    if skip.shape != (m,) or skip.dtype != np.bool_:
        raise ValueError(f"skip must be a bool array of shape ({m},), got {skip.dtype} {skip.shape}")
    return np.ascontiguousarray(~skip, dtype=np.intc)


def _coordinates(name, x):
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] == 0:
        raise ValueError(f"{name} must have shape (n, 3) with n >= 1, got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} must be finite; row {int(np.flatnonzero(~np.isfinite(x).all(1))[0])} is not")
    return x


def _positive_scalar(name, value):
    value = float(value)
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def _spacing(spacing, m):
    h = np.asarray(spacing, dtype=np.float64)
    if h.ndim == 0:
        h = np.full(m, _positive_scalar("spacing", h))
    elif h.shape != (m,):
        raise ValueError(f"spacing must be a float or have shape ({m},) like points, got {h.shape}")
    bad = np.flatnonzero(~(np.isfinite(h) & (h > 0.0)))
    if bad.size:
        raise ValueError(f"spacing must be finite and > 0; spacing[{bad[0]}] = {h[bad[0]]!r}")
    return np.ascontiguousarray(h)


def _csr(neighbours, m, n):
    try:
        indptr, indices = neighbours
    except (TypeError, ValueError):
        raise ValueError("neighbours must be a pair (indptr, indices)") from None
    indptr = np.ascontiguousarray(indptr, dtype=np.intc)
    indices = np.ascontiguousarray(indices, dtype=np.intc)
    if indptr.shape != (m + 1,) or indices.ndim != 1:
        raise ValueError(f"neighbours: indptr must have shape ({m + 1},) and indices be 1-D, "
                         f"got {indptr.shape} and {indices.shape}")
    if indptr[0] != 0 or indptr[-1] != len(indices) or (np.diff(indptr) < 0).any():
        raise ValueError(f"neighbours: indptr must rise from 0 to len(indices) = {len(indices)}")
    if indices.size:
        low, high = _kernels.index_range(indices)  # one parallel pass: it runs every step
        if low < 0 or high >= n:
            raise ValueError(f"neighbours: indices must lie in [0, {n}), got [{low}, {high}]")
    return indptr, indices


def _lam0(lam0, m):
    """A copy of ``lam0`` (the kernel overwrites it with the converged multipliers)."""
    return np.array(_multipliers(lam0, m, "lam0"), order="C", copy=True)


def _multipliers(lam, m, name):
    lam = np.ascontiguousarray(lam, dtype=np.float64)
    if lam.shape != (m, 3):
        raise ValueError(f"{name} must have shape ({m}, 3) like points, got {lam.shape}")
    if not np.isfinite(lam).all():
        raise ValueError(f"{name} must be finite")
    return lam

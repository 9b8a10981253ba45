"""Eigenerosion fracture, eqs. (3)-(5) of Li, Pandolfi & Ortiz (2014); see docs/eigenerosion.md.

A material point p fails (eq. 5) when its energy-release rate over the epsilon-ball, eq. (3),

    G_p = (C eps / m_p) sum_{q in B_eps(p), q intact} m_q W_q,   m_p = sum_{q in B_eps(p), q intact} m_q,

reaches the critical energy-release rate G_c. ``W`` is ``MaterialPoints.energy_density``, the
incremental free-energy density per unit *reference* volume [J/m^3], so ``G`` is in J/m^2.
Eroded neighbours are left out of both sums; all points with ``G >= G_c`` on the same state fail
together. Failed points keep their mass on the nodes until they are connected to no live node
(``discarded_points``).

Public API: ``Eigenerosion`` (the criterion, with its own ``EpsilonNeighbours`` Verlet list),
``energy_release_rate`` (the kernel on a given candidate list), ``discarded_points`` and
``mass_budget`` (mass bookkeeping), and the normalising constants ``C_3D`` and ``C_2D``.
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels
from ._threads import using_threads
from .neighbours import (CELL_FRACTION, BoxWork, CellList, count_missing,
                         displacement_exceeds, within_radius)

#: Normalising constant of eq. (3) in 3-D: the value for which the ball average of the LEFM
#: mode-I crack-front field returns Griffith's G = K^2 (1 - nu^2) / E, 64 (1 - nu) / (3 (5 - 8 nu)),
#: at nu = 0.3 (304L, Table 1): 5.744. A pre-cracked strip run by the solver starts its crack at
#: K_I / K_Ic = 0.93 (H = 6.5 h, eps = 1.2 h), converging to 1 as h -> 0, whereas the geometric
#: value 4/3 gives 1.93 (docs/eigenerosion.md, docs/eigenerosion_verification.md).
C_3D = 64.0 * (1.0 - 0.3) / (3.0 * (5.0 - 8.0 * 0.3))
#: The same argument in 2-D (plane strain, per unit thickness): pi eps^2 W / (2 eps).
C_2D = math.pi / 2.0

#: Measured uniform (pre-necking) strain of the cap's fragments: equibiaxial log strain 0.38,
#: through-thickness -0.76 (Campbell et al. 2007, as quoted by the paper, §4), at the shell's
#: stretching rate, ~1e4 1/s (1.8 km/s over the 200 mm radius of curvature).
UNIFORM_STRAIN_AT_FAILURE = 0.38
UNIFORM_STRAIN_RATE = 1e4
#: epsilon of the ball rule (``epsilon_geometric_mean``) at the discretisation of the paper's
#: own simulation, the one its uniform strain was compared with: the cap's `paper` preset,
#: material-point spacing 0.2986 mm (docs/eigenerosion.md), thickness 3 mm.
REFERENCE_EPSILON = math.sqrt(0.2986e-3 * 3e-3)
#: C of eq. (3) for 304L, fixed once by the uniform strain: an equibiaxial membrane of 304L at
#: UNIFORM_STRAIN_RATE reaches G_c / (C REFERENCE_EPSILON) at UNIFORM_STRAIN_AT_FAILURE, with W
#: the incremental free energy (`pyotm.material.membrane`; W = 62.14 MJ/m^3 there, G_c = 28 kN/m).
#: Tested in tests/test_fracture_criterion.py. The same C serves every resolution.
C_UNIFORM_STRAIN = 0.476


def epsilon_geometric_mean(spacing: float, length: float) -> float:
    """Ball radius ``eps = sqrt(s L)`` [m]: the geometric mean of the material-point spacing
    ``s`` (the discretisation size) and the body's macroscopic size ``L`` (for a shell, its
    thickness). It lies between the two, as the paper asks (§2, after eq. 5), and shrinks as
    ``h^(1/2)``, less rapidly than h, so the number of points per ball grows as ``(L/s)^(3/2)``.
    """
    return math.sqrt(_positive("spacing", spacing) * _positive("length", length))

#: rules for epsilon: "geometric-mean" (default), "spacing" (epsilon_over_spacing x the spacing)
EPSILON_RULES = ("geometric-mean", "spacing")


def _positive(name: str, value) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return value


def _positions(name: str, x) -> np.ndarray:
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[1] != 3 or x.dtype != np.float64 or not x.flags.c_contiguous:
        raise ValueError(f"{name} must be a C-contiguous float64 array of shape (M, 3), got "
                         f"shape {x.shape} dtype {x.dtype}")
    return x


def _per_point(name: str, a, m: int, dtype=np.float64) -> np.ndarray:
    a = np.asarray(a)
    if a.shape != (m,) or a.dtype != dtype or not a.flags.c_contiguous:
        raise ValueError(f"{name} must be a C-contiguous {np.dtype(dtype)} array of shape ({m},), "
                         f"got shape {a.shape} dtype {a.dtype}")
    return a


def _csr(indptr, indices, m: int, n_targets: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a 0-based np.intc CSR list with ``m`` rows whose entries index ``n_targets`` items."""
    indptr = _per_point("indptr", indptr, m + 1, np.intc)
    indices = np.asarray(indices)
    if indices.ndim != 1 or indices.dtype != np.intc or not indices.flags.c_contiguous:
        raise ValueError(f"indices must be a C-contiguous np.intc array of shape (nnz,), got "
                         f"shape {indices.shape} dtype {indices.dtype}")
    if indptr[0] != 0 or indptr[-1] != len(indices) or np.any(np.diff(indptr) < 0):
        raise ValueError(f"indptr must rise from 0 to len(indices)={len(indices)}, got "
                         f"indptr[0]={indptr[0]}, indptr[-1]={indptr[-1]}")
    if len(indices) and (indices.min() < 0 or indices.max() >= n_targets):
        raise ValueError(f"indices must be {what} in [0, {n_targets}), got range "
                         f"[{indices.min()}, {indices.max()}]")
    return indptr, indices


class EpsilonNeighbours:
    """Candidate epsilon-neighbours of every material point, reused across steps (Verlet skin).

    The list holds every pair of intact points closer than ``epsilon + skin`` at the positions
    of its last build, found through a cell list of the intact points in two OpenMP passes of
    ``fortran/neighbours.f90`` (count, then fill) straight into CSR, rows in increasing order:
    the pairs of a cKDTree ``query_pairs`` (tests/test_cell_lists.py). The distance of a pair
    (p, q) has changed since then by at most ``max_q |u_q - u_mean| + |u_p - u_mean|``
    (``u_mean`` the mean displacement of the points that count, so a body in flight costs
    nothing), or locally by the displacements of the points near p; while the smaller is
    within the skin at every point whose row is needed (``displacement_exceeds``), no
    neighbour of those can be missing. When it is not, the list is checked exactly: through a new
    cell list, the intact points within ``epsilon + skin/2`` of each intact point that its row
    lacks are counted (``count_missing``); if there are none, the list is kept and the bound
    starts again from the current positions with half the skin, otherwise it is rebuilt. The
    kernel keeps only the candidates within ``epsilon`` of the current positions. A point's own
    index is not in its list.
    """

    def __init__(self, epsilon: float, skin: float):
        self.epsilon = _positive("epsilon", epsilon)
        skin = float(skin)
        if not (math.isfinite(skin) and skin >= 0.0):
            raise ValueError(f"skin must be a finite non-negative length [m], got {skin!r}")
        self.skin = skin
        self.builds = 0
        self.checks = 0
        self._x_reference: np.ndarray | None = None
        self._covered = 0.0  # the list holds every pair within this distance at _x_reference
        self._rows = None  # the points whose rows it holds (None: every intact point)
        self.indptr = self.indices = None
        self.checked_list = None  # the indices array that Eigenerosion last validated
        self._box_work = BoxWork()  # the bound's boxes, kept between steps
        self._listing_others = None  # (indices, rows, their rows that list others)

    def release(self) -> None:
        """Let the list go; the next :meth:`update` builds it again."""
        self.indptr = self.indices = self.checked_list = self._x_reference = None
        self._covered = 0.0
        self._box_work = BoxWork()
        self._listing_others = None

    def rows_listing_others(self, rows: np.ndarray) -> np.ndarray:
        """(M,) np.intc: 1 at the rows of the list's ``rows`` (bool, a rank's points) that list
        a point outside them (a ghost), the only rows in which a hot ghost can appear
        (:func:`within_reach`); found once a list and ``rows``."""
        cached = self._listing_others
        if cached is None or cached[0] is not self.indices or cached[1] is not rows:
            others = _rows_listing_others(self.indptr, self.indices, rows)
            self._listing_others = cached = (self.indices, rows, others)
        return cached[2]

    def update(self, x: np.ndarray, intact=None, needed=None, rows=None
               ) -> tuple[np.ndarray, np.ndarray]:
        """CSR candidate list (indptr (M+1,), indices (nnz,), np.intc) valid at positions ``x``.

        ``intact`` (M,) bool, optional: only these points need neighbours (eq. 3 ignores failed
        points, and failure is final). The list is then built over them, and only their motion
        counts for a rebuild, so that eroded debris flying off does not force one every step.
        ``needed`` (M,) bool, optional (default ``intact``): the intact points whose rows must be
        complete now; the local bound is taken at them alone (the targets are every intact
        point), so the other rows may lack pairs after this call. The list itself, and its
        reference after an exact check or a build, are complete for every intact point.
        ``rows`` (M,) bool, optional: the list holds the rows of these points only (a rank's
        own in a distributed run), the others are empty; their targets are still every intact
        point. A call with other ``rows`` than the list's builds it again. In a distributed
        run ``x`` is what a rank holds: current at the ``intact`` points (its own and its
        ghosts'; the others count as failed), and where it is stale, beyond the list's reach
        of every row (:class:`pyotm.distributed.PointHalo`), so the list and its bound are
        exact on it alone.
        """
        x = _positions("x", x)
        intact = np.ones(len(x), dtype=bool) if intact is None else np.asarray(intact, dtype=bool)
        needed = intact if needed is None else intact & np.asarray(needed, dtype=bool)
        if rows is not None:
            needed = needed & rows
        build = (self._x_reference is None or self._x_reference.shape != x.shape
                 or not _same_rows(self._rows, rows))
        check = not build and not self._within_bound(x, intact, needed)
        if build:
            self._build(x, intact, rows)
        elif check:
            radius = self.epsilon + 0.5 * self.skin
            if self._complete(x, intact, radius):
                self._x_reference, self._covered = x.copy(), radius
                self.checks += 1
            else:
                self._build(x, intact, rows)
        return self.indptr, self.indices

    def _cells(self, x: np.ndarray, keep: np.ndarray, radius: float) -> CellList:
        return CellList(x[keep], CELL_FRACTION * radius, ids=keep)

    def _visit(self, cells: CellList) -> np.ndarray:
        """The points whose rows the list holds, in the cells' order."""
        order = cells.order
        return order if self._rows is None else order[self._rows[order]]

    def _build(self, x: np.ndarray, intact: np.ndarray, rows=None) -> None:
        keep = np.flatnonzero(intact)
        radius = self.epsilon + self.skin
        self.indptr = self.indices = self.checked_list = None  # released before the new list
        self._rows = None if rows is None else np.array(rows, dtype=bool)
        if len(keep):
            cells = self._cells(x, keep, radius)  # its order: the intact points by cell
            self.indptr, self.indices = within_radius(cells, x, np.full(len(x), radius),
                                                      exclude_self=True, visit=self._visit(cells))
        else:
            self.indptr = np.zeros(len(x) + 1, dtype=np.intc)
            self.indices = np.zeros(0, dtype=np.intc)
        self._x_reference, self._covered = x.copy(), radius
        self.builds += 1

    def _within_bound(self, x: np.ndarray, intact: np.ndarray, needed: np.ndarray) -> bool:
        """Whether no intact point can have come within epsilon of a ``needed`` point since the
        reference, by the smaller at each needed point of the global bound and the local one
        (:func:`displacement_exceeds`, the intact points as targets). A pair's distance has
        changed by at most |u_q - u_p|, so the bound at p alone decides whether the row of p is
        complete; no other row enters."""
        return displacement_exceeds(x, self._x_reference, x, self._x_reference, self.epsilon,
                                    self._covered - self.epsilon, targets=intact,
                                    points=needed, work=self._box_work) == 0

    def _complete(self, x: np.ndarray, intact: np.ndarray, radius: float) -> bool:
        """Whether the list holds every pair of intact points within ``radius`` of each other."""
        keep = np.flatnonzero(intact)
        if not len(keep):
            return True
        cells = self._cells(x, keep, radius)
        missing = count_missing(cells, x, x, np.full(len(x), radius), self.indptr, self.indices,
                                self._visit(cells), ~intact, exclude_self=True)
        return not np.any(missing)


def _same_rows(held, rows) -> bool:
    if held is None or rows is None:
        return held is None and rows is None
    return held is rows or np.array_equal(held, rows)


#: rows of a candidate list checked at once by ``energy_release_rate`` (its temporaries: 5 B
#: per entry of the block, so that a new list's check stays small beside the list)
ROW_CHUNK = 2**16


def energy_release_rate(x, mass, energy_density, failed, indptr, indices, C: float,
                        epsilon: float, threads: int | None = None) -> np.ndarray:
    """Energy-release rate G (M,) [J/m^2] of every material point, eq. (3); 0 for failed points.

    x (M, 3) current positions [m]; mass (M,) [kg], > 0; energy_density (M,) W per unit reference
    volume [J/m^3]; failed (M,) bool; indptr, indices: np.intc CSR candidate list of each point's
    neighbours (excluding itself; candidates farther than ``epsilon`` are ignored); C: normalising
    constant (``C_3D``); epsilon: radius of the ball [m]. Failed neighbours are left out of both
    sums of eq. (3)-(4).
    """
    args = _rate_arguments(x, mass, energy_density, failed, indptr, indices, C, epsilon)
    return _rates(*args, threads)


def _rate_arguments(x, mass, energy_density, failed, indptr, indices, C, epsilon) -> tuple:
    """The arguments of :func:`energy_release_rate`, checked (``ValueError`` naming the bad one)."""
    x = _positions("x", x)
    m = len(x)
    mass = _per_point("mass", mass, m)
    energy_density = _per_point("energy_density", energy_density, m)
    failed = _per_point("failed", failed, m, np.bool_)
    indptr, indices = _csr(indptr, indices, m, m, "material-point indices")
    for lo in range(0, m, ROW_CHUNK):  # rows a block at a time: bounded temporaries
        hi = min(lo + ROW_CHUNK, m)
        rows = np.repeat(np.arange(lo, hi, dtype=np.intc), np.diff(indptr[lo:hi + 1]))
        if np.any(indices[indptr[lo]:indptr[hi]] == rows):
            raise ValueError("indices must not list a point among its own neighbours (p is "
                             "always in its own ball and is counted once by the kernel)")
    C = _positive("C", C)
    epsilon = _positive("epsilon", epsilon)
    intact = ~failed
    if not np.all(mass[intact] > 0.0):
        raise ValueError(f"mass of intact points must be > 0, got min {mass[intact].min()!r}")
    return x, mass, energy_density, failed, indptr, indices, C, epsilon


def _rates(x, mass, energy_density, failed, indptr, indices, C, epsilon, threads,
           points=None) -> np.ndarray:
    """The kernel of :func:`energy_release_rate` on arguments already checked, at ``points``
    (np.intc indices; default all), zero elsewhere."""
    m = len(x)
    g = np.zeros(m)
    if m == 0:
        return g
    if points is None:
        points = np.arange(m, dtype=np.intc)
    if len(points) == 0:
        return g
    if len(indices) == 0:
        indices = np.zeros(1, dtype=np.intc)  # f2py needs an allocated array; indptr spans none
    with using_threads(threads):
        _kernels.energy_release_rate(x.T, mass, energy_density, failed.astype(np.intc), indptr,
                                     indices, points, C * epsilon, epsilon, g)
    return g


#: relative margin of ``within_reach``: the rounding of a ball's sums (tens of terms, 1e-16
#: each) is far below it, so no point that the full evaluation fails is left out
REACH_MARGIN = 1e-12


def within_reach(energy_density, failed, indptr, indices, critical_energy_density,
                 rows=None, listing_others=None) -> np.ndarray:
    """Indices (np.intc, sorted) of the intact points whose G of eq. (3) can reach G_c: those with
    an intact point of ``W >= critical_energy_density`` (``G_c / (C eps)``, with a relative
    margin of ``REACH_MARGIN`` below it for the rounding of the sums) in their epsilon-ball.

    G_p is C eps times a mass-weighted mean of the intact W in the ball of p, so it is below
    C eps max W there; a point with no such W in its ball cannot fail on this state. The ball of
    p holds q exactly when the ball of q holds p, so the points within reach are the hot points
    and their rows of the epsilon-list (``indptr``, ``indices``: every intact point within
    epsilon of each, and more). ``rows`` (M,) bool, optional: the list holds the rows of these
    points only (``EpsilonNeighbours.update``), and the points within reach among them are
    returned: the hot ones and those with a hot point in their own row (the same set, by the
    symmetry of the balls): the rows of the hot points among them, and the rows that list a hot
    point outside them (a ghost), which are among the rows ``listing_others`` ((M,) np.intc,
    :meth:`EpsilonNeighbours.rows_listing_others`; found here where not given).
    """
    hot_mask = ~failed & (energy_density >= critical_energy_density * (1.0 - REACH_MARGIN))
    near = np.zeros(len(failed), dtype=bool)
    if rows is None:
        _mark_rows(near, np.flatnonzero(hot_mask), indptr, indices)
        return np.flatnonzero(near & ~failed).astype(np.intc)
    _mark_rows(near, np.flatnonzero(hot_mask & rows), indptr, indices)
    hot_others = hot_mask & ~rows
    if hot_others.any() and len(indices):
        if listing_others is None:
            listing_others = _rows_listing_others(indptr, indices, rows)
        near |= _rows_listing(indptr, indices, hot_others, listing_others).astype(bool)
    return np.flatnonzero(near & rows & ~failed).astype(np.intc)


def _mark_rows(near: np.ndarray, hot: np.ndarray, indptr, indices) -> None:
    """``near`` set at the points ``hot`` and at every entry of their rows."""
    if not len(hot):
        return
    start, stop = indptr[hot], indptr[hot + 1]
    length = stop - start
    offsets = np.repeat(start - np.cumsum(length) + length, length) + np.arange(length.sum())
    near[hot] = True
    near[indices[offsets]] = True


def _rows_listing_others(indptr, indices, rows: np.ndarray) -> np.ndarray:
    """(M,) np.intc: 1 at the rows among ``rows`` (bool) that list a point outside them."""
    return _rows_listing(indptr, indices, ~rows, rows.astype(np.intc))


def _rows_listing(indptr, indices, flagged: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(M,) np.intc: 1 at the rows among ``rows`` (np.intc 0/1) that list a ``flagged`` (bool)
    point (fortran/erosion.f90, one pass over those rows' entries)."""
    holding = np.zeros(len(flagged), dtype=np.intc)
    if len(indices):
        _kernels.rows_listing_flagged(indptr, indices, flagged.astype(np.intc), rows, holding)
    return holding


#: the Verlet skin of the epsilon-lists as a fraction of epsilon (Eigenerosion's default)
EPSILON_SKIN_FRACTION = 0.3


class Eigenerosion:
    """Eigenerosion criterion, eqs. (3)-(5): points with G_p >= G_c fail.

    critical_energy_release_rate: G_c [J/m^2]; C: normalising constant of eq. (3) (default
    ``C_3D`` = 5.744, the LEFM value at nu = 0.3); epsilon: radius of the ball [m] (``from_spacing`` sets it as a multiple of
    the material-point spacing); skin: Verlet skin of the neighbour list [m] (default
    ``EPSILON_SKIN_FRACTION`` eps).
    """

    def __init__(self, critical_energy_release_rate: float, C: float = C_3D, *,
                 epsilon: float, skin: float | None = None):
        self.critical_energy_release_rate = _positive("critical_energy_release_rate",
                                                      critical_energy_release_rate)
        self.C = _positive("C", C)
        self.epsilon = _positive("epsilon", epsilon)
        self.neighbours = EpsilonNeighbours(self.epsilon,
                                            EPSILON_SKIN_FRACTION * self.epsilon if skin is None
                                            else skin)
        self.last_energy_release_rate: np.ndarray | None = None
        self.last_evaluated: np.ndarray | None = None

    @classmethod
    def from_spacing(cls, critical_energy_release_rate: float, spacing: float,
                     epsilon_over_spacing: float = 1.2, C: float = C_3D,
                     skin: float | None = None) -> "Eigenerosion":
        """Criterion with epsilon = ``epsilon_over_spacing`` x material-point ``spacing`` [m]."""
        ratio = _positive("epsilon_over_spacing", epsilon_over_spacing)
        return cls(critical_energy_release_rate, C,
                   epsilon=ratio * _positive("spacing", spacing), skin=skin)

    def energy_release_rate(self, x, mass, energy_density, failed,
                            threads: int | None = None, only_within_reach: bool = False,
                            owned=None) -> np.ndarray:
        """G (M,) [J/m^2] of eq. (3) at positions ``x``, via the reusable neighbour list; with
        ``only_within_reach``, at the points that can reach G_c (:func:`within_reach`) only,
        and zero at the others (whose G is below G_c); ``last_evaluated`` holds which.
        ``owned`` (M,) bool, optional, with ``only_within_reach``: G only at these points (a
        rank's own in a distributed run, whose others' G other ranks evaluate; ``failed`` then
        marks the points whose values are not current here, too)."""
        failed = _per_point("failed", failed, len(mass), np.bool_)
        nb = self.neighbours
        level = self.critical_energy_release_rate / (self.C * self.epsilon)
        points = needed = None
        if only_within_reach and nb.checked_list is not None and len(nb.indptr) == len(mass) + 1:
            # the candidates of the hot points in the present list: where its rows are complete
            # (the bound below), they hold every point within reach, and are all that is needed
            points = within_reach(energy_density, failed, nb.indptr, nb.indices, level, owned,
                                  None if owned is None else nb.rows_listing_others(owned))
            needed = np.zeros(len(mass), dtype=bool)
            needed[points] = True
        old = nb.indices
        indptr, indices = nb.update(x, ~failed, needed, owned if only_within_reach else None)
        if nb.checked_list is not indices:  # a new list: check it once
            _rate_arguments(x, mass, energy_density, failed, indptr, indices, self.C,
                            self.epsilon)
            nb.checked_list = indices
        if only_within_reach:
            if points is None or indices is not old:  # no list before, or a new one
                points = within_reach(energy_density, failed, indptr, indices, level, owned,
                                      None if owned is None else nb.rows_listing_others(owned))
            self.last_evaluated = np.zeros(len(mass), dtype=bool)
            self.last_evaluated[points] = True
        else:
            self.last_evaluated = np.ones(len(mass), dtype=bool)
        return _rates(x, mass, energy_density, failed, indptr, indices, self.C, self.epsilon,
                      threads, points)

    def update(self, material_points, threads: int | None = None, owned=None) -> np.ndarray:
        """Indices (sorted) of the intact points with G >= G_c (eq. 5), all evaluated on the
        same state; the caller fails them (``Simulation.fail``). G is evaluated only where it
        can reach G_c (:func:`within_reach`: the same failures as everywhere, at the cost of
        the points near the hot ones), and among the ``owned`` points (M,) bool where given;
        ``last_energy_release_rate`` keeps it, zero at the points not evaluated
        (``last_evaluated`` false). ``material_points``: anything with the arrays ``x``,
        ``mass``, ``energy_density`` and ``failed`` of every point (see
        :meth:`energy_release_rate`)."""
        mp = material_points
        g = self.energy_release_rate(mp.x, mp.mass, mp.energy_density, mp.failed, threads,
                                     only_within_reach=True, owned=owned)
        self.last_energy_release_rate = g
        return np.flatnonzero(~mp.failed & (g >= self.critical_energy_release_rate))


def discarded_points(indptr, indices, failed, previously_discarded=None, values=None,
                     n_nodes: int | None = None) -> np.ndarray:
    """Failed material points connected to no live node: their mass leaves the nodal mass.

    indptr (M+1,), indices (nnz,): np.intc CSR nodal neighbourhood of every material point (the
    nodes of its max-ent support); failed (M,) bool. A node is *live* when it lies in the
    neighbourhood of at least one intact point; a failed point is *connected* when at least one
    node of its own neighbourhood is live. ``values`` (nnz,) float64, optional: the shape
    functions on the entries; then only the entries with a non-zero value are the neighbourhood
    (the max-ent support of a Verlet list with extra candidates). ``n_nodes``: the number of
    nodes (default: the largest index + 1). Returns the mask (M,) of failed, unconnected
    points, or'ed with ``previously_discarded`` (discarding is final: its mass is booked once).
    """
    failed = np.asarray(failed)
    m = len(failed)
    failed = _per_point("failed", failed, m, np.bool_)
    indptr, indices = _csr(indptr, indices, m, np.iinfo(np.intc).max, "node indices")
    if values is not None:
        values = _per_point("values", values, len(indices))
    if n_nodes is None:
        n_nodes = int(indices.max()) + 1 if len(indices) else 0
    elif len(indices) and indices.max() >= n_nodes:
        raise ValueError(f"indices must be below n_nodes = {n_nodes}, got {indices.max()}")
    if previously_discarded is not None:
        previously_discarded = _per_point("previously_discarded", previously_discarded, m, np.bool_)
        if np.any(previously_discarded & ~failed):
            raise ValueError("previously_discarded holds points that are not failed")
    return unconnected_failed(indptr, indices, failed, previously_discarded, values, n_nodes)


def unconnected_failed(indptr, indices, failed, previously_discarded, values, n_nodes: int,
                       combine_live=None, live=None) -> np.ndarray:
    """:func:`discarded_points` on arguments the caller has already made valid (the solver's
    own lists, every step): no O(nnz) checks of its own. ``combine_live``, optional: a function
    that makes the live nodes of these rows (an np.intc array of 0 and 1, changed in place) the
    live nodes of every rank (the points of a distributed run are split between ranks, the
    nodes are not); it is called on every rank, whatever its rows. ``live``, optional: the live
    nodes already known (np.intc (N,), 1 where a non-zero entry of an intact point's row lies;
    the solver counts them while it lumps the nodal forces): those of these rows, which
    ``combine_live`` then combines where it is given."""
    m = len(failed)
    given = live is not None
    if not given:
        live = np.empty(max(n_nodes, 1), dtype=np.intc)
    elif len(live) != n_nodes or live.dtype != np.intc:
        raise ValueError(f"live must be {n_nodes} np.intc flags, got {len(live)} {live.dtype}")
    unconnected = np.zeros(m, dtype=np.intc)
    has_values = values is not None
    arguments = (indptr, indices if len(indices) else live,
                 values if has_values else np.zeros(1), int(has_values), failed.astype(np.intc))
    if combine_live is not None:
        if not given:  # this rank's live nodes, by a pass of its own
            if m:
                _kernels.live_nodes(*arguments, live)
            else:
                live.fill(0)
        combine_live(live)
    if m:
        _kernels.unconnected_failed_points(*arguments, int(given or combine_live is not None),
                                           live, unconnected)
    discarded = unconnected.astype(bool)
    if previously_discarded is not None:
        discarded |= previously_discarded
    return discarded


def mass_budget(mass, failed, discarded) -> dict[str, float]:
    """Masses [kg] of intact, failed-but-connected and discarded points; they sum to the total."""
    mass = np.asarray(mass, dtype=np.float64)
    failed = np.asarray(failed, dtype=bool)
    discarded = np.asarray(discarded, dtype=bool)
    if np.any(discarded & ~failed):
        raise ValueError("discarded holds points that are not failed")
    return {"intact": float(mass[~failed].sum()),
            "failed": float(mass[failed & ~discarded].sum()),
            "discarded": float(mass[discarded].sum())}

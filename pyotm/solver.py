"""The explicit OTM time step (paper, Algorithm 1) and the problem it advances.

The solver knows nothing about a particular case: a :class:`Problem` is data (nodes and material
points, a material, tractions, optional erosion) and :class:`Simulation` advances it. The body of
:meth:`Simulation.step` is Algorithm 1, one named phase per line.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from . import _kernels, assembly, maxent
from ._threads import limited_blas, using_threads
from .distributed import (GlobalPoints, Partition, PointHalo, Ranks,
                          moved_points, owned_points)
from .erosion import unconnected_failed
from .errors import SimulationError
from .neighbours import NodalNeighbourhoods
from .node_halo import NodeHalo
from .state import PARTIAL_SUMS, MaterialPoints, Nodes, SolverState


#: A loaded node with less than this fraction of the median mass of the loaded nodes is too
#: light to carry its load (Simulation._spread_light_loads).
LIGHT_NODE_FRACTION = 0.01

#: the shapes of the max-ent supports (:class:`Problem` ``support``)
SUPPORTS = ("isotropic", "deformed")
#: where the volumetric stress comes from (:class:`Problem` ``pressure``)
PRESSURES = ("local", "nodal")

#: spare capacity of the shape-function buffers when the rows outgrow them (they grow as a
#: body stretches; a reallocation costs a copy of the rows' size); they are made again, smaller,
#: when the rows need less than 1 / (1 + 2 BUFFER_HEADROOM) of them
BUFFER_HEADROOM = 0.1

#: slots of a point's row of shape functions beyond the nodes of its last support (compact
#: rows, ``maxent.shape_functions`` ``capacity``): a support grows by up to 5 nodes a step
#: while the drive deforms the shell, and a row that is too short costs the whole update again
#: (docs/maxent.md, "Compact rows")
CAPACITY_SLACK = 8

#: the ghost nodes of a distributed run are sent within the Verlet radius of the lists, this
#: fraction larger, and the step's largest nodal motion of the box of a rank's live points
#: (:meth:`Simulation._forward_nodes`): room for the supports to grow with the stretch of the
#: step (lines 4-5), before the nodal lists search them (line 9); where they grew more, a
#: second forward brings the nodes the search reaches
SUPPORT_GROWTH_MARGIN = 0.05

#: Newton on log Z (max-ent) starts at each point from the polynomial of this degree in time
#: through its last multipliers (0: the last multipliers themselves; ``extrapolation_weights``):
#: a smooth motion moves lambda smoothly, and on the fine cap at 20 us degree 3 takes 1.16
#: Newton iterations per point where the last multipliers take 2.13, to the same
#: |r|/h <= 1e-13 (docs/maxent.md, "Warm start")
WARM_START_DEGREE = 3


def extrapolation_weights(times, target: float) -> np.ndarray:
    """Weights ``w_j`` of the values at ``times`` (distinct) whose sum ``sum_j w_j f(t_j)`` is
    the polynomial through them evaluated at ``target`` (Lagrange): for equal steps,
    (2, -1), (3, -3, 1), (4, -6, 4, -1)."""
    times = np.asarray(times, dtype=np.float64)
    weights = np.ones(len(times))
    for j, tj in enumerate(times):
        for m, tm in enumerate(times):
            if m != j:
                weights[j] *= (target - tm) / (tj - tm)
    return weights


@dataclass
class Problem:
    """What to simulate.

    nodes, material_points : the discretisation (``pyotm.discretisation``); velocity boundary
    conditions are the ``fixed`` / ``prescribed_velocity`` arrays of ``nodes``.
    material : a constitutive model (``pyotm.material`` protocol).
    tractions : objects with ``add_nodal_forces(t, x_nodes, f_nodes, failed)`` adding nodal
    forces (e.g. a facet pressure; ``failed``: the erosion mask of the material points), and
    optionally ``loaded_facets(failed)``, the (k, 3) node ids whose positions those forces
    read (a distributed run then makes only those current where needed, not every node).
    erosion : optional eigenerosion model (Algorithm 1, lines 7-8).
    constraints : objects with ``constrain(x_nodes, v_nodes, mass_nodes, dt, owned=None)`` that
    change the nodal velocities of the step in place before the nodes move (e.g.
    ``pyotm.rigid_wall``), node by node; ``owned`` (N,) bool: the nodes whose reactions this
    rank books, and an optional ``sum_over_ranks(ranks)`` adds the ranks' reactions.
    gamma, tol0 : max-ent locality ``beta = gamma / h^2`` and support cut-off (pyotm.maxent).
    support : shape of the max-ent supports of the intact points: ``"isotropic"`` (a ball of
        radius proportional to ``h_p``) or ``"deformed"`` (the ellipsoid that the point's
        deformation makes of the reference ball: distances measured through
        ``lambda_max F_p^-1``; docs/maxent.md, "Deformed supports").
    pressure : ``"local"`` (each point's own) or ``"nodal"``: the volumetric part of stress and W
        from nodal volume ratios (the averaged nodal pressure of Bonet & Burton 1998,
        :meth:`Simulation.average_pressure`), which relieves the volumetric locking of isochoric
        plastic flow; needs a material with a ``volumetric(J)`` method.
    cfl : Courant number of the stable time step ``dt = cfl min_p h_p / c_p``.
    skin : Verlet skin of the nodal neighbourhoods, as a fraction of the support radius.
    """

    nodes: Nodes
    material_points: MaterialPoints
    material: object
    tractions: list = field(default_factory=list)
    erosion: object | None = None
    constraints: list = field(default_factory=list)
    gamma: float = 1.8
    tol0: float = 1e-6
    cfl: float = 0.3
    skin: float = 0.15
    support: str = "isotropic"
    pressure: str = "local"

    def __post_init__(self):
        for name, value, valid in (("support", self.support, SUPPORTS),
                                   ("pressure", self.pressure, PRESSURES)):
            if value not in valid:
                raise ValueError(f"Problem: {name} = {value!r} is not valid; it must be one of "
                                 f"{', '.join(map(repr, valid))}")
        if self.pressure == "nodal" and not hasattr(self.material, "volumetric"):
            raise ValueError(f"Problem: pressure = 'nodal' needs a material with a volumetric "
                             f"energy (a volumetric(J) method); {type(self.material).__name__} "
                             f"has none")
        for name, value, ok, valid in (("gamma", self.gamma, self.gamma > 0, "> 0"),
                                       ("tol0", self.tol0, 0 < self.tol0 < 1, "in (0, 1)"),
                                       ("cfl", self.cfl, 0 < self.cfl <= 1, "in (0, 1]"),
                                       ("skin", self.skin, self.skin >= 0, ">= 0")):
            if not (np.isfinite(value) and ok):
                raise ValueError(f"Problem: {name} = {value!r} is not valid; it must be {valid}")


class Simulation:
    """Advances a :class:`Problem` in time with the OTM scheme.

    State, all of it in three objects (what a checkpoint holds, and what a rank of a
    distributed run will own): ``nodes`` (:class:`~pyotm.state.Nodes`), ``material_points``
    (:class:`~pyotm.state.MaterialPoints`) and ``state`` (:class:`~pyotm.state.SolverState`,
    the scalars, also read as ``time`` [s], ``step_count`` and the energy accounts). Derived
    from them and rebuilt by :meth:`restore`: ``shape`` (max-ent functions at the material
    points) and ``neighbourhoods``. ``energies`` holds the energy balance at the
    start of the last step (see :meth:`update_nodes`). ``timings`` accumulates wall time per
    phase [s].
    """

    def __init__(self, problem: Problem, threads: int | None = None, ranks: Ranks | None = None):
        self.problem = problem
        self.nodes = problem.nodes
        self.material = problem.material
        self.threads = threads
        self.ranks = Ranks() if ranks is None else ranks
        self.n_points = len(problem.material_points)  # of the whole body, on every rank
        # a distributed run's (_distribute)
        self.partition = self.global_points = self.point_halo = self.node_halo = None
        self._node_reach = 0.0  # the reach of the last forward of the ghost nodes [m]
        self._nodes_whole = True  # every node current on every rank (whole_nodes)
        self.ghosts_held = [0, 0]  # ghost nodes and points, summed over this process's steps
        if self.ranks.size > 1:
            self._distribute(problem.material_points)
        self.material_points = mp = problem.material_points
        if not mp.internal:
            mp.internal = problem.material.initial_state(len(mp))
        self.neighbourhoods = NodalNeighbourhoods(problem.skin, threads)
        self.state = SolverState()
        self.energies: dict[str, float] = {}
        self.timings: dict[str, float] = defaultdict(float)
        self.light_loads_spread = 0  # loads moved off nodes too light to carry them
        self._dt = 0.0  # the step under way (none between steps)
        self.steps_here = 0  # steps of this process (a resumed run's count starts again)
        self.rebalances = 0  # decompositions made again during the run (rebalance)
        self.rebalanced_points = 0  # the points that changed rank in them
        self._make_point_work_arrays()
        stretch_squared = np.linalg.eigvalsh(mp.F @ np.swapaxes(mp.F, 1, 2))
        mp.stretch_min[...] = np.sqrt(stretch_squared[:, 0])
        mp.stretch_max[...] = np.sqrt(stretch_squared[:, -1])
        self._force_external_previous = np.zeros_like(self.nodes.x)
        self._assembly_work = assembly.assembly_work(len(self.nodes.x))
        self._intact = np.empty(len(self.nodes.x))  # intact points on each node (line 1)
        self._intact_of = None  # the shape functions and failed flags _intact counted with
        self._touched = None  # the shape functions and the nodes their rows touched (line 1)
        self._support_size = None  # no support known yet: the first rows are the Verlet lists'
        self.update_neighbourhoods()
        self.update_shape_functions(recompute=True)
        with using_threads(threads):
            self.material.update(mp.F, mp.F, 0.0, mp.internal, mp.stress, mp.energy_density,
                                 skip=mp.failed)

    def _make_point_work_arrays(self) -> None:
        mp = self.material_points
        self._F_old = np.empty_like(mp.F)
        self._jacobian = np.empty(len(mp))
        self._stress_old = np.empty_like(mp.stress)
        self._work_increment = np.empty(len(mp))

    # ---------------------------------------------------------------- distributed runs
    def _distribute(self, body: MaterialPoints) -> None:
        """Keep the points of ``body`` that this rank owns (:class:`~pyotm.distributed.Partition`,
        balanced by the live points) as the problem's material points, and what eq. (3) reads
        of all of them (:class:`~pyotm.distributed.GlobalPoints`); the nodes are owned by the
        same cuts (:meth:`_adopt`)."""
        partition = Partition(self.ranks, body.x, ~body.discarded)
        self._adopt(partition, GlobalPoints.of(body), owned_points(body, partition.owned))

    def _adopt(self, partition: Partition, body: GlobalPoints, owned: MaterialPoints) -> None:
        """Make ``partition`` the split of the points, ``body`` what eq. (3) reads of all of them
        and ``owned`` this rank's points (the problem's material points); the nodes, whole on
        every rank here, are split by the same cuts (:class:`~pyotm.node_halo.NodeHalo`)."""
        self.partition, self.global_points = partition, body
        erosion = self.problem.erosion
        reach = 0.0 if erosion is None else erosion.epsilon + erosion.neighbours.skin
        self.point_halo = PointHalo(partition, reach)
        self.node_halo = NodeHalo(self.ranks, partition.node_owner(self.nodes.x))
        self.node_halo.reset(self.nodes.x)
        self._nodes_whole = True  # every rank holds every node, until line 1
        self.problem.material_points = owned

    def rebalance(self, imbalance: float) -> bool:
        """Split the body between the ranks again when the live points have drifted: when the
        busiest rank holds more than ``(1 + imbalance)`` times the mean of the ranks' live
        points (points are discarded where the body erodes, so the work moves). Every rank
        must call it; returns whether it did. The positions and live flags of every point are
        gathered for the new bisection, with what eq. (3) reads of them; of the rest, only the
        points that change rank move (:func:`~pyotm.distributed.moved_points`, counted in
        ``rebalanced_points``). Each rank then continues as :meth:`restore` does, from bitwise
        the state a resume of the whole body would give it: the steps that follow are those
        the state gives, whatever the split (to round-off, the order of the nodal sums).
        """
        if not self.distributed:
            return False
        live = self.ranks.concatenate(np.array([np.count_nonzero(~self.discarded)]))
        if not live.max() > (1.0 + imbalance) * live.mean():
            return False
        self.whole_nodes()  # the new split owns them by its own cuts
        state = self.solver_state()
        self._release_rows()  # this rank's: the restore makes those of its new points
        self.rebalanced_points += self._redistribute(self.partition, self.material_points)
        self._continue_from(self.time, self.step_count, state)
        self.rebalances += 1
        return True

    def _redistribute(self, old: Partition, mp: MaterialPoints) -> int:
        """Split the body again by the live points, from this rank's points ``mp`` under the
        partition ``old``: as :meth:`_distribute` of the whole body, bitwise, but with only the
        positions and live flags of every point gathered (with what eq. (3) reads of them) and,
        of the rest, only the points that change rank moved
        (:func:`~pyotm.distributed.moved_points`). Returns the points moved over the ranks."""
        def whole(values):
            return old.gather_to_root(values, everywhere=True)

        x = whole(mp.x)
        new = Partition(self.ranks, x, ~whole(mp.discarded))
        body = GlobalPoints(x=x, mass=whole(mp.mass), energy_density=whole(mp.energy_density),
                            failed=whole(mp.failed))
        owned, sent = moved_points(mp, old, new)
        self._adopt(new, body, owned)
        return sum(self.ranks.allgather(sent))

    @property
    def distributed(self) -> bool:
        """Whether the material points are split between several ranks."""
        return self.partition is not None

    def global_ids(self, local: np.ndarray) -> np.ndarray:
        """The indices in the whole body of this rank's material points ``local``."""
        return self.partition.owned[local] if self.distributed else np.asarray(local)

    def _failed_everywhere(self) -> np.ndarray:
        """(M,) bool: the failed points of the whole body (the tractions' facets read them)."""
        return self.global_points.failed if self.distributed else self.material_points.failed

    def _sum_nodal(self, mass: np.ndarray, force: np.ndarray) -> None:
        """The nodal mass and force lumped by every rank's points, in place at the nodes this
        rank owns (the reverse exchange of the ghost nodes: each rank's partials at the nodes
        its points touch, added by the owners in rank order)."""
        if not self.distributed:
            return
        touched = (mass != 0.0) | np.any(force != 0.0, axis=1)
        self._touched = (self.shape, touched)  # the nodes of this rank's rows (_live_at_touched)
        self.node_halo.sum_to_owners(touched, mass, force)

    def _live_at_touched(self, live: np.ndarray) -> None:
        """The discard test's live nodes (np.intc 0/1, in place) of every rank's points, at the
        nodes this rank's rows hold (the only ones its test reads): an or, exact."""
        shape = self.shape
        touched = self._touched
        if touched is None or touched[0] is not shape:  # the rows are not line 1's
            touched = np.zeros(len(self.nodes), dtype=bool)
            touched[shape.indices[shape.values != 0.0]] = True
        else:
            touched = touched[1]
        count = live.astype(np.float64)
        self.node_halo.sum_at_touched(touched, count)
        live[...] = count > 0.0

    def owns_nodes(self, ids: np.ndarray) -> np.ndarray:
        """(len(ids),) bool: which of the nodes ``ids`` this rank owns (moves and books; all of
        them in one process)."""
        if not self.distributed:
            return np.ones(len(ids), dtype=bool)
        return self.node_halo.owned_mask[ids]

    def whole_nodes(self) -> None:
        """Make every node's state current on every rank (each rank holds its own and its
        ghosts' between steps): before a frame, a checkpoint, a re-balance, or an observer that
        reads every node. Every rank calls it; nothing changes in one process, nor in a second
        call before the next step. It changes no result: a node a rank held stale lies beyond
        the reach of its points."""
        if not self.distributed or self._nodes_whole:
            return
        nodes, halo = self.nodes, self.node_halo
        for values in (nodes.x, nodes.v, nodes.mass, nodes.force_external,
                       nodes.displacement_previous):
            halo.gather_owned(values)
        halo.reset(nodes.x)
        self._nodes_whole = True

    def _forward_nodes(self, x_points: np.ndarray, covered: float, motion: float = 0.0) -> None:
        """The forward exchange of the ghost nodes: the positions and velocities of the nodes
        that may lie within ``covered + motion`` of the box of this rank's live points
        ``x_points``, from their owners (:meth:`~pyotm.node_halo.NodeHalo.forward`); the
        points may still move by ``motion``, so ``covered`` is the reach left to line 9."""
        nodes = self.nodes
        self.node_halo.forward(x_points, ~self.discarded, nodes.x, nodes.v,
                               reach=covered + motion)
        self._node_reach = covered

    def _verlet_reach(self, support_radius: np.ndarray | None = None) -> float:
        """The largest Verlet radius of the nodal lists of this rank's live points [m] (of the
        ``support_radius`` given, or the current one)."""
        live = ~self.discarded
        if not live.any():
            return 0.0
        radius = self.support_radius() if support_radius is None else support_radius
        return (1.0 + self.problem.skin) * float(np.max(radius[live]))

    def _largest(self, *values: float) -> tuple[float, ...]:
        """The largest of each of ``values`` over the ranks (exact)."""
        every = self.ranks.concatenate(np.array(values, dtype=np.float64))
        return tuple(float(v) for v in every.reshape(-1, len(values)).max(axis=0))

    def _loaded_facet_vertices(self) -> bool:
        """Make current, on the owner of every vertex of a loaded facet, the other vertices of
        that facet (the force at a vertex reads them); False where a traction does not say which
        facets it loads (``loaded_facets``): then every node is made current."""
        halo, failed = self.node_halo, self._failed_everywhere()
        facets = []
        for traction in self.problem.tractions:
            if not hasattr(traction, "loaded_facets"):
                return False
            facets.append(np.asarray(traction.loaded_facets(failed)).reshape(-1, 3))
        if not facets:
            return True
        facets = np.concatenate(facets)
        owner, me = halo.owner[facets], self.ranks.rank
        extra = {}
        for i in range(3):
            for j in range(3):
                pair = (owner[:, i] == me) & (owner[:, j] != me) if i != j else None
                if pair is None or not pair.any():
                    continue
                for r in np.unique(owner[pair, j]):
                    ids = facets[pair & (owner[:, j] == r), i]
                    extra[int(r)] = np.union1d(extra.get(int(r), ids), ids)
        nodes = self.nodes
        halo.forward(None, None, nodes.x, extra=extra)
        return True

    # ---------------------------------------------------------------- the state's scalars
    # (SolverState; the per-node and per-point state lives in Nodes and MaterialPoints)
    time = property(lambda self: self.state.time,
                    lambda self, value: setattr(self.state, "time", value), doc="time [s]")
    step_count = property(lambda self: self.state.step,
                          lambda self, value: setattr(self.state, "step", value))
    external_work = property(lambda self: self.state.external_work,
                             lambda self, value: setattr(self.state, "external_work", value),
                             doc="work of the tractions and prescribed velocities up to the "
                                 "start of the last step [J]")
    internal_work = property(lambda self: self.state.internal_work,
                             lambda self, value: setattr(self.state, "internal_work", value),
                             doc="work done on all material points, sum V0 int P : dF [J]")
    eroded_energy = property(lambda self: self.state.eroded_energy,
                             lambda self, value: setattr(self.state, "eroded_energy", value),
                             doc="sum of V0 W of the points when they failed [J]")
    discarded_kinetic_energy = property(
        lambda self: self.state.discarded_kinetic_energy,
        lambda self, value: setattr(self.state, "discarded_kinetic_energy", value),
        doc="nodal kinetic energy the discarded points took off the nodes [J]")

    @property
    def discarded(self) -> np.ndarray:
        """(M,) bool: failed points connected to no live node (``MaterialPoints.discarded``)."""
        return self.material_points.discarded

    @discarded.setter
    def discarded(self, value) -> None:
        self.material_points.discarded[...] = value

    # ---------------------------------------------------------------- Algorithm 1
    def step(self, dt: float | None = None) -> float:
        """Advance one time step ``dt`` [s] (default: the stable step); returns the ``dt`` used."""
        if self.shape is None:  # released after an analysis (release_work_arrays)
            self._remake_work_arrays()
        dt = self.stable_time_step() if dt is None else float(dt)
        self._dt = dt  # the step that the warm start of the shape functions extrapolates over
        with using_threads(self.threads), limited_blas():
            self.compute_nodal_mass_and_forces()      # line 1
            self.update_nodes(dt)                     # lines 2-3
            self.update_material_points()             # lines 4-5
            self.constitutive_update(dt)              # line 6
            self.erode()                              # lines 7-8
            self.update_neighbourhoods()              # line 9
            self.update_shape_functions()             # lines 10-11
        self._dt = 0.0
        self.state.time += dt
        self.state.step += 1
        self.steps_here += 1
        self.state.dt_previous = dt
        return dt

    # ---------------------------------------------------------------- phases
    def compute_nodal_mass_and_forces(self) -> None:
        """Line 1: lumped mass, internal forces, external tractions (off the nodes too light to
        carry them, :meth:`_spread_light_loads`), accelerations."""
        with self._timed("forces"):
            mp, nodes = self.material_points, self.nodes
            self._nodes_whole = False  # the sums go to the owners, and the owners move them
            mass_weight = np.where(self.discarded, 0.0, mp.mass)
            force_weight = np.where(mp.failed, 0.0, mp.volume)
            self.force = np.empty_like(nodes.x)
            assembly.nodal_mass_and_force(self.shape, mass_weight, force_weight, mp.stress,
                                          nodes.mass, self.force, self._assembly_work,
                                          self._intact)
            # for the discard test (fail) of this step (a distributed run's: this rank's points);
            # let go with the functions (_release_shape)
            self._intact_of = (self.shape, mp.failed.copy())
            self._sum_nodal(nodes.mass, self.force)
            external = nodes.force_external
            self._force_external_previous[...] = external
            external.fill(0.0)
            if self.distributed and self.problem.tractions and not self._loaded_facet_vertices():
                self.whole_nodes()
            for traction in self.problem.tractions:
                traction.add_nodal_forces(self.time, nodes.x, external, self._failed_everywhere())
            if self.distributed:  # the owners' loads only
                external[~self.node_halo.owned_mask] = 0.0
            has_mass = nodes.mass > 0
            external[~has_mass] = 0.0  # a node without mass carries no load
            self._spread_light_loads(mass_weight)
            self.force += external
            self.acceleration = np.zeros_like(nodes.x)
            self.acceleration[has_mass] = self.force[has_mass] / nodes.mass[has_mass, None]

    def _spread_light_loads(self, mass_weight: np.ndarray) -> None:
        """Move the external load of a node too light to carry it onto the material that lumps
        its mass there.

        A traction is applied at the vertices of its facets, whose lumped mass comes through
        the max-ent shape functions of the points around them; where those points are far (a
        face of an eroded pocket), a vertex may carry almost no mass while its share of the
        pressure stays finite, and it then flies off into the intact material (docs/algorithm.md
        records the case). A loaded node is too light when its mass is below
        ``LIGHT_NODE_FRACTION`` of the median mass of the loaded nodes. ``mass_weight (M,)`` is
        the mass each point lumps (zero for discarded points). The node's
        load then goes to the points p that lump its mass, in proportion to their share
        ``N_a(x_p) m_p / m_a``, and from each through its shape functions to its nodes:
        ``f_b += sum_p (N_a(x_p) m_p / m_a) N_b(x_p) f_a``, which keeps the total force (the
        shape functions sum to one). Where no node is too light nothing changes."""
        f, mass = self.nodes.force_external, self.nodes.mass
        loaded = np.flatnonzero(np.any(f != 0.0, axis=1))  # a distributed run's: its own
        # the median lies between the least and the largest mass: where the least is not below
        # the fraction of the largest, no node is light (and no rank needs the others' masses)
        least, largest = self._largest(-float(np.min(mass[loaded], initial=np.inf)),
                                       float(np.max(mass[loaded], initial=-np.inf)))
        if not -least < LIGHT_NODE_FRACTION * largest:
            return
        loaded_mass = self.ranks.concatenate(mass[loaded])  # not empty: the test above
        light = loaded[mass[loaded] < LIGHT_NODE_FRACTION * np.median(loaded_mass)]
        moved = f[light].copy()
        f[light] = 0.0
        if self.distributed:  # every rank's light nodes and loads, in the order of their ids
            parts = self.ranks.allgather((light, moved))
            light = np.concatenate([part[0] for part in parts])
            order = np.argsort(light, kind="stable")
            light, moved = light[order], np.concatenate([part[1] for part in parts])[order]
        if not len(light):
            return
        shape = self.shape
        # the CSR entries on the light nodes, and their points (one pass over the rows)
        on_light = np.flatnonzero(np.isin(shape.indices, light))
        on_rows = np.searchsorted(shape.indptr, on_light, side="right") - 1
        on_nodes = shape.indices[on_light]
        shares = []
        for a in light:
            on_a = on_nodes == a
            entries, rows = on_light[on_a], on_rows[on_a]
            share = shape.values[entries] * mass_weight[rows]
            keep = share > 0
            shares.append((share[keep], rows[keep]))
        totals = np.array([share.sum() for share, _ in shares])
        self.ranks.sum_to_all(totals)  # the points of every rank that lump mass on the node
        # a distributed run adds its ranks' shares, spread, to the loads; one rank adds each
        spread = f if not self.distributed else np.zeros_like(f)
        for (share, rows), total, load in zip(shares, totals, moved):
            for p, w in zip(rows, share / total):
                support = slice(shape.indptr[p], shape.indptr[p + 1])
                nodes, values = shape.indices[support], shape.values[support]
                kept = values != 0.0  # compact rows repeat their last node on their zero slots
                spread[nodes[kept]] += (w * values[kept])[:, None] * load
        if self.distributed:
            self.ranks.sum_to_all(spread)
            f += spread
        self.light_loads_spread += len(light)

    def update_nodes(self, dt: float) -> None:
        """Lines 2-3: ``x_k+1 = x_k + dt_k (v_k + (dt_k + dt_k-1)/2 a_k)``, ``v_k+1 = (x_k+1 - x_k)/dt_k``.

        The paper prints ``dt_k / 2`` for the acceleration term; that is the first step
        (``dt_-1 = 0``) of the variational scheme, whose discrete Euler-Lagrange equations give
        ``(dt_k + dt_k-1) / 2`` thereafter (central differences; see docs/algorithm.md and
        tests/test_solver_elastic.py::test_wave_speed). ``v_k`` is thus the velocity of the
        interval ``(t_k-1, t_k)``; the velocity at ``t_k`` is ``v_k + dt_k-1 / 2 a_k``, and it
        gives the kinetic energy of the balance recorded in ``energies`` for time ``t_k``.
        The prescribed velocities, then the problem's ``constraints`` (a rigid wall), set
        ``v_k+1`` before the nodes move.
        A node on which no point lumps any mass (every point around it discarded) feels no
        force and keeps its velocity, so that a point that lumps mass on it again later moves on
        with its surroundings instead of being stopped by a node left at rest.
        """
        with self._timed("kinematics"):
            nodes = self.nodes
            self._record_energies()
            v = nodes.v + 0.5 * (dt + self.state.dt_previous) * self.acceleration
            held = nodes.fixed
            if held.any():
                # the work of the impulse m (v_prescribed - v) that holds a prescribed velocity,
                # at the mean of the velocities before and after it; booked with the tractions'
                # (recorded at the next step, as theirs). Zero for a component held at rest,
                # the holding force times the motion for a steady one, 1/2 m v^2 for a jump.
                # (A distributed run's ranks each book their own nodes'.)
                booked = held if not self.distributed else \
                    held & self.node_halo.owned_mask[:, None]
                mass = np.broadcast_to(nodes.mass[:, None], v.shape)[booked]
                prescribed = nodes.prescribed_velocity[booked]
                (work,) = self.ranks.sums(0.5 * float(np.sum(
                    mass * (prescribed - v[booked]) * (prescribed + nodes.v[booked]))))
                self.external_work += work
            v[held] = nodes.prescribed_velocity[held]
            owned = None if not self.distributed else self.node_halo.owned_mask
            for constraint in self.problem.constraints:
                if owned is None:
                    constraint.constrain(nodes.x, v, nodes.mass, dt)
                else:  # each rank books the reactions of its own nodes, then they are added
                    constraint.constrain(nodes.x, v, nodes.mass, dt, owned=owned)
                    if hasattr(constraint, "sum_over_ranks"):
                        constraint.sum_over_ranks(self.ranks)
            if owned is not None:  # only the owners move their nodes; the ghosts come from them
                v[~owned] = nodes.v[~owned]
            displacement = dt * v
            if owned is not None:
                displacement[~owned] = 0.0
            nodes.x += displacement
            nodes.v = v
            nodes.displacement_previous[...] = displacement
            if owned is not None:
                step = np.sqrt(np.max(np.sum(displacement**2, axis=1), initial=0.0))
                verlet, motion = self._largest(self._verlet_reach(), step)
                self._forward_nodes(self.material_points.x,
                                    (1.0 + SUPPORT_GROWTH_MARGIN) * verlet, motion)
                self.ghosts_held[0] += len(self.node_halo.ghosts)

    def _record_energies(self) -> None:
        """Energy balance at ``t_k``: trapezoidal work of the tractions over the last interval
        (and the work of the prescribed velocities, booked by :meth:`update_nodes`)."""
        nodes, at = self.nodes, self._own_nodes()
        traction_work = 0.5 * float(np.sum((nodes.force_external[at]
                                            + self._force_external_previous[at])
                                           * nodes.displacement_previous[at]))
        v_now = nodes.v[at] + 0.5 * self.state.dt_previous * self.acceleration[at]
        kinetic = 0.5 * float(np.sum(nodes.mass[at] * np.sum(v_now**2, axis=1)))
        # the accounts are each rank's share: its points' and its own nodes'
        internal, internal_work, discarded_kinetic, kinetic, traction_work = self.ranks.sums(
            self.internal_energy(), self.internal_work, self.discarded_kinetic_energy,
            kinetic, traction_work)
        self.external_work += traction_work
        self.energies = {
            "time": self.time,
            "kinetic": kinetic,
            "internal": internal,
            "internal_work": internal_work,
            "discarded_kinetic": discarded_kinetic,
            "external_work": self.external_work,
        }

    def update_material_points(self) -> None:
        """Lines 4-5: material-point positions, ``F <- dF F`` and ``V <- det(dF) V``."""
        with self._timed("kinematics"):
            mp = self.material_points
            self._F_old[...] = mp.F
            # the discarded points (rows of zeros) keep their last state
            assembly.material_point_kinematics(self.shape, self.nodes.x, mp.x, self._F_old, mp.F,
                                               mp.volume, self._jacobian, mp.stretch_min,
                                               mp.stretch_max, frozen=self.discarded)
            bad = ~(self._jacobian > 0) & ~mp.failed
            if np.any(bad):
                p = int(np.flatnonzero(bad)[0])
                body_id = int(self.global_ids(p))
                raise SimulationError(f"material point {body_id} inverted: det(dF) = "
                                      f"{self._jacobian[p]:.3e}", step=self.step_count,
                                      time=self.time, point=body_id)

    def constitutive_update(self, dt: float) -> None:
        """Line 6: stress, internal state and energy density at the new deformation of the intact
        points (failed points keep zero stress and W, see :meth:`fail`); the work done on the
        material, ``internal_work``, by the trapezoidal rule on ``P : dF``."""
        with self._timed("constitutive"):
            mp = self.material_points
            self._stress_old[...] = mp.stress
            self.material.update(self._F_old, mp.F, dt, mp.internal, mp.stress, mp.energy_density,
                                 skip=mp.failed)
            if self.problem.pressure == "nodal":
                self.average_pressure()
            assembly.stress_work_increment(self._F_old, mp.F, self._stress_old, mp.stress,
                                           self._work_increment)
            self.internal_work += float(np.dot(mp.volume0, self._work_increment))
            bad = ~np.isfinite(mp.energy_density)
            if np.any(bad):
                p = int(self.global_ids(np.flatnonzero(bad)[0]))
                raise SimulationError(f"constitutive update of material point {p} gave NaN",
                                      step=self.step_count, time=self.time, point=p)

    def average_pressure(self) -> None:
        """Replace the volumetric part of each intact point's stress and W by the nodal average
        (Bonet & Burton 1998, the averaged nodal pressure; docs/algorithm.md).

        Nodal volume ratios ``J_a = v_a / V_a`` with ``v_a = sum_p N_a(x_p) v_p`` and
        ``V_a = sum_p N_a(x_p) V_p,0`` (intact points); a point then takes
        ``p_p = sum_a N_a(x_p) psi'(J_a)`` for its pressure and ``sum_a N_a(x_p) psi(J_a)`` for
        the volumetric part of W (``psi``: the material's ``volumetric``). The stored volumetric
        energy is then ``sum_a V_a psi(J_a)``, and its variation at fixed ``N_a(x_p)`` is
        ``sum_p v_p p_p div(du)``: the nodal forces of the averaged stress are those of that
        energy. One volume constraint per node instead of one per point: isochoric plastic flow
        no longer locks where the points outnumber the nodes (3.7 to 1 in the Taylor bar).
        """
        mp, nodes, shape = self.material_points, self.nodes, self.shape
        live = ~mp.failed
        J = np.linalg.det(mp.F)
        psi_point, p_point = self.material.volumetric(np.where(live, J, 1.0))
        lumped = np.empty((2, len(nodes.x)))
        unused = np.empty_like(nodes.x)
        zero = np.zeros(len(mp))
        for row, weight in zip(lumped, (mp.volume0 * J, mp.volume0)):
            assembly.nodal_mass_and_force(shape, np.where(live, weight, 0.0), zero, mp.stress,
                                          row, unused, self._assembly_work)
        if self.distributed:  # a node's volumes come from the points of every rank
            self.node_halo.sum_at_touched((lumped[0] != 0.0) | (lumped[1] != 0.0), *lumped)
        ratio = np.divide(lumped[0], lumped[1], out=np.ones(len(nodes.x)), where=lumped[1] > 0)
        psi_node, p_node = self.material.volumetric(ratio)
        nodal = np.zeros_like(nodes.x)
        nodal[:, 0], nodal[:, 1] = p_node, psi_node
        averaged = assembly.interpolate_to_points(shape, nodal)
        mp.stress[live] += (averaged[live, 0] - p_point[live])[:, None, None] * np.eye(3)
        mp.energy_density[live] += averaged[live, 1] - psi_point[live]

    def erode(self) -> None:
        """Lines 7-8: energy-release rates, eq. (3); the points with ``G_p >= G_c``, eq. (5),
        fail (:meth:`fail`)."""
        if self.problem.erosion is None:
            return
        with self._timed("erosion"):
            if not self.distributed:
                self.fail(self.problem.erosion.update(self.material_points, threads=self.threads))
                return
            # eq. (3) at this rank's points reads the positions and W of its ghosts; the
            # points whose values are not current here count as failed for it
            body, partition, mp = self.global_points, self.partition, self.material_points
            current = self.point_halo.exchange(mp.x, mp.energy_density, ~mp.failed, body)
            self.ghosts_held[1] += len(self.point_halo.ghosts)
            seen = GlobalPoints(x=body.x, mass=body.mass, energy_density=body.energy_density,
                                failed=body.failed | ~current)
            newly = self.problem.erosion.update(seen, threads=self.threads,
                                                owned=partition.owned_mask)
            body.failed[self.ranks.concatenate(newly)] = True
            self.fail(partition.local_of(newly))

    def fail(self, newly: np.ndarray) -> None:
        """Every consequence of the failure of the points ``newly`` (indices), in one place:
        they are marked failed, their stress and W become zero (they bear no load and the
        constitutive update skips them from now on), the energy they held, ``V0 W``, is booked
        in ``eroded_energy``, and the failed points left connected to no live node are
        discarded (their mass leaves the nodes). The discard test runs on every call, new
        failures or not: the supports move every step, so an earlier failed point can lose its
        last live node without any point failing now."""
        mp = self.material_points
        newly = np.asarray(newly, dtype=np.intp)
        newly = newly[~mp.failed[newly]] if len(newly) else newly
        mp.failed[newly] = True
        self.eroded_energy += float(np.sum(mp.volume0[newly] * mp.energy_density[newly]))
        mp.stress[newly] = 0.0
        mp.energy_density[newly] = 0.0
        shape = self.shape
        self._discard(unconnected_failed(shape.indptr, shape.indices, mp.failed, self.discarded,
                                         shape.values, len(self.nodes),
                                         self._live_at_touched if self.distributed else None,
                                         live=self._counted_live_nodes(shape)))

    def _counted_live_nodes(self, shape) -> np.ndarray | None:
        """The live nodes of the discard test (np.intc, 1 where an intact point's shape function
        is not zero) from the count of intact points that line 1 made with the same functions,
        less the points failed since; in a distributed run those of this rank's points, which
        the test then combines over the ranks. None where that count does not hold (another
        set of functions): the test then finds them in a pass of its own. Bitwise the same set
        either way."""
        counted = self._intact_of
        if counted is None or counted[0] is not shape or not len(self._intact):
            return None
        since = np.flatnonzero(self.material_points.failed & ~counted[1]).astype(np.intc)
        if len(since):
            _kernels.remove_from_count(shape.indptr, shape.indices, shape.values, since,
                                       self._intact)
            counted[1][since] = True
        return (self._intact > 0.0).astype(np.intc)

    def update_neighbourhoods(self) -> None:
        """Line 9: Verlet lists of the nodes around each material point (rebuilt when needed).

        The nodal spacing of an intact point follows its largest principal stretch,
        ``h_p = h_p,0 lambda_max(F_p)``, so that a stretched body keeps enough nodes in each
        max-ent support; the CFL length follows the smallest, ``l_p = l_p,0 lambda_min(F_p)``.
        A failed point keeps the spacing it had when it failed: it carries no stress, and a
        support that grew with its unbounded stretch would bridge the fragments it lies between
        (in the cap at ``fine``, by 12.8 us, failed points had spacings up to 24.5 mm, 23 x the
        median intact one, and the neighbour phase took 38 % of a step). Its nodes move out of
        its support instead, until it has no max-ent approximation and is discarded
        (``update_shape_functions``).
        """
        with self._timed("neighbours"):
            mp = self.material_points
            np.multiply(mp.spacing0, mp.stretch_max, out=mp.spacing, where=~mp.failed)
            self._critical_length = mp.length0 * mp.stretch_min
            radius = self.support_radius()
            if self.distributed and self._dt > 0.0:  # in a step: the ghosts are the forward's
                (verlet,) = self._largest(self._verlet_reach(radius))
                if verlet > self._node_reach:  # the supports grew past the forward's margin
                    self._forward_nodes(mp.x, verlet)
            self._release_shape()
            self.neighbourhoods.update(self.nodes.x, mp.x, radius,
                                       skip=self.discarded)

    def _release_shape(self) -> None:
        """Keep of the current shape functions what the next update reads, and let them go, so
        that a rebuild of the lists they view does not hold the old lists beside the new ones:
        the multipliers (the warm start's history) and the kinetic energy that each failed,
        connected point lumps with them (what it takes off the nodes if the update loses it:
        its new row is then zeros). The nodes do not move between here and the update."""
        mp, shape = self.material_points, getattr(self, "shape", None)
        at_risk = np.flatnonzero(mp.failed & ~self.discarded).astype(np.intc)
        self._lumped = at_risk, self._lumped_speed_squared(shape, at_risk)
        self._lam_last = None if shape is None else shape.lam
        self.shape = self._intact_of = self._touched = None  # line 1's held them too

    def update_shape_functions(self, recompute: bool = False) -> None:
        """Lines 10-11: max-ent shape functions and gradients at the new positions.

        Newton starts at each point from the extrapolation of its last multipliers
        (:meth:`_warm_start`), and where it fails from there, from the last multipliers
        themselves. ``recompute``: the current shape functions again, from the stored warm start
        ``MaterialPoints.lam0`` (construction and :meth:`restore`), bitwise those of the run.
        A failed point whose nodes have scattered so that it lies outside their hull (no max-ent
        approximation exists there) is discarded: it leaves the nodal mass and keeps its last
        state. The same at an intact point stops the run.
        """
        with self._timed("shape functions"):
            nb, mp, pb = self.neighbourhoods, self.material_points, self.problem
            if getattr(self, "shape", None) is not None:  # called without the lists' update
                self._release_shape()
            retry = None if recompute else self._warm_start()
            capacity = self._row_capacity()
            slots = len(nb.indices) if capacity is None else int(capacity.sum())
            try:
                shape = maxent.shape_functions(self.nodes.x, mp.x, mp.spacing, gamma=pb.gamma,
                                               tol0=pb.tol0, neighbours=(nb.indptr, nb.indices),
                                               lam0=mp.lam0, lam_retry=retry, strict=False,
                                               skip=self.discarded,
                                               out=self._shape_buffers(slots, capacity is not None),
                                               metric=self._support_metric(),
                                               capacity=capacity)
            except ValueError as error:
                raise SimulationError(f"max-ent shape functions failed: {error}",
                                      step=self.step_count, time=self.time) from error
            lost = shape.status != 0
            bad = lost & ~mp.failed
            if np.any(bad):
                p = int(np.flatnonzero(bad)[0])
                reason = maxent.STATUS_TEXT[int(shape.status[p])].format(it=maxent.MAX_ITERATIONS)
                raise SimulationError(f"no max-ent approximation at intact material point {p} "
                                      f"(x = {mp.x[p].tolist()} m): {reason}",
                                      step=self.step_count, time=self.time, point=p)
            if np.any(lost & ~self.discarded):
                self._discard(self.discarded | lost, self._lumped)
            self.shape = shape
            self._support_size = shape.support_size

    def _row_capacity(self) -> np.ndarray | None:
        """Slots of each point's row of shape functions: its last support and
        ``CAPACITY_SLACK`` more, none for a discarded point (it is skipped); None (the rows of
        the Verlet lists) where no support is known yet (construction, restore)."""
        if self._support_size is None:
            return None
        return np.where(self.discarded, 0, self._support_size + CAPACITY_SLACK).astype(np.intc)

    def _warm_start(self) -> np.ndarray | None:
        """Set ``MaterialPoints.lam0`` to the warm start of the next max-ent update and push the
        current multipliers onto ``lam_past``; returns the current multipliers (Newton's second
        start) where the warm start is an extrapolation, else None.

        The warm start is the polynomial of degree ``min(WARM_START_DEGREE, number known)``
        in time through ``lambda_k`` (at ``time``) and ``lam_past`` (at
        ``SolverState.lam_past_times``), evaluated at the end of the step (it only starts
        Newton, which converges to the same tolerance from any start); the discarded points,
        which the update skips, keep their last multipliers. An update called between steps
        (no time has passed) starts from the last multipliers and adds nothing to the history."""
        mp, state = self.material_points, self.state
        last = self._lam_last
        if not self._dt > 0.0:  # an update between steps, at the time of the last: no history
            np.copyto(mp.lam0, last)
            return None
        degree = min(WARM_START_DEGREE, len(state.lam_past_times))
        times = (state.time, *state.lam_past_times[:degree])
        weights = extrapolation_weights(times, state.time + self._dt)
        # the discarded points, which the update skips, keep their lambda; the history moves on
        _kernels.maxent_extrapolate(np.ascontiguousarray(last).T, weights,
                                    self.discarded.astype(np.intc), mp.lam_past.T, mp.lam0.T)
        state.lam_past_times = (state.time, *state.lam_past_times)[:mp.lam_past.shape[1]]
        return last if degree else None

    def _support_metric(self) -> np.ndarray | None:
        """``T_p = lambda_max F_p^-1`` of the intact points (identity at failed ones) where the
        supports are ``"deformed"``, else None.

        ``|T_p (x - x_a)| / h_p`` with ``h_p = h_p,0 lambda_max`` is ``|F_p^-1 (x - x_a)| / h_p,0``:
        the reference distance of an affinely deformed neighbourhood, so a point's support holds
        the nodes it held in the reference configuration whatever the stretch. The singular
        values of ``T_p`` are ``lambda_max / lambda_i >= 1``: the ellipsoid lies inside the ball
        of radius ``h_p sqrt(-ln tol0 / gamma)`` that the neighbour lists search. A failed point
        keeps a ball (its spacing is frozen and its F grows without bound).
        """
        if self.problem.support == "isotropic":
            return None
        mp = self.material_points
        metric = getattr(self, "_metric", None)
        if metric is None or len(metric) != len(mp):
            metric = self._metric = np.empty((len(mp), 3, 3))
        metric[...] = np.eye(3)
        intact = ~mp.failed
        metric[intact] = np.linalg.inv(mp.F[intact]) * mp.stretch_max[intact, None, None]
        return metric

    def _shape_buffers(self, nnz: int, compact: bool) -> tuple[np.ndarray | None, ...]:
        """The ``out`` buffers of the next shape functions (``maxent.shape_functions``): the
        slots' ``values (nnz,)`` and, for compact rows, ``indices (nnz,)``, views of one pair
        kept between steps (for compact rows the whole pair, whose first entries the rows
        take), and the points' gradient coefficients and the positions they hold, kept while
        the numbers of points and nodes stay. All are overwritten in place (nothing reads the
        previous functions once the update starts: :meth:`_release_shape` took what the update
        needs of them). When the rows come within half the headroom of the slots, or need much
        less (the first compact rows after the Verlet rows of a restore), the old pair is
        released before one ``BUFFER_HEADROOM`` larger than needed is made, so that two never
        coexist. So ``self.shape`` stays valid until the next update, not beyond: a caller that
        keeps shape functions across steps copies them.
        """
        buffers = getattr(self, "_buffers", None)
        if (buffers is None or len(buffers[0]) < nnz * (1 + 0.5 * BUFFER_HEADROOM)
                or len(buffers[0]) > (1 + 2 * BUFFER_HEADROOM) * nnz + 1
                or (compact and buffers[1] is None)):
            self._buffers = buffers = None  # the old pair goes before the new one is made
            capacity = int(nnz * (1 + BUFFER_HEADROOM)) + 1
            self._buffers = buffers = (np.empty(capacity),
                                       np.empty(capacity, dtype=np.intc) if compact else None)
        m, n = len(self.material_points), len(self.nodes)
        points = getattr(self, "_point_buffers", None)
        if points is None or len(points[0]) != m or len(points[3]) != n:
            self._point_buffers = points = (np.empty((m, 3, 3)), np.empty((m, 3)),
                                            np.empty((m, 3)), np.empty((n, 3)))
        if compact:  # the whole pair: rows lengthened within the call still fit in its headroom
            return (*buffers, *points)
        return (buffers[0][:nnz], None, *points)

    # ---------------------------------------------------------------- derived quantities
    def _lumped_speed_squared(self, shape, rows: np.ndarray) -> np.ndarray:
        """``sum_a N_a(x_p) |v_a|^2`` at the points ``rows`` (np.intc) with the functions of
        ``shape`` (zero where there are none), ``fortran/csr.f90`` (one OpenMP loop)."""
        lumped = np.zeros(len(rows))
        if shape is not None and len(rows) and not 0 <= rows.min() <= rows.max() < len(shape.indptr) - 1:
            # the kernel would read past the rows (the functions of other points)
            raise RuntimeError(f"lumped speed at rows up to {rows.max()} of shape functions "
                               f"with {len(shape.indptr) - 1} rows")
        if shape is not None and len(rows) and len(shape.indices):
            speed2 = np.sum(self.nodes.v**2, axis=1)
            _kernels.lumped_speed_squared(shape.indptr, shape.indices, shape.values, speed2,
                                          rows, lumped)
        return lumped

    def _discard(self, discarded: np.ndarray, lumped=None) -> None:
        """Make ``discarded`` the discarded set; book the kinetic energy the new ones take off the
        nodes, ``1/2 m_p sum_a N_a |v_a|^2`` with the ``N_a`` that lumped their mass: the
        current ones, or ``lumped = (rows, values)`` taken before an update (rows sorted, the
        new points among them)."""
        newly = np.flatnonzero(discarded & ~self.discarded).astype(np.intc)
        if len(newly):
            if lumped is None:
                speed2 = self._lumped_speed_squared(self.shape, newly)
            else:
                rows, values = lumped
                speed2 = values[np.searchsorted(rows, newly)]
            # math.fsum: correctly rounded whatever the order, unlike a BLAS dot, whose SIMD
            # summation depends on the arrays' alignment (1 ulp apart between two processes)
            self.discarded_kinetic_energy += 0.5 * math.fsum(self.material_points.mass[newly]
                                                             * speed2)
        self.discarded = discarded

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR ``(indptr, indices)`` of the nodes with a non-zero shape function at each point:
        the max-ent supports, without the extra candidates of the Verlet lists."""
        shape = self.shape
        indptr = np.empty(len(shape.indptr), dtype=np.intc)
        indices = np.empty(len(shape.indices), dtype=np.intc)
        if len(shape.indices):
            _kernels.nonzero_entries(shape.indptr, shape.indices, shape.values, indptr, indices)
        else:
            indptr.fill(0)
        return indptr, indices[:indptr[-1]]

    def support_radius(self) -> np.ndarray:
        """Max-ent support radius ``h sqrt(-ln tol0 / gamma)`` of each material point [m]."""
        return self.material_points.spacing * np.sqrt(-np.log(self.problem.tol0) / self.problem.gamma)

    def stable_time_step(self) -> float:
        """CFL time step ``cfl * min_p l_p / c_p`` [s] over the intact material points, with
        ``l_p`` the shortest node distance around the point (``length0``, stretched)."""
        mp = self.material_points
        c = np.broadcast_to(self.material.wave_speed(mp.internal), (len(mp),))
        intact = ~mp.failed
        # the time of each point's wave across its length, and their least over the intact
        time_across = np.divide(self._critical_length, c, where=intact,
                                out=np.full(len(mp), math.inf))
        dt = float(self.problem.cfl * np.min(time_across)) if np.any(intact) else math.inf
        dt = self.ranks.min(dt)  # over every rank's points
        if not math.isfinite(dt):
            raise SimulationError("every material point has failed", step=self.step_count,
                                  time=self.time)
        return dt

    def internal_energy(self) -> float:
        """``sum_p V0_p W_p`` [J] over the intact points (W per unit reference volume)."""
        mp = self.material_points
        return float(np.sum(mp.volume0 * mp.energy_density))

    def _own_nodes(self):
        """The rows of the nodes this rank books (a slice of all in one process)."""
        return slice(None) if not self.distributed else self.node_halo.owned

    def linear_momentum(self) -> np.ndarray:
        """``sum_a m_a v_a`` [kg m/s] over every rank's nodes. Every rank calls it."""
        at = self._own_nodes()
        return np.array(self.ranks.sums(*np.sum(self.nodes.mass[at, None] * self.nodes.v[at],
                                                axis=0)))

    def angular_momentum(self) -> np.ndarray:
        """``sum_a x_a x m_a v_a`` [kg m^2/s] over every rank's nodes. Every rank calls it."""
        at = self._own_nodes()
        nodes = self.nodes
        return np.array(self.ranks.sums(*np.sum(np.cross(nodes.x[at], nodes.mass[at, None]
                                                         * nodes.v[at]), axis=0)))

    # ---------------------------------------------------------------- checkpoint and restart
    def solver_state(self) -> dict:
        """The scalars of :class:`~pyotm.state.SolverState` beyond the time and step: with
        ``nodes`` and ``material_points`` (whose dataclass fields hold every per-node and
        per-point array the next step reads, the max-ent warm start ``lam0`` included, so that
        :meth:`restore` recomputes bitwise the same shape functions), the whole state."""
        state = dataclasses.asdict(self.state)
        del state["time"], state["step"]
        if self.distributed:  # the whole body's accounts (each rank holds its share)
            for name, total in zip(PARTIAL_SUMS, self.ranks.sums(*(state[n] for n in PARTIAL_SUMS))):
                state[name] = total
        return {name: list(value) if isinstance(value, tuple) else value  # as JSON reads back
                for name, value in state.items()}

    def restore(self, nodes: Nodes, material_points: MaterialPoints, time: float, step: int,
                state: dict) -> None:
        """Continue from a checkpoint: ``nodes``, ``material_points`` and the scalars of
        :meth:`solver_state` at ``time`` after ``step`` steps. For a checkpoint of version 1
        (``pyotm.output.checkpoint``), which did not store the reference spacing, it is this
        problem's. A checkpoint of another problem is a ValueError: other sizes, or (in one
        process) points whose reference volumes are not this problem's, point by point."""
        if len(nodes) != len(self.nodes) or len(material_points) != self.n_points:
            raise ValueError("the checkpoint does not belong to this problem (sizes differ)")
        if not self.distributed and not np.array_equal(material_points.volume0,
                                                       self.material_points.volume0):
            raise ValueError("the checkpoint does not belong to this problem (its points' "
                             "reference volumes differ: another mesh, or another numbering)")
        if state.get("checkpoint_version") == 1:  # it had no reference spacing: the problem's
            if self.distributed:
                raise ValueError("a checkpoint of version 1 cannot be resumed on several ranks")
            material_points.spacing0 = self.material_points.spacing0.copy()
        self._release_rows()  # of the points before: the restored ones get their own
        self.nodes = self.problem.nodes = nodes
        self.problem.material_points = material_points
        if self.distributed:  # decomposed again, by the live points of the checkpoint
            self._distribute(material_points)
        self._continue_from(time, step, state)

    def restore_share(self, nodes: Nodes, share, time: float, step: int, state: dict) -> None:
        """:meth:`restore` of a distributed run from this rank's share of a checkpoint's pieces
        (``share``: a :class:`~pyotm.output.checkpoint.PointShare`, from
        ``load_checkpoint_share``), which no rank holds whole: the split made again by the live
        points of the checkpoint (:meth:`_redistribute`), bitwise the state that
        :meth:`restore` of the whole body gives each rank. Every rank calls it."""
        if not self.distributed:
            raise ValueError("restore_share is for a run on several ranks; one process restores "
                             "the whole body")
        if len(nodes) != len(self.nodes) or share.n_points != self.n_points:
            raise ValueError("the checkpoint does not belong to this problem (sizes differ)")
        self.nodes = self.problem.nodes = nodes
        part = np.empty(self.n_points, dtype=np.intp)
        for rank, ids in enumerate(self.ranks.allgather(share.ids)):
            part[ids] = rank
        self._release_rows()
        self._redistribute(Partition.of_parts(self.ranks, part), share.material_points)
        self._continue_from(time, step, state)

    def _continue_from(self, time: float, step: int, state: dict) -> None:
        """The rest of :meth:`restore` once the problem holds this rank's points: the state's
        scalars, the work arrays, the lists and the shape functions of the points."""
        self.material_points = self.problem.material_points
        self._make_point_work_arrays()
        self.state = SolverState(time=float(time), step=int(step), **{
            f.name: type(f.default)(state.get(f.name, f.default))
            for f in dataclasses.fields(SolverState)
            if f.name not in ("time", "step")})
        if not self.ranks.is_root:  # rank 0 carries the body's accounts on
            for name in PARTIAL_SUMS:
                setattr(self.state, name, 0.0)
        self._support_size = None  # the construction's supports are not the restored state's
        self.update_neighbourhoods()
        self.update_shape_functions(recompute=True)

    def release_work_arrays(self) -> None:
        """Let go of what only a further step reads: the shape functions and their buffers, the
        nodal and epsilon lists and the assembly slabs (at `paper` most of the memory), so that
        an end-of-run analysis (fragments, the last frame) does not hold them beside its own
        temporaries. The state (``nodes``, ``material_points``, ``state``) is untouched; a
        later :meth:`step` first makes them again as :meth:`restore` does, bitwise the same."""
        self._release_rows()
        self._assembly_work = self._intact = None
        lists = getattr(self.problem.erosion, "neighbours", None)
        if lists is not None:
            lists.release()

    def _release_rows(self) -> None:
        """Let go of the per-point work arrays of this rank's points: the shape functions, their
        buffers and warm-start copies, the nodal lists."""
        self.shape = None
        self._buffers = self._point_buffers = None
        self._metric = self._lam_last = self._lumped = self._intact_of = self._touched = None
        self._support_size = None
        self.neighbourhoods.release()

    def _remake_work_arrays(self) -> None:
        """The work arrays of :meth:`release_work_arrays` again, from the state."""
        self._assembly_work = assembly.assembly_work(len(self.nodes.x))
        self._intact = np.empty(len(self.nodes.x))
        self.update_neighbourhoods()
        self.update_shape_functions(recompute=True)

    @contextmanager
    def _timed(self, phase: str):
        start = _time.perf_counter()
        yield
        self.timings[phase] += _time.perf_counter() - start

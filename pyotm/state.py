"""Simulation state: nodes and material points as plain structure-of-arrays (SI units).

The layout follows ``shared/design/ARCHITECTURE.md``. Every array is C-ordered and float64 (or
``np.intc`` / bool), so the kernels receive views without copies (see ``fortran/README.md``).
"""

from __future__ import annotations

import contextlib
import contextvars
from dataclasses import dataclass, field

import numpy as np

_SHARED_INITIAL_STATE = contextvars.ContextVar("pyotm_shared_initial_state", default=False)


@contextlib.contextmanager
def shared_initial_state():
    """Within it, :meth:`MaterialPoints.undeformed` gives the state every point starts with (F =
    I, zero stress, W, multipliers, unit stretches) as read-only views of one value, which hold
    no memory per point, until a rank copies its own points' out of them
    (``pyotm.distributed.owned_points``). For the body that every rank of a distributed run
    builds whole before it keeps its share (pyotm.run); a builder that writes an initial
    deformation or stress into those arrays makes its own instead."""
    token = _SHARED_INITIAL_STATE.set(True)
    try:
        yield
    finally:
        _SHARED_INITIAL_STATE.reset(token)


@dataclass
class Nodes:
    """Nodal set of the max-ent interpolation, eq. (2).

    x : (N, 3) current positions [m];  v : (N, 3) velocities [m/s];  mass : (N,) lumped mass [kg].
    fixed : (N, 3) bool, components whose velocity is prescribed (``prescribed_velocity``).
    force_external : (N, 3) external (traction) force of the last step [N], and
    displacement_previous : (N, 3) displacement of the last step [m]: the two halves of the
    trapezoidal work of the tractions (``Simulation.update_nodes``); zero at the start.
    """

    x: np.ndarray
    v: np.ndarray
    mass: np.ndarray
    fixed: np.ndarray
    prescribed_velocity: np.ndarray
    force_external: np.ndarray | None = None
    displacement_previous: np.ndarray | None = None

    def __post_init__(self):
        for name in ("force_external", "displacement_previous"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros((len(self.x), 3)))

    @classmethod
    def at_rest(cls, x: np.ndarray) -> "Nodes":
        x = np.ascontiguousarray(x, dtype=np.float64)
        n = len(x)
        return cls(x=x, v=np.zeros((n, 3)), mass=np.zeros(n), fixed=np.zeros((n, 3), bool),
                   prescribed_velocity=np.zeros((n, 3)))

    def __len__(self) -> int:
        return len(self.x)


@dataclass
class MaterialPoints:
    """Material points, eq. (1): they carry mass, volume and all local state.

    x : (M, 3) positions [m];  mass : (M,) [kg];  volume : (M,) current volume [m^3];
    volume0 : (M,) reference volume [m^3];  F : (M, 3, 3) deformation gradient;
    stress : (M, 3, 3) Cauchy stress [Pa];  energy_density : (M,) incremental free-energy density
    per unit *reference volume* [J/m^3] (the W of eq. 3, see docs/eigenerosion.md);
    failed : (M,) bool, eroded points (eq. 5);  spacing : (M,) nodal spacing h of the max-ent
    neighbourhood [m];  length0 : (M,) shortest node-to-node distance around the point in the
    reference configuration [m] (the length of the CFL condition);  internal : material-specific state arrays (e.g. ``plastic_strain``,
    ``temperature``), created by ``Material.initial_state``.

    The per-point state of the solver beyond the material's (defaults for a new body):
    discarded : (M,) bool, failed points connected to no live node, whose mass has left the
    nodes (false);  stretch_min, stretch_max : (M,) smallest and largest principal stretch of
    F (from F);  spacing0 : (M,) reference nodal spacing, which the spacing follows as
    ``spacing0 * stretch_max`` (``spacing``);  lam0 : (M, 3) max-ent multipliers [1/m] from
    which the current shape functions were computed, their Newton warm start (zero);
    lam_past : (M, 3, 3) the converged multipliers [1/m] of the last three shape-function
    updates before the current one, newest first, ``lam_past[:, i]`` (zero; the times of those
    set are ``SolverState.lam_past_times``), from which the solver extrapolates the next warm
    start.
    """

    x: np.ndarray
    mass: np.ndarray
    volume: np.ndarray
    volume0: np.ndarray
    F: np.ndarray
    stress: np.ndarray
    energy_density: np.ndarray
    failed: np.ndarray
    spacing: np.ndarray
    length0: np.ndarray
    internal: dict[str, np.ndarray] = field(default_factory=dict)
    discarded: np.ndarray | None = None
    stretch_min: np.ndarray | None = None
    stretch_max: np.ndarray | None = None
    spacing0: np.ndarray | None = None
    lam0: np.ndarray | None = None
    lam_past: np.ndarray | None = None

    def __post_init__(self):
        m = len(self.x)
        if self.discarded is None:
            self.discarded = np.zeros(m, dtype=bool)
        if self.stretch_min is None or self.stretch_max is None:
            stretch_squared = np.linalg.eigvalsh(self.F @ np.swapaxes(self.F, 1, 2))
            self.stretch_min = np.sqrt(stretch_squared[:, 0])
            self.stretch_max = np.sqrt(stretch_squared[:, -1])
        if self.spacing0 is None:
            self.spacing0 = np.array(self.spacing, dtype=np.float64)
        if self.lam0 is None:
            self.lam0 = np.zeros((m, 3))
        if self.lam_past is None:
            self.lam_past = np.zeros((m, 3, 3))

    @classmethod
    def undeformed(cls, x, volume, density, spacing, length0=None) -> "MaterialPoints":
        """Points at rest in the reference configuration; ``length0`` defaults to ``spacing``.
        Under :func:`shared_initial_state` their starting state is views of one value."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        m = len(x)
        volume = np.ascontiguousarray(volume, dtype=np.float64)
        if _SHARED_INITIAL_STATE.get():
            def same(value):
                return np.broadcast_to(np.asarray(value, dtype=np.float64), (m, *np.shape(value)))

            state = {"F": same(np.eye(3)), "stress": same(np.zeros((3, 3))),
                     "energy_density": same(0.0), "stretch_min": same(1.0),
                     "stretch_max": same(1.0), "lam0": same(np.zeros(3)),
                     "lam_past": same(np.zeros((3, 3)))}
        else:
            state = {"F": np.tile(np.eye(3), (m, 1, 1)), "stress": np.zeros((m, 3, 3)),
                     "energy_density": np.zeros(m)}
        return cls(
            x=x,
            mass=density * volume,
            volume=volume.copy(),
            volume0=volume.copy(),
            failed=np.zeros(m, dtype=bool),
            spacing=np.broadcast_to(np.asarray(spacing, dtype=np.float64), (m,)).copy(),
            length0=np.broadcast_to(np.asarray(spacing if length0 is None else length0,
                                               dtype=np.float64), (m,)).copy(),
            **state,
        )

    def __len__(self) -> int:
        return len(self.x)


@dataclass
class SolverState:
    """The scalars of the solver's state (SI units): with :class:`Nodes` and
    :class:`MaterialPoints`, everything the next step reads, i.e. what a checkpoint holds.

    time [s] and step (count) reached; dt_previous [s], the last step (the central-difference
    update uses it); external_work [J], the work of the tractions up to the start of the last
    step; internal_work [J], the work done on all material points, sum V0 int P : dF;
    eroded_energy [J], sum of V0 W of the points when they failed; discarded_kinetic_energy
    [J], the nodal kinetic energy the discarded points took off the nodes; lam_past_times [s],
    the times of the past max-ent multipliers ``MaterialPoints.lam_past`` that are set, newest
    first (at most 3).
    """

    time: float = 0.0
    step: int = 0
    dt_previous: float = 0.0
    external_work: float = 0.0
    internal_work: float = 0.0
    eroded_energy: float = 0.0
    discarded_kinetic_energy: float = 0.0
    lam_past_times: tuple = ()


#: the accounts of :class:`SolverState` that sum over the material points: in a distributed run
#: each rank holds its own points' share (``pyotm.distributed``), the rest is the same everywhere
PARTIAL_SUMS = ("internal_work", "eroded_energy", "discarded_kinetic_energy")

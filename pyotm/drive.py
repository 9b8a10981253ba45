"""Pressure drive on boundary facets, and the explosive law of the paper, eqs. (6)-(8).

:class:`FacetPressure` turns any pressure law ``p(r, t)`` (r: distance of a facet from an axis)
into nodal forces on a set of oriented boundary triangles; it knows nothing of caps or explosives.
:class:`Friedlander` is the paper's law (§3.1); :func:`friedlander` gives its two modes,
``"paper-literal"`` (the printed parameters) and ``"calibrated"`` (the same form with the decay
constant ``c`` refitted, see docs/drive.md). :func:`audit_drive` is the rigid-impulse audit of
VALIDATION.md §2. SI units throughout.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from scipy.optimize import brentq

#: Eqs. (6)-(9) as printed: P_max [Pa], f [-], T_max [s], T_p [s], c [-], R_l [m].
PAPER_LITERAL = {"P_max": 33.3e9, "f": 1.745, "T_max": 10.4e-6, "T_p": 2500e-6, "c": 120.0,
                 "R_l": 0.092}

#: Decay constant c of the "calibrated" mode: one value for every resolution, fitted so that the
#: terminal witness velocity, eq. (14), is 1.8 km/s (docs/drive.md records the fit and its runs;
#: docs/cap_case.md the velocities it gives at each resolution, a result, not refitted). The
#: rigid-impulse estimate (:func:`rigid_impulse_estimate_of_c`) is 370.4.
CALIBRATED_C = 300.0
#: the resolution preset and criterion at which CALIBRATED_C was fitted (summary.json records it)
CALIBRATED_C_FITTED_AT = "paper, 60 degree sector, with the incremental W (eps = sqrt(s L), C = 0.476)"

#: Chemical energy of the charge, W of eq. (9) as printed (5049 kJ) [J]; 912.5 g x 5.5 kJ/g
#: would give 5018.75 kJ (see docs/drive.md).
EXPLOSIVE_ENERGY = 5.049e6


@dataclass(frozen=True)
class Friedlander:
    """Eqs. (6)-(8): peak pressure P_max exp(-f r / R_l), arrival time T_max r / R_l, and the
    modified Friedlander history, exactly as printed: exp(-c t / T_p) uses the absolute time t,
    so the pressure on arrival is p_peak T_p / (T_p - t0) exp(-c t0 / T_p), and p < 0 after
    T_p + t0."""

    P_max: float
    f: float
    T_max: float
    T_p: float
    c: float
    R_l: float

    def __post_init__(self):
        for name, low in (("P_max", 0.0), ("f", 0.0), ("T_max", 0.0)):
            if not getattr(self, name) >= low:
                raise ValueError(f"{name} must be >= {low}, got {getattr(self, name)}")
        for name in ("T_p", "c", "R_l"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    def peak_pressure(self, r):
        """Eq. (6) [Pa]."""
        return self.P_max * np.exp(-self.f * np.asarray(r) / self.R_l)

    def arrival_time(self, r):
        """Eq. (7) [s]."""
        return self.T_max * np.asarray(r) / self.R_l

    def _check_radius(self, t0):
        if np.any(t0 >= self.T_p):
            raise ValueError(f"r must satisfy T_max r / R_l < T_p (eq. 8 divides by T_p - t0), "
                             f"got arrival times up to {np.max(t0)} s for T_p = {self.T_p} s")

    def pressure(self, r, t: float):
        """Eq. (8) [Pa] at distances ``r`` [m] from the axis and time ``t`` [s]."""
        t0 = self.arrival_time(r)
        self._check_radius(t0)
        p = (self.peak_pressure(r) * (self.T_p - t + t0) / (self.T_p - t0)
             * np.exp(-self.c * t / self.T_p))
        return np.where(t >= t0, p, 0.0)

    def impulse(self, r, t: float):
        """Closed-form time integral of eq. (8) from 0 to ``t`` [Pa s].

        With k = c / T_p and u = t - t0 >= 0:
        p_peak e^{-k t0} / (T_p - t0) [T_p (1 - e^{-k u}) / k - (1 - (1 + k u) e^{-k u}) / k^2].
        """
        t0 = self.arrival_time(r)
        self._check_radius(t0)
        k = self.c / self.T_p
        u = np.maximum(t - t0, 0.0)
        decay = -np.expm1(-k * u)  # 1 - e^{-ku}, accurate for small ku
        bracket = self.T_p * decay / k - (decay - k * u * np.exp(-k * u)) / k**2
        return self.peak_pressure(r) * np.exp(-k * t0) / (self.T_p - t0) * bracket


def friedlander(mode: str = "calibrated", **parameters) -> Friedlander:
    """The paper's drive: ``"paper-literal"`` (eqs. 6-9 as printed) or ``"calibrated"`` (the same
    with ``c = CALIBRATED_C``); any parameter (P_max, f, T_max, T_p, c, R_l) can be overridden."""
    if mode not in ("paper-literal", "calibrated"):
        raise ValueError(f"mode must be 'paper-literal' or 'calibrated', got {mode!r}")
    unknown = set(parameters) - set(PAPER_LITERAL)
    if unknown:
        raise ValueError(f"unknown drive parameters {sorted(unknown)}; valid: {sorted(PAPER_LITERAL)}")
    base = dict(PAPER_LITERAL, **({"c": CALIBRATED_C} if mode == "calibrated" else {}))
    return Friedlander(**{**base, **parameters})


class FacetPressure:
    """Pressure ``law.pressure(r, t)`` acting on oriented boundary triangles.

    facets : (K, 3) node ids, ordered so that (x1 - x0) x (x2 - x0) is the outward normal.
    law : any object with ``pressure(r, t)`` vectorised over r (and ``impulse(r, t)`` for
    :func:`audit_drive`).
    axis_origin, axis_direction : the axis from which r is measured.
    reference_x : (N, 3) reference nodal positions; when given, r is the distance of each facet
    centroid from the axis in that configuration (fixed, Lagrangian: the load travels with the
    material); when None, r is taken from the current positions at every call.
    owners : (K,) the material point each facet bounds (``Discretisation.facet_owner``); when
    given, the facets of ``failed`` points carry no load (see :meth:`add_nodal_forces`).

    The force on a facet is -p A, A its current outward area vector (so it follows the facet as
    it moves and rotates), shared equally by its 3 vertices (consistent for a linear
    interpolation of a pressure constant over the facet).
    """

    def __init__(self, facets, law, axis_origin=(0.0, 0.0, 0.0), axis_direction=(0.0, 0.0, 1.0),
                 reference_x=None, owners=None):
        if not hasattr(law, "pressure"):
            raise ValueError(f"law must have a pressure(r, t) method, got {law!r}")
        direction = np.asarray(axis_direction, dtype=np.float64)
        if direction.shape != (3,) or not np.linalg.norm(direction) > 0:
            raise ValueError(f"axis_direction must be a non-zero 3-vector, got {axis_direction}")
        self.law = law
        self.axis_origin = np.asarray(axis_origin, dtype=np.float64).reshape(3)
        self.axis_direction = direction / np.linalg.norm(direction)
        self._set_facets(facets, reference_x)
        self.owners = None if owners is None else np.asarray(owners, dtype=np.intp)
        if self.owners is not None and self.owners.shape != (len(self.facets),):
            raise ValueError(f"owners must have shape ({len(self.facets)},), got {self.owners.shape}")

    def _set_facets(self, facets, reference_x) -> None:
        """The loaded facets, their nodal shares and (with ``reference_x``) reference radii."""
        facets = np.asarray(facets)
        if facets.ndim != 2 or facets.shape[1] != 3 or (facets.size and facets.min() < 0):
            raise ValueError(f"facets must be a (K, 3) array of non-negative node ids, got shape "
                             f"{facets.shape}")
        self.facets = np.ascontiguousarray(facets, dtype=np.intp)
        self.reference_radius = None if reference_x is None else self.radius(reference_x)

    def _check_x(self, x: np.ndarray, name: str = "x") -> None:
        if x.ndim != 2 or x.shape[1] != 3 or (self.facets.size and self.facets.max() >= len(x)):
            raise ValueError(f"{name} must have shape (N, 3) with N > {self.facets.max()}, "
                             f"got {x.shape}")

    def radius(self, x: np.ndarray) -> np.ndarray:
        """Distance of every facet centroid from the axis in configuration ``x`` [m]."""
        x = np.asarray(x, dtype=np.float64)
        self._check_x(x)
        d = x[self.facets].mean(axis=1) - self.axis_origin
        return np.linalg.norm(d - np.outer(d @ self.axis_direction, self.axis_direction), axis=1)

    def area_vectors(self, x: np.ndarray) -> np.ndarray:
        """Outward area vectors of the facets in configuration ``x`` [m^2], (K, 3)."""
        p0, p1, p2 = (np.take(x, self.facets[:, i], axis=0) for i in range(3))
        a, b = p1 - p0, p2 - p0
        return 0.5 * np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                                      a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                                      a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])

    def facet_pressure(self, t: float, x: np.ndarray) -> np.ndarray:
        """Pressure on every facet at time ``t`` [Pa], (K,)."""
        r = self.radius(x) if self.reference_radius is None else self.reference_radius
        return np.broadcast_to(self.law.pressure(r, t), (len(self.facets),))

    def facet_forces(self, t: float, x: np.ndarray) -> np.ndarray:
        """Force -p A on every facet at time ``t`` in configuration ``x`` [N], (K, 3)."""
        x = np.asarray(x, dtype=np.float64)
        self._check_x(x)
        return -self.facet_pressure(t, x)[:, None] * self.area_vectors(x)

    def add_nodal_forces(self, t: float, x: np.ndarray, f: np.ndarray, failed=None) -> None:
        """Add the drive's nodal forces at time ``t`` [s] and positions ``x`` (N, 3) [m] to ``f``
        (N, 3) [N], in place. ``failed`` (M,) bool: eroded material points; their facets carry
        no load (needs ``owners``). Eroded material has no strength and exposes no surface to
        the gas; pushing the strengthless debris instead (until it is discarded) drives it into
        the intact material behind it and inverts points there (seen in the `default` cap at
        11.5 µs), and the nodes of debris may keep only the vanishing mass of distant supports."""
        if f.shape != x.shape:
            raise ValueError(f"f must have the shape of x {x.shape}, got {f.shape}")
        forces = self.facet_forces(t, x)
        if failed is not None and self.owners is not None:
            forces[failed[self.owners]] = 0.0
        f += self.nodal_shares(forces, len(f))

    def loaded_facets(self, failed=None) -> np.ndarray:
        """(k, 3) the facets that :meth:`add_nodal_forces` loads for the erosion mask
        ``failed``: the nodes whose positions the force at each of their vertices reads (a
        distributed run makes them current on the owner of every vertex)."""
        if failed is None or self.owners is None:
            return self.facets
        return self.facets[~np.asarray(failed)[self.owners]]

    def nodal_shares(self, forces: np.ndarray, n: int) -> np.ndarray:
        """(n, 3) the facets' ``forces`` (K, 3) shared by their vertices, 1/3 each: at every
        node, the sum of its facets' (1/3) f in the order of the facets."""
        vertices = self.facets.ravel()
        shares = np.empty((n, 3))
        for k in range(3):
            shares[:, k] = np.bincount(vertices, np.repeat(forces[:, k] * (1.0 / 3.0), 3),
                                       minlength=n)
        return shares

    def power(self, t: float, x: np.ndarray, v: np.ndarray) -> float:
        """Rate of work of the drive on nodal velocities ``v`` (N, 3) [W] (integrate it in time
        for the post-run audit of the work done on the shell)."""
        v = np.asarray(v, dtype=np.float64)
        self._check_x(v, "v")
        return float(np.einsum("ij,ij->", self.facet_forces(t, x), v[self.facets].mean(axis=1)))


def rigid_impulse_velocity(law, r, t_end: float, areal_density: float):
    """Velocity of a free patch of a thin shell of ``areal_density`` rho * thickness [kg/m^2]
    after the impulse of ``law`` up to ``t_end``: int_0^t_end p(r, t) dt / (rho thickness) [m/s]."""
    if not areal_density > 0:
        raise ValueError(f"areal_density must be positive, got {areal_density}")
    return law.impulse(r, t_end) / areal_density


@dataclass
class DriveAudit:
    """Rigid-impulse audit of a drive by ``t_end`` (every patch of the shell flies off with its own
    impulse, whatever the shell's stiffness). Units: N s, m/s, kg, J."""

    t_end: float
    total_impulse: float          # int int p dA dt
    axial_impulse: float          # component along the axis of int F dt
    facet_radius: np.ndarray      # (K,) r of each facet
    facet_velocity: np.ndarray    # (K,) int p dt / (rho thickness)
    mass: float                   # rho thickness sum A
    kinetic_energy: float         # sum 1/2 rho thickness A v^2
    explosive_energy: float
    energy_ratio: float           # kinetic_energy / explosive_energy
    exceeds_explosive_energy: bool


def audit_drive(drive: FacetPressure, x: np.ndarray, density: float, thickness: float,
                t_end: float = 40e-6, explosive_energy: float = EXPLOSIVE_ENERGY) -> DriveAudit:
    """Audit ``drive`` on the shell whose loaded facets are at ``x`` before a run.

    Warns (``UserWarning``) and sets ``exceeds_explosive_energy`` when the rigid-impulse kinetic
    energy exceeds ``explosive_energy`` [J]: such a drive cannot come from the charge.
    """
    if not (density > 0 and thickness > 0 and t_end >= 0 and explosive_energy > 0):
        raise ValueError(f"density, thickness, explosive_energy must be positive and t_end >= 0, "
                         f"got {density}, {thickness}, {explosive_energy}, {t_end}")
    x = np.asarray(x, dtype=np.float64)
    r = drive.radius(x) if drive.reference_radius is None else drive.reference_radius
    area_vec = drive.area_vectors(x)
    area = np.linalg.norm(area_vec, axis=1)
    impulse = drive.law.impulse(r, t_end)
    velocity = rigid_impulse_velocity(drive.law, r, t_end, density * thickness)
    kinetic = float(0.5 * density * thickness * np.sum(area * velocity**2))
    ratio = kinetic / explosive_energy
    audit = DriveAudit(t_end=t_end, total_impulse=float(impulse @ area),
                       axial_impulse=float(-(impulse @ area_vec) @ drive.axis_direction),
                       facet_radius=r, facet_velocity=velocity,
                       mass=float(density * thickness * area.sum()), kinetic_energy=kinetic,
                       explosive_energy=explosive_energy, energy_ratio=ratio,
                       exceeds_explosive_energy=bool(ratio > 1.0))
    if audit.exceeds_explosive_energy:
        warnings.warn(f"DRIVE EXCEEDS THE CHARGE'S ENERGY: rigid-impulse kinetic energy "
                      f"{kinetic / 1e6:.2f} MJ by t = {t_end * 1e6:g} us is {ratio:.2f} x the "
                      f"explosive energy {explosive_energy / 1e6:.2f} MJ", UserWarning, stacklevel=2)
    return audit


def fit_parameter(velocity_of: Callable[[float], float], target: float, bracket: tuple[float, float],
                  xtol: float = 1e-3) -> float:
    """Value of one drive parameter at which ``velocity_of(value)`` equals ``target`` [m/s].

    ``velocity_of`` is any monotonic model of the witness terminal velocity: the rigid-impulse
    estimate (:func:`rigid_impulse_estimate_of_c`) or a solver run per call. Brent's method on
    ``bracket``, which must enclose the root; ``xtol`` is absolute, in the parameter's units.
    """
    lo, hi = bracket
    g_lo, g_hi = velocity_of(lo) - target, velocity_of(hi) - target
    if g_lo * g_hi > 0:
        raise ValueError(f"bracket {bracket} does not enclose the target {target}: "
                         f"velocities {g_lo + target}, {g_hi + target}")
    return float(brentq(lambda value: velocity_of(value) - target, lo, hi, xtol=xtol))


def rigid_impulse_estimate_of_c(target_velocity: float = 1800.0, r: float | None = None,
                                t_end: float = 40e-6, areal_density: float = 8000.0 * 0.003,
                                base: Friedlander | None = None) -> float:
    """First estimate of the decay constant c that gives ``target_velocity`` [m/s] at ``r``
    (default R_l / 2, the witness ring) by rigid impulse, all other parameters from ``base``
    (default paper-literal). An estimate only: the shell is not rigid, see docs/drive.md."""
    base = friedlander("paper-literal") if base is None else base
    r = 0.5 * base.R_l if r is None else r
    return fit_parameter(lambda c: float(rigid_impulse_velocity(replace(base, c=c), r, t_end,
                                                                areal_density)),
                         target_velocity, bracket=(1.0, 1e5))

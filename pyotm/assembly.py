"""Thin wrappers of the assembly kernels (fortran/assembly.f90): nodal mass and forces
(Algorithm 1, line 1) and the material-point kinematic update (lines 4-5)."""

from __future__ import annotations

import numpy as np

from . import _kernels


#: partial sums of the nodal scatter, one per contiguous range of material points: the nodal
#: mass and forces depend on this number, not on the thread count (a multiple of the usual
#: thread counts, so that the ranges share out evenly)
ASSEMBLY_CHUNKS = 16


def assembly_work(n_nodes: int) -> np.ndarray:
    """The work array of :func:`nodal_mass_and_force` for ``n_nodes`` nodes (kept between steps)."""
    return np.empty((ASSEMBLY_CHUNKS, n_nodes, 5))


def nodal_mass_and_force(shape, mass_weight, force_weight, stress, nodal_mass, force, work=None,
                         intact=None):
    """Lumped mass ``m_a = sum_p m_p N_a(x_p)`` and internal force
    ``f_a = -sum_p V_p sigma_p grad N_a(x_p)``, written into ``nodal_mass (N,)`` and ``force (N, 3)``.

    ``mass_weight (M,)`` is ``m_p`` (zero for discarded points), ``force_weight (M,)`` is ``V_p``
    (zero for failed points); ``shape`` (:class:`pyotm.maxent.ShapeFunctions`) supplies the CSR
    rows (``indptr``, ``indices``), values and the coefficients of the gradients. ``work`` is
    :func:`assembly_work` of N (allocated here when not given): the points are scattered in
    ``ASSEMBLY_CHUNKS`` ranges into its slabs, which are then summed in order, so the result is
    bitwise independent of the thread count. ``intact (N,)``, optional, receives at each node
    the number of intact points (``force_weight != 0``) whose shape function on it is not zero:
    the live nodes of the discard test are those where it is positive (counted in the same pass).
    """
    if work is None:
        work = assembly_work(len(nodal_mass))
    if intact is None:
        intact = np.empty(len(nodal_mass))
    _kernels.nodal_mass_and_force(shape.indptr, shape.indices, shape.values,
                                  shape.gradient_matrix.T, shape.gradient_offset.T,
                                  shape.points.T, shape.nodes.T, mass_weight, force_weight,
                                  stress.T, work.T, nodal_mass, force.T, intact)


def material_point_kinematics(shape, x_nodes, x_points, F_old, F_new, volume, jacobian,
                              stretch_min, stretch_max, frozen=None):
    """Algorithm 1, lines 4-5: move the material points with the nodes and update ``F`` and ``V``.

    ``shape`` holds the functions at the points' and nodes' last positions (``shape.points``,
    ``shape.nodes``), ``x_nodes`` the nodes' new ones. ``x_points``, ``F_new``, ``volume``,
    ``jacobian = det(dF)`` and the smallest and largest principal stretches of ``F_new``
    (``stretch_min``, ``stretch_max``) are written in place. ``frozen (M,)`` bool, optional:
    points that keep their state (the discarded ones, whose rows are zeros): ``F_new = F_old``,
    ``jacobian`` 1, their position, volume and stretches not written.
    """
    m = len(volume)
    frozen = np.zeros(m, dtype=np.intc) if frozen is None else frozen.astype(np.intc)
    _kernels.material_point_kinematics(shape.indptr, shape.indices, shape.values,
                                       shape.gradient_matrix.T, shape.gradient_offset.T,
                                       shape.points.T, shape.nodes.T, x_nodes.T, frozen,
                                       x_points.T, F_old.T, F_new.T, volume, jacobian,
                                       stretch_min, stretch_max)


def interpolate_to_points(shape, u_nodes, out=None):
    """``u_p = sum_a N_a(x_p) u_a`` for a nodal vector field ``u_nodes (N, 3)``; returns ``(M, 3)``."""
    if out is None:
        out = np.empty((len(shape.indptr) - 1, 3))
    _kernels.interpolate_to_points(shape.indptr, shape.indices, shape.values, u_nodes.T, out.T)
    return out


def stress_work_increment(F_old, F_new, stress_old, stress_new, out):
    """Work per unit reference volume done on each point over a step [J/m^3], written into ``out (M,)``:
    ``1/2 (P_old + P_new) : (F_new - F_old)`` with ``P = J sigma F^-T`` (trapezoidal rule)."""
    _kernels.stress_work_increment(F_old.T, F_new.T, stress_old.T, stress_new.T, out)
    return out

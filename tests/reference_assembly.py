"""Pure-numpy twins of fortran/assembly.f90 and fortran/elastic.f90."""

import numpy as np


def rows_of(indptr):
    return np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))


def nodal_mass_and_force(n, indptr, indices, values, gradients, mass_weight, force_weight, stress):
    rows = rows_of(indptr)
    mass = np.bincount(indices, weights=mass_weight[rows] * values, minlength=n)
    contribution = -force_weight[rows, None] * np.einsum("kij,kj->ki", stress[rows], gradients)
    force = np.stack([np.bincount(indices, weights=contribution[:, i], minlength=n) for i in range(3)], 1)
    return mass, force


def intact_points_per_node(n, indptr, indices, values, force_weight):
    """The number of points with a non-zero force weight whose shape function on each node is
    not zero (the count nodal_mass_and_force returns in ``intact``)."""
    rows = rows_of(indptr)
    counted = (values != 0) & (force_weight[rows] != 0)
    return np.bincount(indices[counted], minlength=n).astype(np.float64)


def material_point_kinematics(indptr, indices, values, gradients, x_nodes, F_old, volume):
    rows = rows_of(indptr)
    m = len(indptr) - 1
    x = np.zeros((m, 3))
    np.add.at(x, rows, values[:, None] * x_nodes[indices])
    dF = np.zeros((m, 3, 3))
    np.add.at(dF, rows, np.einsum("ki,kj->kij", x_nodes[indices], gradients))
    J = np.linalg.det(dF)
    return x, dF @ F_old, volume * J, J


def neo_hookean(mu, lam, F):
    J = np.linalg.det(F)
    B = F @ np.swapaxes(F, 1, 2)
    I = np.eye(3)
    stress = (mu * (B - I) + lam * np.log(J)[:, None, None] * I) / J[:, None, None]
    W = 0.5 * mu * (np.trace(B, axis1=1, axis2=2) - 3) - mu * np.log(J) + 0.5 * lam * np.log(J) ** 2
    return stress, W


def neo_hookean_tensile(mu, lam, F):
    """The kernel neo_hookean_tensile: the Neo-Hookean stress and the tensile part of W,
    sum over the eigenvalues d_i > 0 of B - I of mu/2 (d_i - log1p(d_i)) + lam/2 <ln J>+^2
    (LAPACK's eigvalsh in place of the kernel's closed-form eigen-solver)."""
    stress, _ = neo_hookean(mu, lam, F)
    d = np.linalg.eigvalsh(F @ np.swapaxes(F, 1, 2) - np.eye(3))
    dp = np.maximum(d, 0.0)
    logj = np.log(np.linalg.det(F))
    W = 0.5 * mu * np.sum(dp - np.log1p(dp), axis=1) + 0.5 * lam * np.maximum(logj, 0.0) ** 2
    return stress, W


def stress_work_increment(F_old, F_new, stress_old, stress_new):
    def piola(F, sigma):
        return np.linalg.det(F)[:, None, None] * sigma @ np.swapaxes(np.linalg.inv(F), 1, 2)

    return 0.5 * np.einsum("pij,pij->p", piola(F_old, stress_old) + piola(F_new, stress_new), F_new - F_old)

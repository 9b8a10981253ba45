"""Pure-numpy twins of the eigenerosion kernel (fortran/erosion.f90) and of the mass bookkeeping."""

import numpy as np


def energy_release_rate(x, mass, energy_density, failed, indptr, indices, C, epsilon):
    """Eq. (3)-(4) over a CSR candidate list (self excluded), failed neighbours left out."""
    m = len(x)
    rows = np.repeat(np.arange(m), np.diff(indptr))
    cols = indices.astype(np.intp)
    d2 = np.sum((x[cols] - x[rows]) ** 2, axis=1)
    keep = (d2 <= epsilon**2) & ~failed[cols]
    ball_mass = mass + np.bincount(rows[keep], weights=mass[cols[keep]], minlength=m)
    ball_energy = mass * energy_density + np.bincount(
        rows[keep], weights=(mass * energy_density)[cols[keep]], minlength=m)
    g = np.where(failed, 0.0, C * epsilon * ball_energy / np.where(failed, 1.0, ball_mass))
    return g


def energy_release_rate_brute_force(x, mass, energy_density, failed, C, epsilon):
    """Eq. (3)-(4) from the full distance matrix: no neighbour list at all (small M only)."""
    d2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=2)
    ball = (d2 <= epsilon**2) & ~failed[None, :]
    np.fill_diagonal(ball, True)
    g = C * epsilon * (ball @ (mass * energy_density)) / (ball @ mass)
    return np.where(failed, 0.0, g)


def discarded_points(indptr, indices, failed):
    """Loop-by-loop definition: live nodes, then failed points with no live node."""
    live = set()
    for p in np.flatnonzero(~failed):
        live.update(indices[indptr[p]:indptr[p + 1]].tolist())
    return np.array([bool(f) and not any(int(a) in live for a in indices[indptr[p]:indptr[p + 1]])
                     for p, f in enumerate(failed)], dtype=bool)


def rows_listing_flagged(indptr, indices, flagged, rows):
    """Loop-by-loop definition: 1 where row p is one of ``rows`` and lists a flagged point."""
    return np.array([int(bool(rows[p])
                         and any(flagged[q] for q in indices[indptr[p]:indptr[p + 1]]))
                     for p in range(len(rows))], dtype=np.intc)

"""Eigenerosion, eqs. (3)-(5): kernel vs numpy twin, Griffith threshold of a uniform bar, boundary
balls, order independence, Verlet neighbour list, mass bookkeeping."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy.spatial import cKDTree

import reference_erosion as ref
from pyotm import _kernels
from pyotm._threads import using_threads
from pyotm.erosion import (C_3D, Eigenerosion, EpsilonNeighbours, discarded_points,
                           energy_release_rate, mass_budget, unconnected_failed, within_reach)
from pyotm.state import MaterialPoints

E, G_C, RHO = 193e9, 28_000.0, 8000.0  # 304L, Table 1


def lattice(n, h=1e-3):
    """Cubic lattice of n[0] x n[1] x n[2] material points of spacing h, each of volume h^3."""
    axes = [np.arange(k) * h for k in n]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.ascontiguousarray(x), np.full(len(x), h**3)


def random_cloud(m=600, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1e-2, (m, 3))
    mass = rng.uniform(0.5, 1.5, m) * 1e-5
    w = rng.uniform(0.0, 1e6, m)
    failed = rng.random(m) < 0.2
    return x, mass, w, failed


# --- kernel -------------------------------------------------------------------------------------

def test_kernel_matches_numpy_twin_and_brute_force():
    x, mass, w, failed = random_cloud()
    eps = 1.5e-3
    nb = EpsilonNeighbours(eps, skin=0.5e-3)
    indptr, indices = nb.update(x)
    g = energy_release_rate(x, mass, w, failed, indptr, indices, C_3D, eps)
    g_twin = ref.energy_release_rate(x, mass, w, failed, indptr, indices, C_3D, eps)
    g_brute = ref.energy_release_rate_brute_force(x, mass, w, failed, C_3D, eps)
    assert np.all(g[failed] == 0.0) and np.all(g[~failed] > 0.0)
    np.testing.assert_allclose(g, g_twin, rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(g, g_brute, rtol=1e-13, atol=0.0)
    # The skin holds candidates beyond eps, so the distance filter is actually exercised.
    d = np.linalg.norm(x[np.repeat(np.arange(len(x)), np.diff(indptr))] - x[indices], axis=1)
    assert np.any(d > eps)


def test_kernel_makes_no_array_copy(no_array_copies):
    x, mass, w, failed = random_cloud(200)
    indptr, indices = EpsilonNeighbours(1.5e-3, 0.3e-3).update(x)
    with no_array_copies():
        energy_release_rate(x, mass, w, failed, indptr, indices, C_3D, 1.5e-3)


def test_kernel_is_independent_of_thread_count():
    x, mass, w, failed = random_cloud(800, seed=3)
    indptr, indices = EpsilonNeighbours(1.5e-3, 0.3e-3).update(x)
    g1 = energy_release_rate(x, mass, w, failed, indptr, indices, C_3D, 1.5e-3, threads=1)
    g2 = energy_release_rate(x, mass, w, failed, indptr, indices, C_3D, 1.5e-3, threads=2)
    assert np.array_equal(g1, g2)


def test_isolated_points_have_their_own_energy():
    """An empty ball (no candidates at all) leaves p alone: G = C eps W_p."""
    x = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    w = np.array([2.0, 3.0])
    indptr = np.zeros(3, dtype=np.intc)
    g = energy_release_rate(x, np.ones(2), w, np.zeros(2, bool), indptr,
                            np.zeros(0, dtype=np.intc), 1.5, 0.1)
    np.testing.assert_allclose(g, 1.5 * 0.1 * w, rtol=1e-15)


@pytest.mark.parametrize("bad, message", [
    (dict(C=0.0), "C must be"),
    (dict(epsilon=-1.0), "epsilon must be"),
    (dict(mass=np.zeros(4)), "mass of intact points"),
    (dict(failed=np.zeros(4, dtype=np.intc)), "failed must be"),
    (dict(indices=np.array([0, 1, 9], dtype=np.intc)), "indices must be"),
    (dict(indptr=np.array([0, 1, 2, 2, 2], dtype=np.int64)), "indptr must be"),
    (dict(x=np.zeros((4, 2))), "x must be"),
    (dict(indices=np.array([1, 1, 3], dtype=np.intc)), "own neighbours"),
])
def test_kernel_wrapper_rejects_bad_input(bad, message):
    args = dict(x=np.zeros((4, 3)), mass=np.ones(4), energy_density=np.ones(4),
                failed=np.zeros(4, bool), indptr=np.array([0, 1, 2, 3, 3], dtype=np.intc),
                indices=np.array([1, 0, 3], dtype=np.intc), C=C_3D, epsilon=1.0)
    args.update(bad)
    with pytest.raises(ValueError, match=message):
        energy_release_rate(**args)


def test_the_self_reference_check_runs_block_by_block(monkeypatch):
    """The check that no row lists its own point runs ROW_CHUNK rows at a time: with blocks of
    2 rows it finds a self-reference in the last block and passes a valid list."""
    import pyotm.erosion as erosion_module

    monkeypatch.setattr(erosion_module, "ROW_CHUNK", 2)
    args = dict(x=np.zeros((5, 3)), mass=np.ones(5), energy_density=np.ones(5),
                failed=np.zeros(5, bool), indptr=np.array([0, 1, 2, 3, 4, 5], dtype=np.intc),
                indices=np.array([1, 0, 3, 2, 4], dtype=np.intc), C=C_3D, epsilon=1.0)
    with pytest.raises(ValueError, match="own neighbours"):
        energy_release_rate(**args)
    args["indices"] = np.array([1, 0, 3, 2, 2], dtype=np.intc)
    assert energy_release_rate(**args).shape == (5,)


# --- the criterion on known fields --------------------------------------------------------------

def uniaxial_bar(sigma, h=1e-3, n=(24, 6, 6)):
    """Bar under uniform uniaxial stress sigma: elastic W = sigma^2 / (2E) at every point."""
    x, v = lattice(n, h)
    mp = MaterialPoints.undeformed(x, v, RHO, h)
    mp.energy_density[:] = sigma**2 / (2 * E)
    return mp


def test_uniform_bar_fails_at_griffith_stress_of_eq3():
    """G = C eps W everywhere, so the bar fails exactly at sigma_c = sqrt(2 E G_c / (C eps))."""
    h = 1e-3
    crit = Eigenerosion.from_spacing(G_C, h, epsilon_over_spacing=1.2)
    sigma_c = math.sqrt(2 * E * G_C / (crit.C * crit.epsilon))
    below = uniaxial_bar(0.99 * sigma_c, h)
    assert len(crit.update(below)) == 0 and not below.failed.any()
    # W < G_c / (C eps) everywhere: no point can reach G_c, and none is evaluated
    assert not crit.last_evaluated.any() and not crit.last_energy_release_rate.any()
    g = crit.energy_release_rate(below.x, below.mass, below.energy_density, below.failed)
    # Interior and truncated (boundary) balls alike: the mass-weighted mean of a uniform W is W.
    np.testing.assert_allclose(g, crit.C * crit.epsilon * below.energy_density, rtol=1e-14)
    above = uniaxial_bar(1.01 * sigma_c, h)
    newly = crit.update(above)     # the criterion decides; Simulation.fail applies it
    assert np.array_equal(newly, np.arange(len(above))) and not above.failed.any()


def test_failed_neighbours_are_left_out_of_the_ball():
    """Uniform W with a failed (W = 0) plane: neighbours of the plane still see G = C eps W.

    Were the failed points' mass kept in m_p of eq. (4), the points next to the plane would see
    G = C eps W (6/7) on a cubic lattice with eps = 1.2 h (7 points per ball, one failed).
    """
    h = 1e-3
    x, v = lattice((9, 9, 9), h)
    failed = np.isclose(x[:, 0], 4 * h)
    w = np.where(failed, 0.0, 5e5)
    crit = Eigenerosion.from_spacing(G_C, h, 1.2)
    g = crit.energy_release_rate(x, RHO * v, w, failed)
    np.testing.assert_allclose(g[~failed], crit.C * crit.epsilon * 5e5, rtol=1e-14)
    assert np.all(g[failed] == 0.0)


def test_linear_field_interior_and_boundary_balls():
    """W = a + b x_1: a symmetric interior ball returns C eps W(x_p); a ball truncated by the face
    x_1 = 0 holds p, its 4 in-face neighbours and 1 inward neighbour: mean = W(x_p) + b h / 6."""
    h, a, b = 1e-3, 1e6, 2e8
    x, v = lattice((7, 7, 7), h)
    w = a + b * x[:, 0]
    crit = Eigenerosion.from_spacing(G_C, h, 1.2)
    g = crit.energy_release_rate(x, RHO * v, w, np.zeros(len(x), bool))
    ce = crit.C * crit.epsilon
    interior = np.all((x > 0.5 * h) & (x < 5.5 * h), axis=1)
    np.testing.assert_allclose(g[interior], ce * w[interior], rtol=1e-13)
    face = np.isclose(x[:, 0], 0.0) & np.all((x[:, 1:] > 0.5 * h) & (x[:, 1:] < 5.5 * h), axis=1)
    np.testing.assert_allclose(g[face], ce * (w[face] + b * h / 6), rtol=1e-13)


def test_failures_do_not_depend_on_point_order():
    """All points with G >= G_c on one state fail together, whatever the numbering."""
    h = 1e-3
    x, v = lattice((10, 8, 6), h)
    rng = np.random.default_rng(7)
    mp = MaterialPoints.undeformed(x, v, RHO, h)
    crit = Eigenerosion.from_spacing(G_C, h, 1.2)
    w_c = G_C / (crit.C * crit.epsilon)
    mp.energy_density[:] = w_c * rng.uniform(0.5, 1.5, len(x))
    mp.failed[rng.random(len(x)) < 0.1] = True
    perm = rng.permutation(len(x))
    mq = MaterialPoints.undeformed(x[perm], v[perm], RHO, h)
    mq.energy_density[:] = mp.energy_density[perm]
    mq.failed[:] = mp.failed[perm]
    newly_p = crit.update(mp)
    newly_q = Eigenerosion.from_spacing(G_C, h, 1.2).update(mq)
    assert 0 < len(newly_p) < len(x) // 2
    assert np.array_equal(np.sort(perm[newly_q]), newly_p)
    assert not np.any(mp.failed[newly_p])


def test_update_is_idempotent_and_keeps_failures():
    mp = uniaxial_bar(0.0)
    crit = Eigenerosion.from_spacing(G_C, 1e-3, 1.2)
    mp.failed[5] = True
    assert len(crit.update(mp)) == 0 and mp.failed.sum() == 1


# --- Verlet neighbour list ----------------------------------------------------------------------

def test_verlet_list_never_misses_a_neighbour_and_is_reused():
    rng = np.random.default_rng(11)
    x = rng.uniform(0.0, 1e-2, (500, 3))
    eps, skin = 1.2e-3, 0.4e-3
    nb = EpsilonNeighbours(eps, skin)
    reused = 0
    for step in range(40):
        builds = nb.builds
        indptr, indices = nb.update(x)
        reused += nb.builds == builds
        rows = np.repeat(np.arange(len(x)), np.diff(indptr))
        candidates = set(zip(rows.tolist(), indices.tolist()))
        truth = cKDTree(x).query_pairs(eps)
        assert all((i, j) in candidates and (j, i) in candidates for i, j in truth), step
        x = x + rng.normal(0.0, 0.03e-3, x.shape)  # ~0.05 mm a step: a rebuild every few steps
    assert 10 < reused < 40 and nb.builds > 2


def test_flying_debris_does_not_force_rebuilds_and_no_intact_pair_is_missed():
    """With ``intact`` given, failed points (which eq. 3 ignores, for good) may fly anywhere."""
    rng = np.random.default_rng(12)
    x = rng.uniform(0.0, 1e-2, (500, 3))
    intact = np.ones(len(x), dtype=bool)
    nb = EpsilonNeighbours(1.2e-3, 0.4e-3)
    for step in range(30):
        indptr, indices = nb.update(x, intact)
        rows = np.repeat(np.arange(len(x)), np.diff(indptr))
        candidates = set(zip(rows.tolist(), indices.tolist()))
        for i, j in cKDTree(x).query_pairs(1.2e-3):
            if intact[i] and intact[j]:
                assert (i, j) in candidates and (j, i) in candidates, step
        intact[rng.choice(len(x), 10, replace=False)] = False  # erosion is final
        x = x + rng.normal(0.0, 0.01e-3, x.shape)
        x[~intact] += rng.normal(0.0, 5e-3, (np.count_nonzero(~intact), 3))  # debris flies
    assert nb.builds < 10


def test_verlet_list_is_checked_past_the_skin_and_rebuilt_when_a_pair_appears():
    """Two points separating: the bound (twice the largest displacement about the mean) fails,
    the exact check finds no new pair and keeps the list; a third point coming within
    epsilon + skin/2 of them fails the check and forces a rebuild that lists it."""
    x = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.5, 3.0, 0]])
    nb = EpsilonNeighbours(1.05, skin=0.2)
    nb.update(x)
    x2 = x.copy()
    x2[1, 0] += 0.099  # |u - u_mean| = 0.0495 for both: 0.099 <= skin, within the bound
    x2[2] += [0.0495, 0, 0]
    nb.update(x2)
    assert (nb.builds, nb.checks) == (1, 0)
    x2[1, 0] += 0.3  # the pair moves apart: bound fails, no pair within 1.15, list kept
    nb.update(x2)
    assert (nb.builds, nb.checks) == (1, 1)
    x2[2] = x2[0] + [0.0, 1.1, 0.0]  # within epsilon + skin/2 of point 0: not listed
    indptr, indices = nb.update(x2)
    assert nb.builds == 2
    assert 2 in indices[indptr[0]:indptr[1]]


def test_pair_count_kernel_matches_numpy_and_copies_nothing(no_array_copies):
    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 1e-2, (400, 3))
    indptr, indices = EpsilonNeighbours(1.5e-3, 0.5e-3).update(x)
    x = x + rng.normal(0.0, 0.2e-3, x.shape)
    failed = rng.random(400) < 0.2
    counts = np.empty(400, dtype=np.intc)
    with no_array_copies():
        _kernels.count_listed_pairs_within(x.T, failed.astype(np.intc), indptr, indices, 1.6e-3,
                                           counts)
    rows = np.repeat(np.arange(400), np.diff(indptr))
    close = np.linalg.norm(x[indices] - x[rows], axis=1) <= 1.6e-3
    expected = np.bincount(rows, weights=close & ~failed[rows] & ~failed[indices], minlength=400)
    assert np.array_equal(counts, expected.astype(int)) and counts.sum() > 0


def test_translating_stretching_body_keeps_its_list():
    """A body flying at high speed and stretching uniformly by 0.5 % a step: no pair closer than
    epsilon appears, so the list is never rebuilt, only checked, once the stretch between
    neighbours (not the flight, nor the stretch across the body) has used up the skin."""
    rng = np.random.default_rng(4)
    x = rng.uniform(0.0, 1e-2, (500, 3))
    nb = EpsilonNeighbours(1.2e-3, 0.4e-3)
    nb.update(x)
    for step in range(1, 30):
        y = x * (1 + 5e-3) ** step + [step * 1e-3, 0, 0]
        indptr, indices = nb.update(y)
        rows = np.repeat(np.arange(500), np.diff(indptr))
        listed = set(zip(rows.tolist(), indices.tolist()))
        close = np.argwhere(np.linalg.norm(y[:, None] - y[None], axis=2) <= 1.2e-3)
        assert all((p, q) in listed for p, q in close.tolist() if p != q)
    assert nb.builds == 1 and 0 < nb.checks < 10, (nb.builds, nb.checks)


# --- mass bookkeeping ---------------------------------------------------------------------------

def random_nodal_lists(m=300, n_nodes=120, seed=5, min_nodes=0):
    rng = np.random.default_rng(seed)
    counts = rng.integers(min_nodes, 6, m)
    indptr = np.zeros(m + 1, dtype=np.intc)
    indptr[1:] = np.cumsum(counts)
    indices = rng.integers(0, n_nodes, indptr[-1]).astype(np.intc)
    return indptr, indices, rng


def test_discarded_points_match_definition():
    indptr, indices, rng = random_nodal_lists()
    failed = rng.random(len(indptr) - 1) < 0.7
    discarded = discarded_points(indptr, indices, failed)
    assert np.array_equal(discarded, ref.discarded_points(indptr, indices, failed))
    assert 0 < discarded.sum() < failed.sum()
    for threads in (1, 3):  # whatever the number of threads
        with using_threads(threads):
            assert np.array_equal(discarded_points(indptr, indices, failed), discarded)
    # A failed point with an empty neighbourhood has no node at all: it is discarded.
    assert np.all(discarded[failed & (np.diff(indptr) == 0)])
    # the live nodes given (as the solver counts them) give the same set
    live = np.zeros(120, dtype=np.intc)
    live[np.unique(indices[np.repeat(~failed, np.diff(indptr))])] = 1
    assert np.array_equal(unconnected_failed(indptr, indices, failed, None, None, 120, live=live),
                          discarded)
    # with a function that combines them (a distributed run's ranks): the live nodes given,
    # as they were given, and those of a pass of its own, alike
    for given in (live.copy(), None):
        combined = []
        assert np.array_equal(unconnected_failed(indptr, indices, failed, None, None, 120,
                                                 lambda x: combined.append(x.copy()),
                                                 live=given), discarded)
        assert np.array_equal(combined[0], live)
    with pytest.raises(ValueError, match="120 np.intc"):
        unconnected_failed(indptr, indices, failed, None, None, 120, live=live.astype(np.int64))


def test_mass_is_conserved_through_erosion_and_discarding():
    """Each point is intact, failed-and-connected, or discarded (exactly one), at every step; the
    nodal mass (partition of unity) carries intact + failed-connected mass, discarded is booked."""
    indptr, indices, rng = random_nodal_lists(400, 150, seed=9, min_nodes=1)
    m = len(indptr) - 1
    mass = rng.uniform(1.0, 2.0, m)
    shape = rng.uniform(0.1, 1.0, len(indices))  # max-ent values: positive, sum to 1 per point
    shape /= np.repeat(np.add.reduceat(shape, indptr[:-1]), np.diff(indptr))
    failed = np.zeros(m, bool)
    discarded = np.zeros(m, bool)
    total = mass.sum()
    for _ in range(8):
        failed |= rng.random(m) < 0.15
        discarded = discarded_points(indptr, indices, failed, discarded)
        classes = (~failed).astype(int) + (failed & ~discarded) + discarded
        assert np.all(classes == 1)
        budget = mass_budget(mass, failed, discarded)
        assert math.isclose(sum(budget.values()), total, rel_tol=1e-15)
        on_nodes = ~discarded
        rows = np.repeat(np.arange(m), np.diff(indptr))
        nodal_mass = np.bincount(indices, weights=(shape * mass[rows]) * on_nodes[rows])
        assert math.isclose(nodal_mass.sum() + budget["discarded"], total, rel_tol=1e-13)
    assert budget["discarded"] > 0 and budget["failed"] > 0


def test_discarding_is_final():
    indptr = np.array([0, 1, 2], dtype=np.intc)
    indices = np.array([0, 0], dtype=np.intc)  # both points on node 0
    failed = np.array([True, False])
    first = np.array([True, False])  # point 0 was discarded earlier (node 0 was dead then)
    assert not discarded_points(indptr, indices, failed)[0]  # now connected through point 1
    assert discarded_points(indptr, indices, failed, first)[0]
    with pytest.raises(ValueError, match="previously_discarded"):
        discarded_points(indptr, indices, failed, np.array([False, True]))


# --- the constant C against the LEFM crack-tip field (docs/eigenerosion.md) ---------------------

def mode_one_energy_density(x, K, E, nu):
    """Plane-strain mode-I near-tip strain-energy density (front along x_3, crack on x_1 < 0)."""
    r = np.hypot(x[:, 0], x[:, 1])
    t = np.arctan2(x[:, 1], x[:, 0])
    a = K / np.sqrt(2 * np.pi * r) * np.cos(t / 2)
    s, s3 = np.sin(t / 2), np.sin(3 * t / 2)
    sxx, syy, sxy = a * (1 - s * s3), a * (1 + s * s3), a * s * np.cos(3 * t / 2)
    szz = nu * (sxx + syy)
    return ((sxx**2 + syy**2 + szz**2 - 2 * nu * (sxx * syy + syy * szz + szz * sxx)) / (2 * E)
            + (1 + nu) / E * sxy**2)


def test_tip_ball_average_matches_lefm_only_with_the_continuum_constant():
    """With h << eps, the ball at a crack front averages the singular field: eq. (3) returns
    G = K^2 (1 - nu^2)/E with C = 64 (1 - nu) / (3 (5 - 8 nu)) (5.74 at nu = 0.3), not with 4/3."""
    E_, nu, K, h, n = 193e9, 0.3, 50e6, 1e-4, 16
    eps = n * h
    axis = (np.arange(-n - 1, n + 1) + 0.5) * h  # the front line x_1 = x_2 = 0 holds no point
    z = np.arange(-n - 1, n + 2) * h
    grid = np.stack(np.meshgrid(axis, axis, z, indexing="ij"), axis=-1).reshape(-1, 3)
    x = np.ascontiguousarray(np.concatenate([np.zeros((1, 3)), grid]))  # p on the front
    # p's own cell (measure h^3) is negligible in a ball of ~17,000 points: W_p = 0.
    w = np.concatenate([[0.0], mode_one_energy_density(grid, K, E_, nu)])
    c_lefm = 64 * (1 - nu) / (3 * (5 - 8 * nu))
    indptr = np.full(len(x) + 1, len(x) - 1, dtype=np.intc)  # only p has candidates: all
    indptr[0] = 0
    indices = np.arange(1, len(x), dtype=np.intc)
    g = energy_release_rate(x, np.ones(len(x)), w, np.zeros(len(x), bool), indptr, indices,
                            c_lefm, eps)[0]
    g_griffith = K**2 * (1 - nu**2) / E_
    assert abs(g / g_griffith - 1) < 0.05
    assert g * (4.0 / 3.0) / c_lefm < 0.3 * g_griffith   # the geometric constant 4/3


# --- evaluation only where G can reach G_c --------------------------------------------------

def random_cloud_criterion(seed, m):
    """A generator, m points in a 1-cm cube with masses around 1e-5 kg, the criterion
    (eps = 1.5 mm) and its level W* = G_c / (C eps)."""
    rng = np.random.default_rng(seed)
    x = np.ascontiguousarray(rng.uniform(0.0, 1e-2, (m, 3)))
    mass = rng.uniform(0.5, 1.5, m) * 1e-5
    crit = Eigenerosion(G_C, epsilon=1.5e-3)
    return rng, x, mass, crit, G_C / (crit.C * crit.epsilon)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), hot_radius=st.floats(0.0, 5e-3),
       failed_fraction=st.floats(0.0, 0.5))
def test_the_points_within_reach_fail_exactly_as_the_full_evaluation(seed, hot_radius,
                                                                     failed_fraction):
    """Eigenerosion.update evaluates G only within epsilon of a point with W >= G_c / (C eps)
    (``within_reach``); on random clouds whose W lie around that level (above it in a ball of
    ``hot_radius``, where balls reach G_c, below it around; some exactly at it, some one ulp
    below) it fails exactly the points that the evaluation of every point fails, with bitwise
    the same G where it evaluates, and G_c out of reach everywhere else."""
    rng, x, mass, crit, w_star = random_cloud_criterion(seed, 400)
    m = len(x)
    w = w_star * rng.uniform(0.5, 0.999, m)
    hot = np.linalg.norm(x - 5e-3, axis=1) < hot_radius
    w[hot] = w_star * rng.uniform(0.9, 1.5, hot.sum())
    w[rng.random(m) < 0.05] = w_star
    w[rng.random(m) < 0.05] = np.nextafter(w_star, 0.0)
    failed = rng.random(m) < failed_fraction
    mp = MaterialPoints.undeformed(x, mass / RHO, RHO, 1e-3)
    mp.mass[:] = mass  # exact masses, not density x volume
    mp.energy_density[:] = np.where(failed, 0.0, w)
    mp.failed[:] = failed
    newly = crit.update(mp)
    g_near, evaluated = crit.last_energy_release_rate, crit.last_evaluated
    g_all = crit.energy_release_rate(mp.x, mp.mass, mp.energy_density, mp.failed)
    assert np.array_equal(newly, np.flatnonzero(~failed & (g_all >= G_C)))
    assert np.array_equal(g_near[evaluated], g_all[evaluated])
    assert np.all(g_all[~evaluated & ~failed] < G_C) and not g_near[~evaluated].any()
    assert not evaluated[failed].any()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), hot_radius=st.floats(0.0, 5e-3),
       failed_fraction=st.floats(0.0, 0.5), ranks=st.integers(2, 4))
def test_the_ranks_owned_rows_fail_the_points_of_one_process(seed, hot_radius, failed_fraction,
                                                              ranks):
    """A distributed run's ranks each hold the epsilon-list rows of their own points and
    evaluate G there (``update(owned=...)``): every rank's list rows are the whole list's, the
    others empty; its points within reach are the whole set's among its own; and the ranks'
    failures together are those of one process, with bitwise the same G, over two steps (the
    second on the kept lists)."""
    rng, x, mass, crit, w_star = random_cloud_criterion(seed, 400)
    m = len(x)
    part = rng.integers(0, ranks, m)
    failed = rng.random(m) < failed_fraction
    rank_criteria = [Eigenerosion(G_C, epsilon=1.5e-3) for _ in range(ranks)]
    for step in range(2):
        w = w_star * rng.uniform(0.5, 0.999, m)
        hot = np.linalg.norm(x - 5e-3, axis=1) < hot_radius
        w[hot] = w_star * rng.uniform(0.9, 1.5, hot.sum())
        w[rng.random(m) < 0.05] = w_star
        mp = MaterialPoints.undeformed(x, mass / RHO, RHO, 1e-3)
        mp.mass[:] = mass
        mp.energy_density[:] = np.where(failed, 0.0, w)
        mp.failed[:] = failed
        whole = crit.update(mp)
        g_whole = crit.last_energy_release_rate
        full_list = crit.neighbours.indptr, crit.neighbours.indices
        reach = within_reach(mp.energy_density, failed, *full_list, w_star)
        together = []
        for r, rank_crit in enumerate(rank_criteria):
            owned = part == r
            together.append(rank_crit.update(mp, owned=owned))
            assert np.all(owned[together[-1]])
            indptr, indices = rank_crit.neighbours.indptr, rank_crit.neighbours.indices
            for p in range(m):  # both lists made on the first step, and kept
                row = indices[indptr[p]:indptr[p + 1]]
                full = full_list[1][full_list[0][p]:full_list[0][p + 1]]
                assert np.array_equal(row, full if owned[p] else [])
            mine = within_reach(mp.energy_density, failed, indptr, indices, w_star, owned)
            assert np.array_equal(mine, reach[owned[reach]])
            # the rows that list another rank's point, kept with the list and the rows
            others = rank_crit.neighbours.rows_listing_others(owned)
            assert others is rank_crit.neighbours.rows_listing_others(owned)
            twin = [owned[p] and bool(np.any(~owned[indices[indptr[p]:indptr[p + 1]]]))
                    for p in range(m)]
            assert np.array_equal(others.astype(bool), twin)
            assert np.array_equal(within_reach(mp.energy_density, failed, indptr, indices,
                                               w_star, owned, others), mine)
            evaluated = rank_crit.last_evaluated
            assert np.array_equal(rank_crit.last_energy_release_rate[evaluated],
                                  g_whole[evaluated])
        assert np.array_equal(np.sort(np.concatenate(together)), whole)
        failed = failed.copy()
        failed[whole] = True


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_a_list_kept_by_the_bound_at_the_needed_points_fails_as_a_fresh_list(seed):
    """The epsilon-list's bound is taken only at the points within reach (the hot points and
    their candidates): on a cloud whose far corner (x < 2 mm) jiggles by up to a skin per step,
    so that rows there go stale while the list is kept, and after five steps the rest by up to
    half a skin (so that the needed rows go stale too), every step fails exactly the points
    that a freshly built list fails, with bitwise the same G where it evaluates; and the list
    was kept at least once while some row, not a needed one, lacked a pair."""
    rng, x, mass, crit, w_star = random_cloud_criterion(seed, 500)
    m = len(x)
    corner = x[:, 0] < 2e-3
    skin = crit.neighbours.skin
    rest = [0.0] * 5 + [0.5] * 5  # the jiggle of the other points [skin], step by step
    stale_kept = 0
    failed = np.zeros(m, dtype=bool)
    for step in range(10):
        w = w_star * rng.uniform(0.5, 0.999, m)
        hot = np.linalg.norm(x - [7.5e-3, 5e-3, 5e-3], axis=1) < 1.5e-3
        w[hot] = w_star * rng.uniform(0.9, 1.3, hot.sum())
        mp = MaterialPoints.undeformed(x, mass / RHO, RHO, 1e-3)
        mp.mass[:] = mass
        mp.energy_density[:] = np.where(failed, 0.0, w)
        mp.failed[:] = failed
        builds = crit.neighbours.builds
        newly = crit.update(mp)
        fresh = Eigenerosion(G_C, epsilon=1.5e-3)
        g_all = fresh.energy_release_rate(mp.x, mp.mass, mp.energy_density, mp.failed)
        assert np.array_equal(newly, np.flatnonzero(~failed & (g_all >= G_C)))
        evaluated = crit.last_evaluated
        assert np.array_equal(crit.last_energy_release_rate[evaluated], g_all[evaluated])
        assert np.all(g_all[~evaluated & ~failed] < G_C)
        if (step and crit.neighbours.builds == builds
                and not crit.neighbours._complete(x, ~failed, crit.epsilon)):
            stale_kept += 1
        failed = failed | np.isin(np.arange(m), newly)
        x = x.copy()
        x += rng.uniform(-1.0, 1.0, (m, 3)) * np.where(corner, 1.0, rest[step])[:, None] * skin
    assert stale_kept > 0


def test_the_bound_covers_the_candidates_of_the_hot_points_not_only_them():
    """A hot point h, a point q within epsilon of it, and a point r that comes from beyond
    q's list (1.4 eps) to 0.9 eps of q while staying out of h's ball, and out of the 27 cells
    of side eps around h that the local bound at h looks at (a far static point s anchors the
    cells): h's row stays complete, q's does not; the bound at q (a candidate of h, so within
    reach) sees it, and q's G counts r as a fresh list does."""
    eps = 1.0e-3
    crit = Eigenerosion(G_C, epsilon=eps)  # skin 0.3 eps
    w_star = G_C / (crit.C * eps)
    h, q, s = [0.0, 0.0, 0.0], [0.95 * eps, 0.0, 0.0], [-0.5 * eps, 5 * eps, 5 * eps]
    x0 = np.array([h, q, [2.35 * eps, 0.0, 0.0], s])
    x1 = np.array([h, q, [1.85 * eps, 0.0, 0.0], s])  # cells (x): h 1, q 2, r 3
    assert np.linalg.norm(x1[2] - x1[0]) > eps and np.linalg.norm(x0[2] - x0[1]) > 1.3 * eps
    states = []
    for x in (x0, x1):
        mp = MaterialPoints.undeformed(x, np.full(4, 1e-9), RHO, 1e-3)
        mp.energy_density[:] = [1.2 * w_star, 0.5 * w_star, 0.1 * w_star, 0.0]
        states.append(mp)
    crit.update(states[0])
    crit.update(states[1])
    mp = states[1]
    fresh = Eigenerosion(G_C, epsilon=eps).energy_release_rate(mp.x, mp.mass,
                                                                mp.energy_density, mp.failed)
    assert crit.last_evaluated[1]
    assert crit.last_energy_release_rate[1] == fresh[1]
    without_r = Eigenerosion(G_C, epsilon=eps).energy_release_rate(
        mp.x[[0, 1, 3]], mp.mass[[0, 1, 3]], mp.energy_density[[0, 1, 3]], mp.failed[[0, 1, 3]])
    assert fresh[1] != without_r[1]  # r counts


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # checked per example
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 60), threads=st.integers(1, 2))
def test_rows_listing_flagged_points_match_their_loop_definition(seed, m, threads,
                                                                 no_array_copies):
    """The kernel of ``within_reach`` on a rank's rows (fortran/erosion.f90) against its numpy
    twin: random CSR rows (some empty), flags and row masks."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(0, 8, m) * (rng.random(m) < 0.8)
    indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.intc)
    indices = rng.integers(0, m, max(int(indptr[-1]), 1)).astype(np.intc)
    flagged = (rng.random(m) < 0.2).astype(np.intc)
    rows = (rng.random(m) < 0.6).astype(np.intc)
    holding = np.full(m, 7, dtype=np.intc)
    with no_array_copies(), using_threads(threads):
        _kernels.rows_listing_flagged(indptr, indices, flagged, rows, holding)
    np.testing.assert_array_equal(holding, ref.rows_listing_flagged(indptr, indices, flagged,
                                                                    rows))

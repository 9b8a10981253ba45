"""Local max-ent shape functions (pyotm.maxent, fortran/maxent.f90): consistency identities,
derivatives, the boundary (Kronecker-delta) property, the numpy twin, warm starts and errors."""

import numpy as np
import pytest

from pyotm import maxent
from reference_maxent import reference_point, reference_shape_functions

H = 1.0e-3  # nodal spacing [m]


def lattice(n, h=H):
    g = np.arange(n) * h
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def row_sums(sf, per_entry):
    """sum over the nodes of each point of ``per_entry`` ((nnz,) or (nnz, k))."""
    rows = np.repeat(np.arange(len(sf.indptr) - 1), np.diff(sf.indptr))
    per_entry = per_entry.reshape(len(rows), -1)
    return np.stack([np.bincount(rows, per_entry[:, j], minlength=len(sf.indptr) - 1)
                     for j in range(per_entry.shape[1])], axis=1)


@pytest.fixture(scope="module")
def jittered():
    """Irregular nodes (a lattice with +-0.2 h jitter) and interior points, variable spacing."""
    rng = np.random.default_rng(7)
    nodes = lattice(8) + rng.uniform(-0.2, 0.2, (8**3, 3)) * H
    points = rng.uniform(2.0, 5.0, (200, 3)) * H
    spacing = rng.uniform(1.0, 1.3, 200) * H
    return nodes, points, spacing, maxent.shape_functions(nodes, points, spacing)


def test_output_layout(jittered):
    nodes, points, _, sf = jittered
    m, nnz = len(points), len(sf.indices)
    assert sf.indptr.dtype == np.intc and sf.indptr.shape == (m + 1,) and sf.indptr[0] == 0
    assert sf.indices.dtype == np.intc and sf.indptr[-1] == nnz
    assert sf.values.shape == (nnz,) and sf.gradients.shape == (nnz, 3)
    assert sf.lam.shape == (m, 3) and sf.iterations.shape == (m,)
    assert sf.indices.min() >= 0 and sf.indices.max() < len(nodes)


def test_partition_of_unity(jittered):
    *_, sf = jittered
    np.testing.assert_allclose(row_sums(sf, sf.values)[:, 0], 1.0, rtol=0, atol=1e-14)


def test_linear_reproduction(jittered):
    nodes, points, _, sf = jittered
    x = row_sums(sf, sf.values[:, None] * nodes[sf.indices])
    np.testing.assert_allclose(x, points, rtol=0, atol=1e-12 * H)


def test_gradients_sum_to_zero(jittered):
    *_, sf = jittered
    np.testing.assert_allclose(row_sums(sf, sf.gradients), 0.0, rtol=0, atol=1e-12 / H)


def test_gradient_of_linear_field_is_identity(jittered):
    nodes, points, _, sf = jittered
    outer = nodes[sf.indices][:, :, None] * sf.gradients[:, None, :]  # x_a (x) grad N_a
    identity = row_sums(sf, outer).reshape(-1, 3, 3)
    np.testing.assert_allclose(identity, np.broadcast_to(np.eye(3), identity.shape), rtol=0,
                               atol=1e-12)


def test_positivity(jittered):
    *_, sf = jittered
    assert (sf.values > 0.0).all() and (sf.values < 1.0).all()


def test_gradients_match_finite_differences(jittered):
    """Fourth-order central differences of N (same nodes, same beta) with step eps = 1e-3 h:
    truncation ~eps^4 and the Newton tolerance / eps bound the difference (measured 2e-11)."""
    nodes, points, spacing, _ = jittered
    points, spacing = points[:20], spacing[:20]
    # A fixed node set: the rows of the tol0 = 1e-6 support, evaluated with a cut-off so wide
    # (tol0 = 1e-12) that no node of a row leaves the support when the point moves by 2e-3 h.
    nb = maxent.ball_neighbours(nodes, points, maxent.support_radius(spacing))
    sf = maxent.shape_functions(nodes, points, spacing, tol0=1e-12, neighbours=nb)
    fd = np.empty_like(sf.gradients)
    for i in range(3):
        eps = np.zeros(3)
        eps[i] = 1e-3 * H
        n = {s: maxent.shape_functions(nodes, points + s * eps, spacing, tol0=1e-12,
                                       neighbours=nb).values
             for s in (-2, -1, 1, 2)}
        fd[:, i] = (8 * (n[1] - n[-1]) - (n[2] - n[-2])) / (12 * eps[i])
    scale = np.abs(sf.gradients).max()
    np.testing.assert_allclose(fd, sf.gradients, rtol=0, atol=1e-9 * scale)


def test_matches_numpy_reference(jittered):
    nodes, points, spacing, sf = jittered
    indptr, indices, values, gradients, lam, _ = reference_shape_functions(nodes, points, spacing)
    np.testing.assert_array_equal(sf.indptr, indptr)
    np.testing.assert_array_equal(sf.indices, indices)
    np.testing.assert_allclose(sf.values, values, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sf.gradients, gradients, rtol=0, atol=1e-11 / H)
    np.testing.assert_allclose(sf.lam, lam, rtol=0, atol=1e-10 / H)


def test_rigid_motion_invariance(jittered):
    """N_a is unchanged and grad N_a rotates under a rotation Q and translation c of everything."""
    nodes, points, spacing, sf = jittered
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))
    c = np.array([0.3, -0.2, 0.7])
    moved = maxent.shape_functions(nodes @ q.T + c, points @ q.T + c, spacing,
                                   neighbours=(sf.indptr, sf.indices))
    np.testing.assert_allclose(moved.values, sf.values, rtol=0, atol=1e-13)
    np.testing.assert_allclose(moved.gradients, sf.gradients @ q.T, rtol=0, atol=1e-11 / H)


# --- Boundary: the Kronecker-delta property -----------------------------------------------
# The nodes fill the cube [0, 5h]^3. On the boundary of the convex hull the constraint
# sum_a N_a (x - x_a) = 0 with N_a >= 0 forces N_a = 0 for every node off the face (edge, vertex)
# containing x, so the shape functions there are the max-ent functions of the face's (edge's)
# nodes alone (Arroyo & Ortiz 2006, section 3), and N = 1 at a vertex: the interpolation on
# the boundary depends on the boundary nodes only. Numerically the off-face mass is bounded by
# |r| <= 1e-13 (its distance to the face is >= h), and the face functions are compared with
# the 2-D (1-D) twin computed from the face (edge) nodes only.

CUBE = lattice(6)


def _row(sf, p):
    s = slice(sf.indptr[p], sf.indptr[p + 1])
    return sf.indices[s], sf.values[s], sf.gradients[s]


def test_vertex_gets_kronecker_delta():
    corners = np.array([[0, 0, 0], [5, 5, 5], [5, 0, 5]]) * H
    sf = maxent.shape_functions(CUBE, corners, H)
    for p, corner in enumerate(corners):
        idx, val, _ = _row(sf, p)
        at = np.flatnonzero(np.all(CUBE[idx] == corner, axis=1))
        assert len(at) == 1
        assert abs(val[at[0]] - 1.0) < 1e-12
        assert np.delete(val, at[0]).sum() < 1e-12


@pytest.mark.parametrize("point, fixed", [((1.3, 2.1, 0.0), (2,)), ((2.5, 2.5, 5.0), (2,)),
                                          ((5.0, 0.7, 3.6), (0,)), ((1.4, 0.0, 0.0), (1, 2)),
                                          ((5.0, 2.35, 5.0), (0, 2))])
def test_face_and_edge_reduce_to_lower_dimensional_maxent(point, fixed):
    x = np.array([point]) * H
    sf = maxent.shape_functions(CUBE, x, H)
    idx, val, grad = _row(sf, 0)
    on = np.all(CUBE[idx][:, fixed] == x[0, fixed], axis=1)
    assert val[~on].sum() < 1e-12
    free = [i for i in range(3) if i not in fixed]
    n_low, grad_low, _, _ = reference_point(CUBE[idx][on][:, free], x[0, free], H, 1.8)
    np.testing.assert_allclose(val[on], n_low, rtol=0, atol=1e-12)
    # Tangential derivatives of the face (edge) functions are those of the lower-dimensional ones.
    np.testing.assert_allclose(grad[on][:, free], grad_low, rtol=0, atol=1e-11 / H)


def test_boundary_values_are_rotation_invariant():
    """A rotated, shifted cube gives the same face values: the result is not an artefact of the
    face being a coordinate plane (where the off-face coordinates are exact)."""
    x = np.array([[1.3, 2.1, 0.0], [1.4, 0.0, 0.0], [0.0, 0.0, 0.0]]) * H
    q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    c = np.array([0.3, -0.2, 0.7]) * H
    ref = maxent.shape_functions(CUBE, x, H)
    moved = maxent.shape_functions(CUBE @ q.T + c, x @ q.T + c, H,
                                   neighbours=(ref.indptr, ref.indices))
    np.testing.assert_allclose(moved.values, ref.values, rtol=0, atol=1e-12)


# --- Neighbour lists, warm start, threads, copies ------------------------------------------

def test_a_verlet_superset_gives_bitwise_the_exact_support_result(jittered):
    """Candidates beyond the support radius get N = 0 and grad N = 0, and the nodes within it
    get bitwise the values of the exact-support call: the result does not depend on the skin."""
    nodes, points, spacing, sf = jittered
    wide = maxent.ball_neighbours(nodes, points, 1.3 * maxent.support_radius(spacing))
    sup = maxent.shape_functions(nodes, points, spacing, neighbours=wide)
    exact = maxent.shape_functions(nodes, points, spacing)
    assert len(sup.indices) > len(exact.indices)
    for p in range(len(points)):
        idx, val, grad = _row(sup, p)
        eidx, eval_, egrad = _row(exact, p)
        inside = np.isin(idx, eidx)
        assert np.array_equal(idx[inside], eidx)
        assert np.array_equal(val[inside], eval_) and np.array_equal(grad[inside], egrad)
        assert not np.any(val[~inside]) and not np.any(grad[~inside])


def test_warm_start_saves_newton_iterations(jittered):
    nodes, points, spacing, _ = jittered
    # Interior points and points near a face of the node block (large multipliers).
    near_face = points.copy()
    near_face[:, 2] = np.linspace(0.01, 0.2, len(points)) * H
    x = np.vstack([points, near_face])
    h = np.concatenate([spacing, spacing])
    nodes = lattice(8)
    first = maxent.shape_functions(nodes, x, h)
    moved = x + 1e-3 * H * np.array([1.0, -0.5, 0.25])
    cold = maxent.shape_functions(nodes, moved, h)
    warm = maxent.shape_functions(nodes, moved, h, lam0=first.lam)
    assert warm.iterations.sum() < 0.75 * cold.iterations.sum()
    assert (warm.iterations <= cold.iterations).all()
    np.testing.assert_allclose(warm.values, cold.values, rtol=0, atol=1e-12)
    np.testing.assert_allclose(warm.gradients, cold.gradients, rtol=0, atol=1e-10 / H)


def test_a_start_that_fails_is_retried_from_lam_retry(jittered):
    """A warm start far off (lambda h = 1e4: Newton's capped steps cannot come back in
    MAX_ITERATIONS) fails at every point; with ``lam_retry`` Newton starts again from there and
    converges to the same functions, and ``iterations`` counts both tries."""
    nodes, points, spacing, sf = jittered
    neighbours = (sf.indptr, sf.indices)
    far = np.tile([1e4 / H, -1e4 / H, 1e4 / H], (len(points), 1))
    lost = maxent.shape_functions(nodes, points, spacing, neighbours=neighbours, lam0=far,
                                  strict=False)
    assert np.isin(lost.status, (1, 2)).all()
    retried = maxent.shape_functions(nodes, points, spacing, neighbours=neighbours, lam0=far,
                                     lam_retry=np.zeros_like(far))
    assert (retried.status == 0).all()
    assert (retried.iterations > sf.iterations).all()
    np.testing.assert_allclose(retried.values, sf.values, rtol=0, atol=1e-12)
    np.testing.assert_allclose(retried.gradients, sf.gradients, rtol=0, atol=1e-10 / H)
    with pytest.raises(ValueError, match="lam_retry must have shape"):
        maxent.shape_functions(nodes, points, spacing, lam_retry=far[:-1])
    with pytest.raises(ValueError, match="lam_retry must be finite"):
        maxent.shape_functions(nodes, points, spacing, lam_retry=np.full_like(far, np.nan))


@pytest.mark.parametrize("weights", [[1.0], [2.0, -1.0], [3.0, -3.0, 1.0],
                                     [4.1, -6.3, 4.2, -1.0]])
def test_the_warm_start_kernel_is_its_numpy_twin(weights, no_array_copies):
    """_kernels.maxent_extrapolate (the solver's warm start, one pass per point) against numpy:
    lam0 = w_0 lam_last + sum_i w_(i+1) lam_past[:, i] in that order, lam_last at the kept
    points, and the history moved on one place with lam_last first; bitwise."""
    from pyotm import _kernels
    rng = np.random.default_rng(3)
    m = 257
    last = rng.normal(size=(m, 3))
    past = rng.normal(size=(m, 3, 3))
    keep = rng.random(m) < 0.2
    weights = np.array(weights)
    twin = np.multiply(last, weights[0])
    for i, weight in enumerate(weights[1:]):
        twin += weight * past[:, i]
    np.copyto(twin, last, where=keep[:, None])
    twin_past = np.concatenate([last[:, None], past[:, :-1]], axis=1)
    lam0 = np.full((m, 3), np.nan)
    with no_array_copies():
        _kernels.maxent_extrapolate(last.T, weights, keep.astype(np.intc), past.T, lam0.T)
    assert np.array_equal(lam0, twin)
    assert np.array_equal(past, twin_past)


def test_threads_give_identical_results(jittered):
    nodes, points, spacing, _ = jittered
    one = maxent.shape_functions(nodes, points, spacing, threads=1)
    two = maxent.shape_functions(nodes, points, spacing, threads=2)
    for name in ("indptr", "indices", "values", "gradients", "lam", "iterations"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))


def test_no_array_copies(jittered, no_array_copies):
    nodes, points, spacing, sf = jittered
    with no_array_copies():
        maxent.shape_functions(nodes, points, spacing, neighbours=(sf.indptr, sf.indices),
                               lam0=sf.lam)
        maxent.shape_functions(nodes, points, 1.1 * H)


# --- Bad input ---------------------------------------------------------------------------

NODES = lattice(5)
POINTS = np.array([[2.0, 2.1, 1.9], [1.5, 2.5, 2.2]]) * H


def _with(array, index, value):
    array = array.copy()
    array[index] = value
    return array


@pytest.mark.parametrize("kwargs, match", [
    (dict(nodes=_with(NODES, (3, 1), np.nan)), "nodes"),
    (dict(points=_with(POINTS, (1, 0), np.inf)), "points"),
    (dict(nodes=NODES[:, :2]), "nodes"),
    (dict(points=POINTS.ravel()), "points"),
    (dict(spacing=0.0), "spacing"),
    (dict(spacing=np.array([H, -H])), r"spacing\[1\]"),
    (dict(spacing=np.array([H, H, H])), "spacing"),
    (dict(spacing=np.nan), "spacing"),
    (dict(gamma=0.0), "gamma"),
    (dict(gamma=-1.8), "gamma"),
    (dict(tol0=0.0), "tol0"),
    (dict(tol0=1.0), "tol0"),
    (dict(lam0=np.zeros((3, 3))), "lam0"),
    (dict(lam0=np.full((2, 3), np.nan)), "lam0"),
    (dict(neighbours=(np.array([0, 5]), np.arange(5))), "neighbours"),
    (dict(neighbours=(np.array([0, 5, 10]), np.arange(200, 210))), "neighbours"),
    (dict(neighbours=(np.array([0, 5, 10]), np.arange(-1, 9))),
     r"indices must lie in \[0, \d+\), got \[-1, 8\]"),
    (dict(neighbours=(np.array([0, 5, 4]), np.arange(5))), "neighbours"),
    (dict(neighbours=(np.array([0, 5, 8]), np.arange(8))), "point 1 has 3 neighbours"),
    (dict(points=np.array([[2.0, 2.0, 2.0], [50.0, 2.0, 2.0]]) * H), "point 1 has 0"),
    (dict(points=np.array([[2.0, 2.0, 2.0], [2.0, 2.0, -0.3]]) * H), "point 1 .*convex hull"),
    (dict(points=np.array([[2.0, 2.0, 2.0], [4.0, 4.3, 4.0]]) * H), "point 1 .*convex hull"),
])
def test_bad_input_raises(kwargs, match):
    args = dict(nodes=NODES, points=POINTS, spacing=H)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        maxent.shape_functions(**args)


def test_coplanar_neighbours_raise():
    plane = lattice(6)[lattice(6)[:, 2] == 0.0]
    with pytest.raises(ValueError, match="point 0 .*coplanar"):
        maxent.shape_functions(plane, np.array([[2.2, 2.7, 0.0]]) * H, H)


@pytest.mark.parametrize("threads", [0, -1, 1.5])
def test_bad_threads_raise(threads):
    with pytest.raises(ValueError, match="threads"):
        maxent.shape_functions(NODES, POINTS, H, threads=threads)


def test_skipped_points_get_rows_of_zeros_and_others_are_unchanged(jittered):
    nodes, points, spacing, sf = jittered
    skip = np.zeros(len(points), dtype=bool)
    skip[::3] = True
    part = maxent.shape_functions(nodes, points, spacing, skip=skip)
    rows = np.repeat(skip, np.diff(part.indptr))
    assert not np.any(part.values[rows]) and not np.any(part.gradients[rows])
    assert np.array_equal(part.values[~rows], sf.values[~rows])
    assert np.array_equal(part.gradients[~rows], sf.gradients[~rows])
    assert not np.any(part.iterations[skip]) and not np.any(part.status)
    with pytest.raises(ValueError, match="skip"):
        maxent.shape_functions(nodes, points, spacing, skip=skip[:-1])


# --- Deformed supports: distances measured through a metric T_p ---------------------------

#: a deformation with a rotation, a shear and stretches 2.0 / 0.3 / 1.1
DEFORMATION = (np.linalg.qr(np.random.default_rng(11).normal(size=(3, 3)))[0]
               @ np.diag([2.0, 0.3, 1.1]) @ np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.0]]))


def _metrics(t, m):
    return np.ascontiguousarray(np.broadcast_to(t, (m, 3, 3)))


def test_identity_metric_is_bitwise_the_isotropic_result(jittered):
    nodes, points, spacing, sf = jittered
    same = maxent.shape_functions(nodes, points, spacing, metric=_metrics(np.eye(3), len(points)))
    for name in ("indptr", "indices", "values", "gradients", "lam", "iterations"):
        np.testing.assert_array_equal(getattr(same, name), getattr(sf, name))


def test_metric_of_an_affine_deformation_pushes_the_reference_functions_forward(jittered):
    """Nodes and points mapped by F, distances measured through T = F^-1: N_a are the reference
    ones and grad N_a = F^-T grad_X N_a (the identity the solver's "deformed" supports use)."""
    nodes, points, spacing, sf = jittered
    f = DEFORMATION
    moved = maxent.shape_functions(nodes @ f.T, points @ f.T, spacing,
                                   neighbours=(sf.indptr, sf.indices),
                                   metric=_metrics(np.linalg.inv(f), len(points)))
    np.testing.assert_array_equal(np.flatnonzero(moved.values), np.flatnonzero(sf.values))
    np.testing.assert_allclose(moved.values, sf.values, rtol=0, atol=1e-13)
    np.testing.assert_allclose(moved.gradients, sf.gradients @ np.linalg.inv(f), rtol=0,
                               atol=1e-11 / H)


@pytest.fixture(scope="module")
def with_metric(jittered):
    """The jittered points with a different metric each: T = Q1 diag(s) Q2, s in [1, 1.8]."""
    nodes, points, spacing, _ = jittered
    rng = np.random.default_rng(5)
    q1, q2 = (np.linalg.qr(rng.normal(size=(len(points), 3, 3)))[0] for _ in range(2))
    metric = np.ascontiguousarray(q1 * rng.uniform(1.0, 1.8, (len(points), 1, 3)) @ q2)
    wide = maxent.ball_neighbours(nodes, points, 4.0 * maxent.support_radius(spacing))
    return metric, wide, maxent.shape_functions(nodes, points, spacing, neighbours=wide,
                                                metric=metric)


def test_metric_keeps_the_consistency_identities(jittered, with_metric):
    nodes, points, _, _ = jittered
    *_, sf = with_metric
    np.testing.assert_allclose(row_sums(sf, sf.values)[:, 0], 1.0, rtol=0, atol=1e-14)
    x = row_sums(sf, sf.values[:, None] * nodes[sf.indices])
    np.testing.assert_allclose(x, points, rtol=0, atol=1e-12 * H)
    outer = row_sums(sf, nodes[sf.indices][:, :, None] * sf.gradients[:, None, :])
    np.testing.assert_allclose(outer.reshape(-1, 3, 3), np.broadcast_to(np.eye(3), (len(x), 3, 3)),
                               rtol=0, atol=1e-12)


def test_metric_matches_numpy_reference(jittered, with_metric):
    nodes, points, spacing, _ = jittered
    metric, _, sf = with_metric
    indptr, indices, values, gradients, lam, _ = reference_shape_functions(
        nodes, points, spacing, metric=metric)
    kept = sf.values != 0.0  # the candidate list is wider than the support
    np.testing.assert_array_equal(np.diff(indptr),
                                  np.add.reduceat(kept, sf.indptr[:-1]).astype(int))
    np.testing.assert_array_equal(sf.indices[kept], indices)
    np.testing.assert_allclose(sf.values[kept], values, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sf.gradients[kept], gradients, rtol=0, atol=1e-11 / H)
    np.testing.assert_allclose(sf.lam, lam, rtol=0, atol=1e-10 / H)


def test_metric_gradients_match_finite_differences(jittered, with_metric):
    """As test_gradients_match_finite_differences, with each point's own metric held fixed and
    the step eps = 5e-4 h (the metric shortens the length scale by up to 1.8: truncation
    ~(1.8 eps)^4)."""
    nodes, points, spacing, _ = jittered
    metric, _, exact = with_metric
    points, spacing, metric = points[:20], spacing[:20], np.ascontiguousarray(metric[:20])
    # the nodes of the tol0 = 1e-6 supports, fixed (see test_gradients_match_finite_differences)
    kept = exact.values[:exact.indptr[20]] != 0.0
    indptr = np.concatenate([[0], np.cumsum(np.add.reduceat(kept, exact.indptr[:20]))])
    nb = (indptr.astype(np.intc), exact.indices[:exact.indptr[20]][kept])
    sf = maxent.shape_functions(nodes, points, spacing, tol0=1e-12, neighbours=nb, metric=metric)
    fd = np.empty_like(sf.gradients)
    for i in range(3):
        eps = np.zeros(3)
        eps[i] = 5e-4 * H
        n = {s: maxent.shape_functions(nodes, points + s * eps, spacing, tol0=1e-12,
                                       neighbours=nb, metric=metric).values
             for s in (-2, -1, 1, 2)}
        fd[:, i] = (8 * (n[1] - n[-1]) - (n[2] - n[-2])) / (12 * eps[i])
    np.testing.assert_allclose(fd, sf.gradients, rtol=0, atol=1e-9 * np.abs(sf.gradients).max())


def test_metric_makes_no_array_copies(jittered, with_metric, no_array_copies):
    nodes, points, spacing, _ = jittered
    metric, wide, sf = with_metric
    with no_array_copies():
        maxent.shape_functions(nodes, points, spacing, neighbours=wide, lam0=sf.lam,
                               metric=metric)


@pytest.mark.parametrize("metric", [np.zeros((2, 3, 3)).T, np.zeros((3, 3, 3)),
                                    np.zeros((2, 3, 3), dtype=np.float32),
                                    _with(np.zeros((2, 3, 3)), (1, 0, 2), np.nan)],
                         ids=["fortran-ordered", "wrong-length", "float32", "nan"])
def test_bad_metric_raises(metric):
    with pytest.raises(ValueError, match="metric"):
        maxent.shape_functions(NODES, POINTS, H, metric=metric)


# --- Compact rows ---------------------------------------------------------------------------

def assert_compact_equals_full(compact, full, capacity):
    """Row p of ``compact`` holds the nonzero entries of row p of ``full`` (bitwise, same
    order, same node ids) and then zeros, in ``capacity[p]`` slots (more where the support did
    not fit); the multipliers, iterations and status are the same."""
    slots = np.diff(compact.indptr)
    assert np.array_equal(slots, np.maximum(capacity, compact.support_size))
    for p in range(len(full.indptr) - 1):
        row = slice(full.indptr[p], full.indptr[p + 1])
        kept = full.values[row] != 0
        c = slice(compact.indptr[p], compact.indptr[p + 1])
        n = int(kept.sum())
        assert compact.support_size[p] >= n
        assert np.array_equal(compact.values[c][:n], full.values[row][kept])
        assert np.array_equal(compact.gradients[c][:n], full.gradients[row][kept])
        assert np.array_equal(compact.indices[c][:n], full.indices[row][kept])
        assert not compact.values[c][n:].any() and not compact.gradients[c][n:].any()
    for name in ("lam", "iterations", "status"):
        assert np.array_equal(getattr(compact, name), getattr(full, name)), name


@pytest.mark.parametrize("slack", [0, 3, -5, "zero"])
def test_compact_rows_hold_the_support_of_the_full_rows(jittered, with_metric, slack,
                                                        no_array_copies):
    """Rows of ``capacity`` slots (the support size plus a slack; too short ones, and none at
    all, are lengthened to the support and computed again) give bitwise the functions of the
    full candidate rows, with and without a metric, a retry and skipped points; no copies."""
    nodes, points, spacing, _ = jittered
    metric, wide, _ = with_metric
    rng = np.random.default_rng(11)
    skip = rng.random(len(points)) < 0.1
    lam0 = rng.normal(scale=0.3 / H, size=(len(points), 3))
    for kwargs in ({}, {"metric": metric, "neighbours": wide},
                   {"skip": skip, "lam0": lam0, "lam_retry": np.zeros_like(lam0)}):
        full = maxent.shape_functions(nodes, points, spacing, **kwargs)
        size = full.support_size
        capacity = (np.zeros(len(points), dtype=np.intc) if slack == "zero"
                    else np.maximum(size + slack, 0).astype(np.intc))
        with no_array_copies():
            compact = maxent.shape_functions(nodes, points, spacing, capacity=capacity, **kwargs)
        assert_compact_equals_full(compact, full, capacity)
        assert np.array_equal(compact.support_size, size)
        assert len(compact.indices) == compact.indptr[-1] == np.maximum(capacity, size).sum()
    assert not size[skip].any() and np.all(size[~skip] >= 4)


def test_compact_rows_of_skipped_points_can_be_empty_and_buffers_are_reused(jittered):
    nodes, points, spacing, full = jittered
    skip = np.zeros(len(points), dtype=bool)
    skip[::3] = True
    capacity = np.where(skip, 0, full.support_size + 2).astype(np.intc)
    n = int(capacity.sum())
    m = len(points)
    out = (np.empty(n + 10), np.empty(n + 10, dtype=np.intc), np.empty((m, 3, 3)),
           np.empty((m, 3)), np.empty((m, 3)), np.empty((len(nodes), 3)))
    compact = maxent.shape_functions(nodes, points, spacing, skip=skip, capacity=capacity, out=out)
    fields = ("values", "indices", "gradient_matrix", "gradient_offset", "points", "nodes")
    assert all(np.shares_memory(getattr(compact, f), b) for f, b in zip(fields, out))
    assert np.array_equal(compact.points, points) and np.array_equal(compact.nodes, nodes)
    assert np.all(np.diff(compact.indptr)[skip] == 0) and len(compact.values) == n
    with pytest.raises(ValueError, match="capacity must be >= 0"):
        maxent.shape_functions(nodes, points, spacing, capacity=capacity - 3)
    with pytest.raises(ValueError, match="capacity must be an integer array"):
        maxent.shape_functions(nodes, points, spacing, capacity=capacity[:-1])

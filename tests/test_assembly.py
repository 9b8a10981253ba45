"""Assembly and elastic kernels against their numpy twins; no f2py copies; thread independence."""

import numpy as np
import pytest

import reference_assembly as ref
from pyotm import assembly
from pyotm._threads import using_threads
from pyotm.material import NeoHookean
from pyotm.maxent import ShapeFunctions
from pyotm.neighbours import NodalNeighbourhoods


@pytest.fixture
def random_problem():
    rng = np.random.default_rng(7)
    n, m = 300, 500
    x_nodes = rng.random((n, 3))
    x_points = rng.random((m, 3))
    nb = NodalNeighbourhoods(skin=0.0)
    nb.update(x_nodes, x_points, np.full(m, 0.4))
    assert np.diff(nb.indptr).min() >= 8  # every point well inside its nodes

    # Random shape functions with the neighbourhoods' structure and the identities of max-ent
    # ones that the kinematics kernel uses: each row's values sum to one, its gradients (the
    # coefficients' affine form at the positions of evaluation, nodes moved off x_nodes) to zero.
    rows = ref.rows_of(nb.indptr)
    values = rng.random(len(nb.indices))
    values /= np.bincount(rows, weights=values, minlength=m)[rows]
    x_shape_nodes = x_nodes + 0.01 * rng.normal(size=x_nodes.shape)
    d = x_points[rows] - x_shape_nodes[nb.indices]
    moment = np.zeros((m, 3))  # sum_a N_a (x_p - x_a)
    np.add.at(moment, rows, values[:, None] * d)
    spread = np.zeros((m, 3, 3))  # sum_a N_a (x_p - x_a) (x) (x_p - x_a) - moment (x) moment
    np.add.at(spread, rows, values[:, None, None] * d[:, :, None] * d[:, None, :])
    spread -= moment[:, :, None] * moment[:, None, :]
    # G = -spread^-1 (that of max-ent: sum_a x_a (x) grad N_a = I at the positions of evaluation;
    # regularised where a point has few nodes), perturbed by a tenth so that the gradients are
    # not those of any max-ent functions
    scale = np.trace(spread, axis1=1, axis2=2)[:, None, None] + 1e-6
    matrix = -np.linalg.inv(spread + 0.1 * scale * np.eye(3))
    noise = rng.normal(size=(m, 3, 3))
    matrix = matrix + 0.1 * np.abs(matrix).max(axis=(1, 2))[:, None, None] * (
        noise + np.swapaxes(noise, 1, 2))
    offset = -np.einsum("pij,pj->pi", matrix, moment)
    Shape = ShapeFunctions(nb.indptr, nb.indices, values, matrix, offset, x_points.copy(),
                           x_shape_nodes, lam=np.zeros((m, 3)), iterations=np.zeros(m, np.intc),
                           status=np.zeros(m, np.intc))

    stress = rng.normal(size=(m, 3, 3))
    stress = stress + np.swapaxes(stress, 1, 2)
    return dict(nb=nb, shape=Shape, x_nodes=x_nodes, mass=rng.random(m), volume=rng.random(m),
                stress=stress, F=np.eye(3) + 0.1 * rng.normal(size=(m, 3, 3)), n=n, m=m)


def test_nodal_mass_and_force_match_numpy(random_problem, no_array_copies):
    p = random_problem
    mass, force, intact = np.empty(p["n"]), np.empty((p["n"], 3)), np.empty(p["n"])
    volume = p["volume"].copy()
    volume[::3] = 0.0  # failed points: no force, and they do not count as intact on the nodes
    with no_array_copies():
        assembly.nodal_mass_and_force(p["shape"], p["mass"], volume, p["stress"], mass, force,
                                      assembly.assembly_work(p["n"]), intact)
    m_ref, f_ref = ref.nodal_mass_and_force(p["n"], p["nb"].indptr, p["nb"].indices, p["shape"].values,
                                            p["shape"].gradients, p["mass"], volume, p["stress"])
    np.testing.assert_allclose(mass, m_ref, rtol=1e-13)
    np.testing.assert_allclose(force, f_ref, rtol=1e-12, atol=1e-12 * np.abs(f_ref).max())
    counts = ref.intact_points_per_node(p["n"], p["nb"].indptr, p["nb"].indices,
                                        p["shape"].values, volume)
    assert np.array_equal(intact, counts) and 0 < counts.max()


def test_nodal_gather_is_bitwise_independent_of_threads(random_problem):
    p = random_problem
    results = []
    work = assembly.assembly_work(p["n"])
    for threads in (1, 2, 3, 2):  # 3 threads share the 16 ranges unevenly; work is reused
        mass, force = np.empty(p["n"]), np.empty((p["n"], 3))
        with using_threads(threads):
            assembly.nodal_mass_and_force(p["shape"], p["mass"], p["volume"], p["stress"],
                                          mass, force, work)
        results.append((mass, force))
    for mass, force in results[1:]:
        assert np.array_equal(results[0][0], mass) and np.array_equal(results[0][1], force)


def test_material_point_kinematics_match_numpy(random_problem, no_array_copies):
    p = random_problem
    x = np.empty((p["m"], 3))
    F_new, volume, J = np.empty_like(p["F"]), p["volume"].copy(), np.empty(p["m"])
    low, high = np.empty(p["m"]), np.empty(p["m"])
    with no_array_copies():
        assembly.material_point_kinematics(p["shape"], p["x_nodes"], x, p["F"], F_new, volume, J,
                                           low, high)
    x_ref, F_ref, V_ref, J_ref = ref.material_point_kinematics(
        p["nb"].indptr, p["nb"].indices, p["shape"].values, p["shape"].gradients, p["x_nodes"],
        p["F"], p["volume"])
    np.testing.assert_allclose(x, x_ref, rtol=1e-13)
    np.testing.assert_allclose(F_new, F_ref, rtol=1e-12, atol=1e-12 * np.abs(F_ref).max())
    np.testing.assert_allclose(J, J_ref, rtol=1e-10)
    np.testing.assert_allclose(volume, V_ref, rtol=1e-10)
    singular = np.linalg.svd(F_ref, compute_uv=False)  # principal stretches of F
    np.testing.assert_allclose(low, singular[:, -1], rtol=1e-10, atol=1e-12 * singular.max())
    np.testing.assert_allclose(high, singular[:, 0], rtol=1e-10)


def test_frozen_points_keep_their_state_and_the_others_are_unchanged(random_problem,
                                                                    no_array_copies):
    """Frozen (discarded) points keep x, V and the stretches, get F_new = F_old and J = 1; the
    other points get bitwise what a call without frozen points gives them."""
    p = random_problem
    m = p["m"]
    frozen = np.random.default_rng(5).random(m) < 0.3

    def kinematics(frozen_points):
        x, volume = np.full((m, 3), 7.0), p["volume"].copy()
        F_new, J = np.full_like(p["F"], 9.0), np.empty(m)
        low, high = np.full(m, 2.0), np.full(m, 3.0)
        with no_array_copies():
            assembly.material_point_kinematics(p["shape"], p["x_nodes"], x, p["F"], F_new,
                                               volume, J, low, high, frozen=frozen_points)
        return x, F_new, volume, J, low, high

    free = kinematics(None)
    x, F_new, volume, J, low, high = kinematics(frozen)
    for got, whole in zip((x, F_new, volume, J, low, high), free):
        np.testing.assert_array_equal(got[~frozen], whole[~frozen])
    assert np.all(x[frozen] == 7.0) and np.all(low[frozen] == 2.0) and np.all(high[frozen] == 3.0)
    np.testing.assert_array_equal(F_new[frozen], p["F"][frozen])
    np.testing.assert_array_equal(volume[frozen], p["volume"][frozen])
    assert np.all(J[frozen] == 1.0) and 0 < frozen.sum() < m


def test_interpolation_matches_numpy(random_problem, no_array_copies):
    p = random_problem
    u = np.random.default_rng(3).normal(size=(p["n"], 3))
    with no_array_copies():
        up = assembly.interpolate_to_points(p["shape"], u)
    rows = ref.rows_of(p["nb"].indptr)
    expected = np.zeros((p["m"], 3))
    np.add.at(expected, rows, p["shape"].values[:, None] * u[p["nb"].indices])
    np.testing.assert_allclose(up, expected, rtol=1e-13)


def test_neo_hookean_matches_numpy_and_is_stress_free_at_identity(random_problem, no_array_copies):
    p = random_problem
    material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
    stress, W = np.empty_like(p["F"]), np.empty(p["m"])
    with no_array_copies():
        material.update(p["F"], p["F"], 1e-6, {}, stress, W)
    s_ref, W_ref = ref.neo_hookean(material.shear_modulus, material.lame_lambda, p["F"])
    np.testing.assert_allclose(stress, s_ref, rtol=1e-12, atol=1e-12 * np.abs(s_ref).max())
    np.testing.assert_allclose(W, W_ref, rtol=1e-11, atol=1e-12 * np.abs(W_ref).max())
    identity = np.tile(np.eye(3), (4, 1, 1))
    s0, W0 = np.empty_like(identity), np.empty(4)
    material.update(identity, identity, 1e-6, {}, s0, W0)
    assert np.abs(s0).max() == 0 and np.abs(W0).max() == 0


def test_neo_hookean_stress_is_the_derivative_of_its_energy():
    """Kirchhoff stress tau = J sigma = dW/dF F^T: central differences of W."""
    material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
    F = np.array([[1.05, 0.02, -0.01], [0.03, 0.97, 0.04], [-0.02, 0.01, 1.02]])
    stress, W = np.empty((1, 3, 3)), np.empty(1)
    material.update(F[None], F[None], 0.0, {}, stress, W)
    dW = np.empty((3, 3))
    eps = 1e-6
    for i in range(3):
        for j in range(3):
            Wpm = []
            for sign in (1, -1):
                Fp = F.copy()
                Fp[i, j] += sign * eps
                s, w = np.empty((1, 3, 3)), np.empty(1)
                material.update(Fp[None], Fp[None], 0.0, {}, s, w)
                Wpm.append(w[0])
            dW[i, j] = (Wpm[0] - Wpm[1]) / (2 * eps)
    np.testing.assert_allclose(np.linalg.det(F) * stress[0], dW @ F.T, rtol=1e-6, atol=1e-6 * np.abs(dW).max())


def test_f2py_copy_report_catches_a_copy(capfd):
    """Control: the no-copy check can fail. A C-ordered (M, 3) array passed untransposed is copied."""
    from pyotm import _kernels
    indptr = np.array([0, 1], dtype=np.intc)
    indices = np.array([0], dtype=np.intc)
    u_nodes = np.ones((3, 2))  # C-ordered, but the kernel wants a column-major (3, n) array
    out = np.zeros((3, 1), order="F")
    capfd.readouterr()
    _kernels.interpolate_to_points(indptr, indices, np.ones(1), u_nodes, out)
    assert "copied an array" in capfd.readouterr().err


def test_stress_work_increment_matches_numpy(random_problem, no_array_copies):
    p = random_problem
    rng = np.random.default_rng(5)
    F_new = p["F"] + 0.01 * rng.normal(size=p["F"].shape)
    stress_new = p["stress"] + 0.1 * np.swapaxes(p["stress"], 1, 2)
    out = np.empty(p["m"])
    with no_array_copies():
        assembly.stress_work_increment(p["F"], F_new, p["stress"], stress_new, out)
    expected = ref.stress_work_increment(p["F"], F_new, p["stress"], stress_new)
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_stress_work_along_a_path_is_the_strain_energy_of_a_hyperelastic_solid():
    """sum of 1/2 (P_k + P_k+1) : dF over a path = W(F_end) - W(I) to O(dF^2) (trapezoidal rule)."""
    material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
    F_end = np.array([[1.08, 0.05, 0.0], [-0.02, 0.95, 0.03], [0.01, 0.0, 1.04]])
    errors = []
    for steps in (20, 40):
        path = [np.eye(3) + s * (F_end - np.eye(3)) for s in np.linspace(0, 1, steps + 1)]
        stress, W = np.empty((1, 3, 3)), np.empty(1)
        work, previous = 0.0, None
        for F in path:
            material.update(F[None], F[None], 0.0, {}, stress, W)
            current = stress.copy()
            if previous is not None:
                dw = np.empty(1)
                assembly.stress_work_increment(previous[0], F[None], previous[1], current, dw)
                work += dw[0]
            previous = (F[None].copy(), current)
        errors.append(abs(work - W[0]) / W[0])
    assert errors[-1] < 1e-4 and 3.5 < errors[0] / errors[1] < 4.5  # second order

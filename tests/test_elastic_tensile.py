"""The tension-only energy of the Neo-Hookean solid (``NeoHookean(..., erosion_energy="tensile")``,
fortran/elastic.f90 ``neo_hookean``, ``tensile = 1``): the W eigenerosion reads is the tensile part W+ of
the spectral split in principal stretches, the stress is unchanged. Known answers: zero in
compression, all of W in hydrostatic tension, the closed form in uniaxial stress and its
small-strain limit (Miehe et al. 2010), continuity, the numpy twin to round-off."""

import numpy as np
import pytest
from scipy.optimize import brentq

import reference_assembly as ref
from pyotm.material import NeoHookean

TOTAL = NeoHookean(E=190e9, nu=0.3, density=8000.0)
TENSILE = NeoHookean(E=190e9, nu=0.3, density=8000.0, erosion_energy="tensile")
MU, LAM = TOTAL.shear_modulus, TOTAL.lame_lambda


def update(material, F):
    F = np.ascontiguousarray(np.asarray(F, dtype=float).reshape(-1, 3, 3))
    stress, W = np.empty_like(F), np.empty(len(F))
    material.update(F, F, 0.0, {}, stress, W, threads=1)
    return stress, W


def rotation(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    return q * np.sign(np.linalg.det(q))[:, None, None]


def random_F(rng, n, size):
    """Rotated, sheared and stretched deformation gradients, det F > 0."""
    U = np.eye(3) + size * rng.uniform(-1, 1, size=(n, 3, 3))
    U = 0.5 * (U + np.swapaxes(U, 1, 2))
    return rotation(rng, n) @ U


def test_the_kernel_matches_its_numpy_twin_and_keeps_the_stress(no_array_copies):
    rng = np.random.default_rng(13)
    F = np.concatenate([random_F(rng, 300, 0.3), random_F(rng, 300, 1e-3)])
    with no_array_copies():
        stress, W = update(TENSILE, F)
    s_ref, W_ref = ref.neo_hookean_tensile(MU, LAM, F)
    np.testing.assert_allclose(stress, s_ref, rtol=1e-12, atol=1e-12 * np.abs(s_ref).max())
    # per point: round-off of eigenvalues of size |B - I| entering mu d^2 / 2
    scale = MU * np.max(np.abs(F @ np.swapaxes(F, 1, 2) - np.eye(3)), axis=(1, 2))
    np.testing.assert_array_less(np.abs(W - W_ref), 1e-13 * scale + 1e-12 * np.abs(W_ref))
    stress_total, W_total = update(TOTAL, F)
    assert np.array_equal(stress, stress_total)  # the material is not changed
    # W itself is mu/2 (tr C - 3) - mu ln J + ...: its cancellation is ~ eps mu
    assert np.all(W >= 0) and np.all(W <= W_total + 1e-14 * MU)
    assert np.sum(W < 0.999 * W_total) > 100  # and it is not W: the split bites


@pytest.mark.parametrize("stretches", [(0.99, 0.99, 0.99), (0.7, 0.7, 0.7), (0.98, 1.0, 1.0),
                                       (0.8, 1.0, 1.0), (0.9, 0.97, 1.0)])
def test_no_tensile_energy_in_compression(stretches):
    """Hydrostatic and uniaxial-strain compression (every principal stretch <= 1): W+ = 0, while
    W > 0; rotated, the same to round-off of the eigenvalues."""
    F = np.diag(stretches)
    assert update(TENSILE, F)[1][0] == 0.0 and update(TOTAL, F)[1][0] > 0
    rng = np.random.default_rng(1)
    W = update(TENSILE, rotation(rng, 20) @ F @ rotation(rng, 20))[1]
    assert np.all(np.abs(W) <= 1e-24 * MU)  # mu/2 d^2 with |d| ~ 1e-16


@pytest.mark.parametrize("a", [1.0 + 1e-4, 1.01, 1.3])
def test_hydrostatic_tension_keeps_all_of_the_energy(a):
    rng = np.random.default_rng(2)
    F = np.concatenate([np.eye(3)[None] * a, rotation(rng, 10) * a])
    d = a * a - 1  # W = 3 mu/2 (d - ln(1 + d)) + 9 lam/2 (ln a)^2, without cancellation
    W_total = 1.5 * MU * (d - np.log1p(d)) + 4.5 * LAM * np.log(a) ** 2
    np.testing.assert_allclose(update(TENSILE, F)[1], W_total, rtol=1e-10)
    # the total kernel's mu/2 (tr C - 3) - mu ln J cancels to ~ eps mu
    np.testing.assert_allclose(update(TENSILE, F)[1], update(TOTAL, F)[1], rtol=0,
                               atol=1e-14 * MU + 1e-12 * W_total)


def uniaxial_stress_lateral_stretch(a):
    """Lateral stretch b of the Neo-Hookean bar stretched by a with sigma_22 = sigma_33 = 0:
    mu (b^2 - 1) + lam ln(a b^2) = 0."""
    return brentq(lambda b: MU * (b * b - 1) + LAM * np.log(a * b * b), 0.3, 1.5, xtol=1e-15)


@pytest.mark.parametrize("a", [1.002, 1.05, 1.2])
def test_uniaxial_stress_tension_closed_form(a):
    """F = diag(a, b, b), b < 1 (free lateral faces): the stretched axis and the volume change
    count, the contracting axes do not: W+ = mu/2 (a^2 - 1 - 2 ln a) + lam/2 (ln a b^2)^2."""
    b = uniaxial_stress_lateral_stretch(a)
    assert b < 1 and a * b * b > 1
    F = np.diag([a, b, b])
    stress, W = update(TENSILE, F)
    assert abs(stress[0, 1, 1]) < 1e-6 * stress[0, 0, 0]
    lnJ = np.log(a * b * b)
    expected = 0.5 * MU * (a * a - 1 - 2 * np.log(a)) + 0.5 * LAM * lnJ**2
    assert W[0] == pytest.approx(expected, rel=1e-10)
    lateral = MU * (b * b - 1 - 2 * np.log(b))
    assert update(TOTAL, F)[1][0] == pytest.approx(expected + lateral, rel=1e-10)
    # the same value along any rotated frame
    rng = np.random.default_rng(3)
    Q = rotation(rng, 10)
    np.testing.assert_allclose(update(TENSILE, Q @ F @ np.swapaxes(Q, 1, 2))[1], expected,
                               rtol=1e-8)


def test_small_strain_limit_is_the_spectral_split_of_miehe_et_al():
    """At strain e = 1e-4, uniaxial stress: W+ -> lam/2 (tr eps)^2 + mu eps_1^2 with
    eps = e (1, -nu, -nu), against W = E e^2 / 2."""
    e, nu, E = 1e-4, TOTAL.nu, TOTAL.E
    a = np.exp(e)
    b = uniaxial_stress_lateral_stretch(a)
    assert np.log(b) == pytest.approx(-nu * e, rel=1e-3)
    W_plus = update(TENSILE, np.diag([a, b, b]))[1][0]
    assert W_plus == pytest.approx(0.5 * LAM * (e * (1 - 2 * nu)) ** 2 + MU * e * e, rel=1e-3)
    assert update(TOTAL, np.diag([a, b, b]))[1][0] == pytest.approx(0.5 * E * e * e, rel=1e-3)


def test_tensile_energy_is_continuous_across_the_switches():
    """Along paths on which a principal stretch, then ln J, change sign, and through a repeated
    eigenvalue, W+ changes by no more than its Lipschitz bound between close samples and is
    O(|F - I|^2) at the identity."""
    t = np.linspace(-0.02, 0.02, 4001)
    paths = [np.array([np.diag([1 + s, 0.99, 1.01]) for s in t]),        # c_1 crosses 1
             np.array([np.diag([1 + s, 1 + s, 1 + s]) for s in t]),      # ln J crosses 0
             np.array([np.diag([1.01 + s, 1.01, 0.995]) for s in t])]    # c_1 = c_2 at s = 0
    rng = np.random.default_rng(4)
    Q = rotation(rng, 1)[0]
    for F in paths:
        W = update(TENSILE, Q @ F)[1]
        step = np.abs(np.diff(W)).max()
        slope = np.abs(np.gradient(W, t)).max()
        assert step <= 1.01 * slope * (t[1] - t[0]) + 1e-9 * W.max()
    d = 1e-3 * rng.uniform(-1, 1, size=(200, 3, 3))
    W = update(TENSILE, np.eye(3) + d)[1]
    assert np.all(W <= (LAM + 2 * MU) * 9 * np.abs(d).max(axis=(1, 2)) ** 2)


def test_a_bad_erosion_energy_names_the_parameter_and_the_choices():
    with pytest.raises(ValueError, match=r"erosion_energy = 'compressive' is not valid; it must "
                                         r"be one of total, tensile"):
        NeoHookean(E=190e9, nu=0.3, density=8000.0, erosion_energy="compressive")

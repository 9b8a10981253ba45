"""The fracture criterion's energy and constants: the equibiaxial membrane driver, the C fixed
by the measured uniform strain, and the epsilon rule (docs/eigenerosion.md, "C and epsilon")."""

import math

import numpy as np
import pytest

from pyotm.erosion import (C_UNIFORM_STRAIN, REFERENCE_EPSILON, UNIFORM_STRAIN_AT_FAILURE,
                           UNIFORM_STRAIN_RATE, epsilon_geometric_mean)
from pyotm.material import Steel304L
from pyotm.material.membrane import equibiaxial_membrane, strain_at_energy


def von_mises(s):
    d = s - np.trace(s, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) / 3
    return np.sqrt(1.5 * np.sum(d * d, axis=(-2, -1)))


@pytest.mark.parametrize("rate", [1e4, 1e5])
def test_membrane_is_plane_stress_equibiaxial_and_its_plastic_strain_is_the_total(rate):
    """sigma_33 = 0 and sigma_11 = sigma_22 = sigma_eq at every step; for proportional loading
    the effective plastic strain is the equivalent deviatoric log strain 2 (e - e_33) / 3 less its
    elastic part J sigma_eq / (3 mu(T)); J is the EOS's elastic and thermal dilatation."""
    mat = Steel304L()
    h = equibiaxial_membrane(mat, rate, 0.5, 250)
    s_eq = von_mises(h.stress)
    assert np.all(np.abs(h.stress[:, 2, 2]) <= 1e-9 * s_eq)
    np.testing.assert_allclose(h.stress[:, 0, 0], h.stress[:, 1, 1], rtol=1e-12)
    np.testing.assert_allclose(h.stress[:, 0, 0], s_eq, rtol=1e-9)
    T_start = np.append(mat.T0, h.temperature[:-1])
    mu = mat.shear_modulus * (1 - (T_start - mat.T0) / (mat.T_m - mat.T0))
    J = np.exp(2 * h.strain + h.thickness_strain)
    elastic = J * s_eq / (3 * mu)                        # Kirchhoff over 3 mu
    e_dev = 2 / 3 * (h.strain - h.thickness_strain)   # equivalent deviatoric log strain
    np.testing.assert_allclose(h.plastic_strain, e_dev - elastic, rtol=1e-9, atol=1e-12)
    # the dilatation is elastic and thermal: tension branch of the EOS, -tr(sigma)/3 = K0 (1 - J) + a
    a = mat.Gamma0 * mat.density * mat.c_v * (T_start - mat.T0)
    np.testing.assert_allclose(J, 1 + (np.trace(h.stress, axis1=1, axis2=2) / 3 + a) / mat.bulk_modulus,
                               rtol=1e-12)


def test_membrane_energy_converges_with_the_step_and_the_failure_strain_is_interpolated():
    mat = Steel304L(erosion_energy="stored")
    coarse, fine = (equibiaxial_membrane(mat, 1e4, 0.4, n) for n in (200, 400))
    assert fine.energy_density[-1] == pytest.approx(coarse.energy_density[-1], rel=2e-4)
    w_c = 0.5 * (fine.energy_density[100] + fine.energy_density[101])
    e = strain_at_energy(fine, w_c)
    assert fine.strain[100] < e < fine.strain[101]
    assert math.isnan(strain_at_energy(fine, 2 * fine.energy_density.max()))


def test_elastic_energy_alone_never_fails_the_membrane():
    """The thermo-elastic W saturates at the flow stress' deviatoric energy, sigma_eq^2/(6 mu):
    2.4 MJ/m^3 at 1e4 1/s, below any W_crit of the cap's resolutions (>= 25 MJ/m^3)."""
    h = equibiaxial_membrane(Steel304L(erosion_energy="elastic"), 1e4, 0.6, 150)
    assert h.energy_density.max() < 3e6
    assert math.isnan(strain_at_energy(h, 28e3 / (C_UNIFORM_STRAIN * REFERENCE_EPSILON)))


def test_C_is_fixed_by_the_measured_uniform_strain():
    """With C = C_UNIFORM_STRAIN and epsilon at the paper's discretisation, the membrane at the
    shell's rate reaches W_crit = G_c / (C eps) at the measured uniform strain (0.38) within the
    rounding of C (0.476: 0.1 %, i.e. < 0.002 in strain). C is fixed in the limit dt -> 0, where
    the step's viscous dissipation in the incremental W vanishes (it is O(dt)): "stored"."""
    mat = Steel304L()
    w_crit = mat.G_c / (C_UNIFORM_STRAIN * REFERENCE_EPSILON)
    h = equibiaxial_membrane(Steel304L(erosion_energy="stored"), UNIFORM_STRAIN_RATE, 0.5, 500)
    assert strain_at_energy(h, w_crit) == pytest.approx(UNIFORM_STRAIN_AT_FAILURE, abs=2e-3)
    # the incremental W tends to it as O(dt): halving the step halves the difference
    gaps = [strain_at_energy(h, w_crit) - strain_at_energy(equibiaxial_membrane(
        mat, UNIFORM_STRAIN_RATE, 0.5, n), w_crit) for n in (500, 1000)]
    assert 0 < gaps[1] < 0.6 * gaps[0] and gaps[0] < 0.01
    # a tenfold faster stretch: the rate-hardened membrane stores energy faster, fails earlier
    fast = equibiaxial_membrane(mat, 10 * UNIFORM_STRAIN_RATE, 0.5, 500)
    assert 0.25 < strain_at_energy(fast, w_crit) < UNIFORM_STRAIN_AT_FAILURE - 0.05


def test_epsilon_rule_is_the_geometric_mean_and_shrinks_slower_than_h():
    assert epsilon_geometric_mean(1e-3, 4e-3) == pytest.approx(2e-3, rel=1e-15)
    s = np.array([2e-3, 1e-3, 0.5e-3])
    eps = np.array([epsilon_geometric_mean(x, 3e-3) for x in s])
    assert np.all(s < eps) and np.all(eps < 3e-3)
    np.testing.assert_allclose(eps[1:] / eps[:-1], math.sqrt(0.5), rtol=1e-14)   # ~ h^(1/2)
    assert REFERENCE_EPSILON == pytest.approx(epsilon_geometric_mean(0.2986e-3, 3e-3), rel=1e-15)
    with pytest.raises(ValueError, match="spacing"):
        epsilon_geometric_mean(0.0, 3e-3)

"""Solver-level verification of eigenerosion fracture (eqs. 3-5, Algorithm 1 lines 7-8):
Griffith failure stress of a bar in uniform tension, crack initiation in a pre-cracked strip
against LEFM, mass bookkeeping and independence of the material-point order.
See docs/eigenerosion_verification.md; the convergence study is benchmarks/lefm_study.py."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.erosion import C_3D, C_UNIFORM_STRAIN, Eigenerosion, mass_budget
from pyotm.material import NeoHookean
from pyotm.neighbours import NodalNeighbourhoods
from pyotm.solver import Problem, Simulation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from lefm_study import FailureProbe, Strip, uniaxial_strain_energy  # noqa: E402

STEEL = NeoHookean(E=200e9, nu=0.3, density=8000.0)


class RecordingErosion:
    """Wraps an Eigenerosion and keeps the stress and energy density on which each step's
    failure decision was taken (the solver zeroes them on the points that fail)."""

    def __init__(self, criterion):
        self.criterion = criterion
        self.stress = self.energy_density = None
        self.newly = np.zeros(0, dtype=np.intp)

    def update(self, material_points, threads=None):
        self.stress = material_points.stress.copy()
        self.energy_density = material_points.energy_density.copy()
        self.newly = self.criterion.update(material_points, threads)
        return self.newly


# ---------------------------------------------------------------- 1. uniform bar: Griffith stress
def uniaxial_stress_state(material, stretch):
    """Neo-Hookean F = diag(a, b, b) with sigma_yy = 0: returns (b, W [J/m^3], sigma_xx [Pa]).

    sigma = (mu (B - I) + lambda ln J I) / J; sigma_yy = 0 gives mu (b^2 - 1) = -lambda ln J, so
    sigma_xx = mu (a^2 - b^2) / J and W = mu/2 (a^2 + 2 b^2 - 3) - mu ln J + lambda/2 (ln J)^2.
    """
    mu, lam = material.shear_modulus, material.lame_lambda
    b = brentq(lambda b: mu * (b * b - 1) + lam * math.log(stretch * b * b), 0.5, 1.5, xtol=1e-15)
    J = stretch * b * b
    W = 0.5 * mu * (stretch**2 + 2 * b * b - 3) - mu * math.log(J) + 0.5 * lam * math.log(J) ** 2
    return b, W, mu * (stretch**2 - b * b) / J


def griffith_stress_neo_hookean(material, critical_energy_density):
    """sigma_c of eq. (3)-(5) for a uniform bar: the uniaxial stress at the stretch where the
    Neo-Hookean W reaches G_c / (C eps); -> sqrt(2 E G_c / (C eps)) at small strain."""
    a = brentq(lambda a: uniaxial_stress_state(material, a)[1] - critical_energy_density,
               1.0, 1.5, xtol=1e-15)
    return uniaxial_stress_state(material, a)[2]


@pytest.mark.parametrize("C, eps_over_h", [(C_3D, 1.2), (C_UNIFORM_STRAIN, 0.92)])
def test_uniform_bar_fails_at_the_griffith_stress(C, eps_over_h):
    """An OTM bar (12 x 2 x 2 cells) pulled by grips at both ends (the x-velocity of the nodes
    of the last 3 cell layers prescribed, affine in x, ramped smoothly over 5 wave transits, lateral
    faces free). The stress in the bar stays uniform and uniaxial, and the bar fails at the first
    step where C eps W >= G_c, at sigma_c = sqrt(2 E G_c / (C eps)) (Neo-Hookean: see
    griffith_stress_neo_hookean), with the Neo-Hookean W the material reports. Both the LEFM C
    with eps = 1.2 h and the cap's criterion: C_UNIFORM_STRAIN with eps / h = 0.92 (the cap's
    eps / s = 2.59 at `fine`, s = 0.354 h on this tetrahedral lattice)."""
    nx, L = 12, 1.0
    h = L / nx
    d = from_tetrahedra(*box_mesh((L, 2 * h, 2 * h), (nx, 2, 2)), density=STEEL.density)
    nodes, mp = d.nodes, d.material_points
    epsilon = eps_over_h * h
    critical_strain = 1e-3
    Gc = C * epsilon * 0.5 * STEEL.E * critical_strain**2   # failure near strain 1e-3
    erosion = RecordingErosion(Eigenerosion(Gc, C, epsilon=epsilon))
    X = nodes.x[:, 0].copy()
    grip = (X < 3 * h + 1e-12) | (X > L - 3 * h - 1e-12)
    nodes.fixed[grip, 0] = True
    sim = Simulation(Problem(nodes, mp, STEEL, erosion=erosion), threads=1)
    transit = L / STEEL.wave_speed({})
    ramp, rate = 5 * transit, critical_strain / (12 * transit)   # failure after ~14 transits

    def strain_rate(t):
        s = t / ramp
        return rate * (s - math.sin(2 * math.pi * s) / (2 * math.pi) if s < 1 else 1.0)

    sigma_before = 0.0
    while True:
        dt = sim.stable_time_step()
        nodes.prescribed_velocity[grip, 0] = strain_rate(sim.time + 0.5 * dt) * (X[grip] - L / 2)
        sim.step(dt)
        sxx = erosion.stress[:, 0, 0]
        sigma = float(np.sum(mp.volume * sxx) / np.sum(mp.volume))
        if len(erosion.newly):
            break
        sigma_before = sigma
        assert sim.step_count < 3000, "the bar never failed"
    stress, W = erosion.stress, erosion.energy_density
    # uniform, uniaxial stress state at failure
    assert np.ptp(sxx) < 1e-3 * sigma
    off_axis = stress.copy()
    off_axis[:, 0, 0] = 0.0
    assert np.abs(off_axis).max() < 1e-3 * sigma
    # the energy the material reports is the uniaxial-stress Neo-Hookean W at the bar's stretch
    a = float(np.mean(mp.F[:, 0, 0]))
    b, W_exact, sigma_exact = uniaxial_stress_state(STEEL, a)
    np.testing.assert_allclose(W, W_exact, rtol=2e-3)
    np.testing.assert_allclose(np.mean(mp.F[:, 1, 1]), b, rtol=1e-6)
    assert sigma == pytest.approx(sigma_exact, rel=2e-3)
    # failure on the first step where the criterion is met, at the Griffith stress
    sigma_c = griffith_stress_neo_hookean(STEEL, Gc / (C * epsilon))
    sigma_c_linear = math.sqrt(2 * STEEL.E * Gc / (C * epsilon))
    assert sigma_before < sigma_c <= sigma * (1 + 1e-4)
    assert abs(sigma / sigma_c - 1) < 0.02
    assert abs(sigma / sigma_c_linear - 1) < 0.02
    assert sigma - sigma_before < 2.5e-3 * sigma_c   # load step E rate dt = 2.1e-3 sigma_c
    g = erosion.criterion.last_energy_release_rate
    np.testing.assert_allclose(g, C * epsilon * W, rtol=1e-4)   # eq. (3): W uniform to 4e-5


# ---------------------------------------------------------------- 2. pre-cracked strip: LEFM
def test_precracked_strip_starts_to_grow_near_the_lefm_critical_load():
    """Coarse version of benchmarks/lefm_study.py (H = 4 h, pre-crack 3 cells wide): with a real
    Eigenerosion (C = C_3D, eps = 1.2 h) the first points to fail are those ahead of the
    pre-crack tip, on the step the FailureProbe of the study predicts, at K_I within 15% of
    K_Ic (the study: -10% here, -7% at H = 6 h; C = 4/3 would give +86%). The LEFM reference
    holds in the run: far-field W of uniaxial strain (G = 2 H W(e)), nearly unstrained arms."""
    strip = Strip(4)
    Gc = strip.critical_energy_release_rate
    criterion = Eigenerosion(Gc, C_3D, epsilon=1.2 * strip.h)
    probe = FailureProbe([1.2 * strip.h])

    class ProbeAndErode:
        def update(self, mp, threads=None):
            probe.update(mp, threads)
            return criterion.update(mp, threads)

    sim = strip.build(erosion=ProbeAndErode())
    mp = sim.material_points
    precrack = mp.failed.copy()
    predicted = None
    while not np.any(mp.failed & ~precrack):
        strip.advance(sim)
        if predicted is None and C_3D * probe.history[-1][0][0] >= Gc:
            predicted = sim.step_count
        assert strip.far_field_strain(sim) < 3 * strip.critical_strain, "the crack never grew"
    assert sim.step_count == predicted
    newly = np.flatnonzero(mp.failed & ~precrack)
    tip = np.array([strip.crack_length, 0.0])
    assert np.all(np.linalg.norm(mp.x[newly, :2] - tip, axis=1) < strip.h)
    e = strip.far_field_strain(sim)
    K_ratio = math.sqrt(strip.energy_release_rate(e) / Gc)
    assert abs(K_ratio - 1) < 0.15
    # the LEFM premise in the run (state after the failure step; the tip is far from both)
    x = mp.x[:, 0]
    ahead = (x > strip.crack_length + 1.5 * strip.H) & (x < strip.crack_length + 2.5 * strip.H)
    behind = ~mp.failed & (x < strip.crack_length - strip.H)
    W_far = uniaxial_strain_energy(strip.material, e)
    W_ahead = np.sum(mp.volume0[ahead] * mp.energy_density[ahead]) / np.sum(mp.volume0[ahead])
    assert W_ahead == pytest.approx(W_far, rel=0.04)   # measured -2.9%
    W_behind = np.sum(mp.volume0[behind] * mp.energy_density[behind]) / np.sum(mp.volume0[behind])
    assert W_behind < 0.01 * W_far   # measured 0.35%


# ---------------------------------------------------------------- 3. mass, order independence
def split_bar(permutation=None):
    """A 20 x 2 x 2-cell bar (h = 1/8 m): the material points with x < 8 h failed at t = 0 (the
    inner ones connected to no live node: discarded), the rest split at x = 14 h by opposite
    initial velocities of +-50 m/s, which erode a band there over the first steps."""
    h = 1.0 / 8
    vertices, tets = box_mesh((20 * h, 2 * h, 2 * h), (20, 2, 2))
    if permutation is not None:
        tets = tets[permutation]
    d = from_tetrahedra(vertices, tets, density=STEEL.density)
    d.nodes.v[:, 0] = np.where(d.nodes.x[:, 0] > 14 * h, 50.0, -50.0)
    d.material_points.failed[:] = d.material_points.x[:, 0] < 8 * h
    erosion = Eigenerosion(1e5, C_3D, epsilon=1.2 * h)
    return Simulation(Problem(d.nodes, d.material_points, STEEL, erosion=erosion), threads=1)


def test_erosion_neither_creates_nor_destroys_mass():
    """Every step: each point is exactly one of intact, failed-and-connected, discarded; the
    point masses never change; nodal mass (partition of unity over the non-discarded points the
    step assembled) + discarded mass = total to round-off."""
    sim = split_bar()
    mp = sim.material_points
    mass0 = mp.mass.copy()
    total = mass0.sum()
    failed0 = mp.failed.copy()
    discarded_counts = []
    for _ in range(40):
        discarded_assembled = sim.discarded.copy()   # the mask the nodal mass of this step uses
        failed_before = mp.failed.copy()
        sim.step()
        assert np.all(mp.failed >= failed_before) and np.all(mp.failed >= sim.discarded)
        intact, connected, discarded = ~mp.failed, mp.failed & ~sim.discarded, sim.discarded
        assert np.array_equal(intact.astype(int) + connected + discarded, np.ones(len(mp), int))
        assert np.array_equal(mp.mass, mass0)
        budget = mass_budget(mp.mass, mp.failed, sim.discarded)
        assert sum(budget.values()) == pytest.approx(total, rel=1e-15)
        nodal = sim.nodes.mass.sum() + mass0[discarded_assembled].sum()
        assert nodal == pytest.approx(total, rel=1e-13)
        discarded_counts.append(int(discarded.sum()))
    assert np.count_nonzero(mp.failed & ~failed0) > 0     # erosion did happen
    assert 0 < discarded_counts[-1] < np.count_nonzero(failed0)
    assert sim.nodes.mass.sum() < (1 - 1e-3) * total      # discarded mass did leave the nodes


def test_erosion_does_not_depend_on_the_order_of_the_material_points():
    reference = split_bar()
    permutation = np.random.default_rng(7).permutation(len(reference.material_points))
    permuted = split_bar(permutation)
    for _ in range(40):
        reference.step()
        permuted.step()
    a, b = reference.material_points, permuted.material_points
    newly = a.failed & (a.x[:, 0] > 1.0)
    assert np.count_nonzero(newly) > 0
    assert np.array_equal(b.failed, a.failed[permutation])
    assert np.array_equal(permuted.discarded, reference.discarded[permutation])
    scale = np.abs(reference.nodes.x).max()
    np.testing.assert_allclose(permuted.nodes.x, reference.nodes.x, rtol=0, atol=1e-13 * scale)
    v_scale = np.abs(reference.nodes.v).max()
    np.testing.assert_allclose(permuted.nodes.v, reference.nodes.v, rtol=0, atol=1e-10 * v_scale)
    np.testing.assert_allclose(permuted.nodes.mass, reference.nodes.mass, rtol=1e-13)
    # The permutation reorders every sum, so the deformation gradients agree to round-off (1e-13
    # after 40 steps) and the stresses to E times that, whatever their own magnitude.
    np.testing.assert_allclose(b.F, a.F[permutation], rtol=0, atol=1e-13)
    np.testing.assert_allclose(b.stress, a.stress[permutation], rtol=0, atol=1e-13 * STEEL.E)


def test_supports_with_discarded_points_at_the_end_of_the_arrays():
    """Simulation.support() (the max-ent supports that judge connectivity) is the list of nonzero
    shape functions of each point, also when the last points are discarded (empty rows at the
    end of the CSR arrays; np.add.reduceat used to fail there)."""
    material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
    d = from_tetrahedra(*box_mesh((1e-2, 1e-2, 1e-2), (3, 3, 3)), density=material.density)
    sim = Simulation(Problem(d.nodes, d.material_points, material))
    sim.discarded[-5:] = True
    sim.discarded[3] = True
    d.material_points.x[-5:] += 1.0  # discarded points left behind, far from every node
    sim.neighbourhoods = NodalNeighbourhoods(skin=0.15)  # a fresh build: their lists are empty
    sim.update_neighbourhoods()
    sim.update_shape_functions()
    assert sim.shape.indptr[-6] == len(sim.shape.values)  # empty rows at the end
    indptr, indices = sim.support()
    shape = sim.shape
    for p in range(len(d.material_points)):
        row = slice(shape.indptr[p], shape.indptr[p + 1])
        expected = shape.indices[row][shape.values[row] != 0]
        assert np.array_equal(indices[indptr[p]:indptr[p + 1]], expected), p
        assert len(expected) > 0 or sim.discarded[p]


def test_failed_points_keep_their_spacing_while_intact_points_follow_their_stretch():
    """h_p = h_p,0 lambda_max(F_p) for intact points; a failed point keeps the h it had when it
    failed, however far it is stretched afterwards (a bar pulled by an affine velocity field)."""
    material = NeoHookean(E=200e9, nu=0.3, density=8000.0)
    d = from_tetrahedra(*box_mesh((4e-2, 1e-2, 1e-2), (8, 2, 2)), density=material.density)
    mp = d.material_points
    failed_at_start = mp.x[:, 0] < 1e-2
    sim = Simulation(Problem(d.nodes, mp, material), threads=1)
    h0 = mp.spacing.copy()
    sim.nodes.fixed[:] = True
    rate, dt = 2e3, 1e-5  # 1/s, s: the bar stretches by 2 % per step along x
    failed_later = (mp.x[:, 0] > 2e-2) & (mp.x[:, 0] < 3e-2)
    mp.failed[failed_at_start] = True
    stretch = 1.0
    for step in range(20):
        if step == 10:
            mp.failed[failed_later] = True
            h_at_failure = mp.spacing[failed_later].copy()
        sim.nodes.prescribed_velocity[:] = 0.0
        sim.nodes.prescribed_velocity[:, 0] = rate * sim.nodes.x[:, 0]
        sim.step(dt)
        stretch *= 1 + rate * dt
    intact = ~mp.failed
    np.testing.assert_allclose(mp.spacing[intact], h0[intact] * stretch, rtol=1e-12)
    np.testing.assert_array_equal(mp.spacing[failed_at_start], h0[failed_at_start])
    np.testing.assert_array_equal(mp.spacing[failed_later], h_at_failure)
    assert stretch > 1.4 and np.all(h_at_failure > 1.15 * h0[failed_later])


def test_nodes_without_mass_keep_their_velocity():
    """A node on which no point lumps mass feels no force: it moves on at its last velocity
    (split_bar: the nodes inside the discarded part of the bar)."""
    sim = split_bar()
    for _ in range(3):
        sim.step()
    massless = sim.nodes.mass == 0
    assert np.count_nonzero(massless) > 0
    v, x = sim.nodes.v[massless].copy(), sim.nodes.x[massless].copy()
    assert np.all(np.abs(v[:, 0]) == 50.0)
    dt = sim.step()
    assert np.all(sim.nodes.mass[massless] == 0)
    np.testing.assert_array_equal(sim.nodes.v[massless], v)
    np.testing.assert_allclose(sim.nodes.x[massless], x + dt * v, rtol=0, atol=1e-15)


def test_the_live_nodes_counted_with_the_nodal_forces_are_those_of_the_discard_pass():
    """The discard test takes its live nodes from the count of intact points that line 1 makes
    in the nodal sums (less the points failed since, in eq. 5 of the same step): at every step
    the same nodes as the pass over the rows (fortran/csr.f90, live_nodes), and a run that makes
    them so gives bitwise the run that makes them by that pass."""
    from pyotm import _kernels

    counted, passed = split_bar(), split_bar()
    passed._counted_live_nodes = lambda shape: None  # the pass of the discard test itself
    own = counted._counted_live_nodes
    agreed, failed_since = [], []

    def checked(shape):
        mp = counted.material_points
        failed_since.append(int(np.count_nonzero(mp.failed & ~counted._intact_of[1])))
        live = own(shape)
        reference = np.empty(len(counted.nodes), dtype=np.intc)
        _kernels.live_nodes(shape.indptr, shape.indices, shape.values, 1,
                            mp.failed.astype(np.intc), reference)
        agreed.append(live is not None and np.array_equal(live, reference))
        return live

    counted._counted_live_nodes = checked
    discarded0 = int(np.count_nonzero(counted.discarded))
    for _ in range(40):
        counted.step()
        passed.step()
        assert np.array_equal(counted.discarded, passed.discarded)
        assert np.array_equal(counted.material_points.failed, passed.material_points.failed)
    assert len(agreed) == 40 and all(agreed)
    assert sum(failed_since) > 0  # points failed between the count and the test: taken off
    assert np.count_nonzero(counted.discarded) > discarded0  # and the test discarded some
    assert counted.nodes.x.tobytes() == passed.nodes.x.tobytes()
    assert counted.nodes.v.tobytes() == passed.nodes.v.tobytes()
    # the count lets the step's shape functions go with the step: the next ones are not made
    # beside them (at `paper` 0.5 GB more at a rebuild of the lists)
    import gc
    import weakref

    last = weakref.ref(counted.shape)
    counted.step()
    gc.collect()
    assert last() is None

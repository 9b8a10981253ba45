"""Verification of the explicit OTM step (Algorithm 1) with an elastic material: patch test,
rigid motions, momentum and energy conservation, the longitudinal wave speed, mass."""

import numpy as np
import pytest

from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.material import NeoHookean
from pyotm.solver import Problem, Simulation

STEEL = NeoHookean(E=200e9, nu=0.3, density=8000.0)


def block(cells=(4, 4, 4), lengths=(1.0, 1.0, 1.0), material=STEEL, centred=False, **options):
    d = from_tetrahedra(*box_mesh(lengths, cells), density=material.density)
    if centred:
        centre = d.nodes.x.mean(axis=0)
        d.nodes.x -= centre
        d.material_points.x -= centre
    return Simulation(Problem(d.nodes, d.material_points, material, **options), threads=2)


@pytest.mark.parametrize("support", ["isotropic", "deformed"])
def test_patch_test_homogeneous_deformation_is_reproduced_to_round_off(support):
    """All nodes moved by a prescribed affine velocity field x' = L x: every material point gets
    F = exp-like affine map exactly, and the uniform Neo-Hookean stress of that F."""
    sim = block(support=support)
    nodes, mp = sim.nodes, sim.material_points
    L = np.array([[1.0, 0.3, -0.2], [0.1, -0.5, 0.4], [0.2, 0.0, 0.7]]) * 1e3  # 1/s
    nodes.fixed[:] = True
    X0 = nodes.x.copy()
    dt = 1e-6
    A = np.eye(3)
    for _ in range(20):
        nodes.prescribed_velocity[:] = nodes.x @ L.T
        sim.step(dt)
        A = (np.eye(3) + dt * L) @ A
    np.testing.assert_allclose(nodes.x, X0 @ A.T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(mp.F, np.broadcast_to(A, mp.F.shape), rtol=0, atol=1e-13)
    np.testing.assert_allclose(mp.volume, mp.volume0 * np.linalg.det(A), rtol=1e-13)
    mu, lam = STEEL.shear_modulus, STEEL.lame_lambda

    def neo_hookean(F):
        J = np.linalg.det(F)[..., None, None]
        B = F @ np.swapaxes(F, -1, -2)
        return (mu * (B - np.eye(3)) + lam * np.log(J) * np.eye(3)) / J

    # lambda moves smoothly under a steady affine motion: the extrapolated warm start
    # (solver.WARM_START_DEGREE) needs fewer Newton iterations than the last multipliers
    # (measured: 1.33 / 0.64 per point with isotropic / deformed supports, against 2.17 / 2.00)
    assert len(sim.state.lam_past_times) == 3
    assert sim.shape.iterations.mean() < 1.5
    sigma = neo_hookean(A)
    # the stress of each point's own F to round-off, and that of A within what F's 1e-13 allows:
    # |d sigma / dF| <= 2 mu + 3 lambda at this small strain
    np.testing.assert_allclose(mp.stress, neo_hookean(mp.F), rtol=0,
                               atol=1e-14 * np.abs(sigma).max())
    np.testing.assert_allclose(mp.stress, np.broadcast_to(sigma, mp.stress.shape),
                               rtol=0, atol=1e-13 * (2 * mu + 3 * lam))


def stretched_supports(support):
    """Supports (point -> set of nodes) of a block before and after the affine stretch
    diag(3, 1, 0.4) with a shear, prescribed on every node over 40 steps."""
    sim = block(cells=(5, 5, 5), support=support)
    nodes = sim.nodes
    nodes.fixed[:] = True

    def supports():
        indptr, indices = sim.support()
        return [frozenset(indices[indptr[p]:indptr[p + 1]]) for p in range(len(indptr) - 1)]

    before = supports()
    target = np.array([[3.0, 0.4, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.4]])
    X0, dt = nodes.x.copy(), 1e-7
    for k in range(1, 41):  # the nodes at X0 mapped by I + k/40 (target - I) after step k
        goal = X0 @ (np.eye(3) + k / 40 * (target - np.eye(3))).T
        nodes.prescribed_velocity[:] = (goal - nodes.x) / dt
        sim.step(dt)
    return before, supports(), sim


def test_deformed_supports_keep_their_reference_nodes_under_a_large_affine_stretch():
    """With support = "deformed" the distance to a node is measured through lambda_max F^-1, so
    under an affine deformation every point keeps exactly the nodes of its reference support;
    the isotropic ball of radius h_0 lambda_max gathers more nodes across the compressed axis."""
    before, after, _ = stretched_supports("deformed")
    assert after == before
    before, after, _ = stretched_supports("isotropic")
    gained = sum(len(a - b) for a, b in zip(after, before))
    assert gained > sum(map(len, before))  # measured: 44,304 entries become 120,816


def test_rigid_translation_creates_no_stress_and_conserves_momentum():
    sim = block()
    sim.nodes.v[:] = [120.0, -40.0, 75.0]
    P0 = sim.material_points.mass.sum() * np.array([120.0, -40.0, 75.0])
    for _ in range(30):
        sim.step()
    assert np.abs(sim.material_points.stress).max() < 1e-12 * STEEL.E
    np.testing.assert_allclose(sim.linear_momentum(), P0, rtol=1e-13)


def test_rigid_rotation_creates_no_spurious_torque():
    """A spinning free body. Internal forces of a symmetric stress exert no torque
    (sum_a x_a (x) grad N_a = I), so each step conserves the angular momentum
    sum_a m_a,k x_a x v_a to round-off, with the masses lumped on the configuration at t_k; the
    linear momentum stays zero. Re-lumping the masses on the next configuration changes them by
    O((omega dt)^2) only, because straight-line steps of a rotating body stretch it that much.
    The only stress is the physical centrifugal one, of order rho omega^2 L^2."""
    sim = block(centred=True)
    omega = np.array([0.0, 0.0, 50.0])  # rad/s
    sim.nodes.v[:] = np.cross(omega, sim.nodes.x)
    sim.compute_nodal_mass_and_forces()
    H0 = sim.angular_momentum()
    scale = np.abs(H0).max()
    for _ in range(40):
        sim.compute_nodal_mass_and_forces()
        H_before = sim.angular_momentum()
        sim.step()  # recomputes the same masses, then moves the nodes
        np.testing.assert_allclose(sim.angular_momentum(), H_before, rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(sim.linear_momentum(), 0.0, atol=1e-13 * scale)
    omega_dt = omega[2] * sim.stable_time_step()
    np.testing.assert_allclose(sim.angular_momentum(), H0, rtol=0, atol=40 * omega_dt**2 * scale)
    assert np.abs(sim.material_points.stress).max() < STEEL.density * omega[2] ** 2 * 1.0**2


def test_mass_is_conserved():
    sim = block()
    rng = np.random.default_rng(1)
    sim.nodes.v[:] = rng.normal(scale=5.0, size=sim.nodes.v.shape)
    m0 = sim.material_points.mass.copy()
    for _ in range(20):
        sim.step()
        assert np.array_equal(sim.material_points.mass, m0)
        assert sim.nodes.mass.sum() == pytest.approx(m0.sum(), rel=1e-13)
    assert np.sum(sim.material_points.volume0 * STEEL.density) == pytest.approx(m0.sum(), rel=1e-15)


def longitudinal_wave_speed(nx, material=STEEL):
    """Measured wave speed in a laterally constrained bar (uniaxial strain), first free-free mode
    ``u ~ cos(pi x / L)``: a quarter period after release of v = v0 cos(pi x/L) the modal
    momentum crosses zero; c = 2 L / T."""
    L = 1.0
    sim = block(cells=(nx, 1, 1), lengths=(L, L / nx, L / nx), material=material, cfl=0.2)
    nodes = sim.nodes
    nodes.fixed[:, 1:] = True  # lateral displacement suppressed: c = sqrt((lambda + 2 mu) / rho)
    X = nodes.x[:, 0].copy()
    nodes.v[:, 0] = 1e-3 * np.cos(np.pi * X / L)
    mode = np.cos(np.pi * X / L)
    sim.compute_nodal_mass_and_forces()
    q_previous, t_previous = np.sum(nodes.mass * nodes.v[:, 0] * mode), 0.0
    while True:
        t_start = sim.time
        sim.step()
        t_mid = 0.5 * (t_start + sim.time)  # v_k+1 is the velocity of the interval (k, k+1)
        q = np.sum(nodes.mass * nodes.v[:, 0] * mode)
        if q < 0:
            t_quarter = t_previous + (t_mid - t_previous) * q_previous / (q_previous - q)
            return L / (2 * t_quarter)
        q_previous, t_previous = q, t_mid


def test_wave_speed():
    c_exact = np.sqrt((STEEL.lame_lambda + 2 * STEEL.shear_modulus) / STEEL.density)
    errors = [abs(longitudinal_wave_speed(nx) / c_exact - 1) for nx in (10, 20, 40)]
    assert errors[-1] < 0.02
    assert errors[0] > errors[1] > errors[2]


def test_energy_of_a_freely_vibrating_block_is_conserved_over_ten_periods():
    L = 1.0
    sim = block(cells=(6, 6, 6), lengths=(L, L, L), cfl=0.3)
    X = sim.nodes.x
    # a bending-like mode: transverse velocity varying along x, zero net momentum
    sim.nodes.v[:, 1] = 0.5 * np.cos(np.pi * X[:, 0] / L)
    E0 = None
    c = np.sqrt((STEEL.lame_lambda + 2 * STEEL.shear_modulus) / STEEL.density)
    period_bound = 2 * L / (c * np.sqrt(STEEL.shear_modulus / (STEEL.lame_lambda + 2 * STEEL.shear_modulus)))
    drift, internal_max = 0.0, 0.0
    while sim.time < 10 * period_bound:
        sim.step()
        e = sim.energies  # the balance at the start of the step just taken
        E = e["kinetic"] + e["internal"]
        E0 = E if E0 is None else E0
        drift = max(drift, abs(E - E0) / E0)
        internal_max = max(internal_max, e["internal"])
    assert drift < 0.01
    assert internal_max > 0.3 * E0  # energy did go back and forth between kinetic and strain


class ConstantPressure:
    """p(r, t) = p0 on every facet (the pressure law protocol of pyotm.drive.FacetPressure)."""

    def __init__(self, p0):
        self.p0 = p0

    def pressure(self, r, t):
        return np.full(np.shape(r), self.p0)


def worst_energy_imbalance(sim, steps: int) -> float:
    """Largest |kinetic + P : dF work - external work| over ``steps`` steps, over the peak
    external work (the work oscillates: scale by its peak)."""
    imbalance, work = [], []
    for _ in range(steps):
        sim.step()
        e = sim.energies
        imbalance.append(e["kinetic"] + e["internal_work"] - e["external_work"])
        work.append(e["external_work"])
    return float(np.max(np.abs(imbalance)) / np.max(work))


def test_energy_balance_of_a_block_pushed_by_a_pressure():
    """Work of a pressure on one face of a block held at the opposite face = kinetic energy +
    work done on the material (P : dF), step by step, within 1% (trapezoidal bookkeeping,
    leapfrog velocities)."""
    from pyotm.drive import FacetPressure

    d = from_tetrahedra(*box_mesh((0.2, 0.2, 0.2), (4, 4, 4)), density=STEEL.density)
    x = d.nodes.x
    on_face = np.all(np.isclose(x[d.facets][:, :, 0], 0.0), axis=1)
    drive = FacetPressure(d.facets[on_face], ConstantPressure(1e8), owners=d.facet_owner[on_face])
    d.nodes.fixed[np.isclose(x[:, 0], 0.2), 0] = True  # held at x = L: compressed, not flung
    sim = Simulation(Problem(d.nodes, d.material_points, STEEL, tractions=[drive]), threads=2)
    assert worst_energy_imbalance(sim, 150) < 0.01
    assert sim.energies["internal_work"] > 0.2 * sim.energies["external_work"] > 0


def test_energy_balance_of_a_block_driven_at_a_prescribed_velocity():
    """A face set moving at a constant prescribed velocity from rest (the struck edge of the
    Kalthoff plate) does the work that the body gains, kinetic + P : dF, step by step, within
    1 % of it (the jump of the face's velocity at the start included): the work of the impulses
    m (v_prescribed - v_free) that hold it. Moving at v0, it is v0 times the impulse given to
    the rest of the body, plus the kinetic energy of the jump."""
    d = from_tetrahedra(*box_mesh((0.2, 0.2, 0.2), (4, 4, 4)), density=STEEL.density)
    face = np.isclose(d.nodes.x[:, 0], 0.0)
    v0 = 10.0
    d.nodes.fixed[face, 0] = True
    d.nodes.prescribed_velocity[face, 0] = v0
    sim = Simulation(Problem(d.nodes, d.material_points, STEEL), threads=2)
    assert worst_energy_imbalance(sim, 150) < 0.01
    assert sim.energies["internal_work"] > 0.2 * sim.energies["external_work"] > 0
    # the x-impulse the face gave, read off the momentum of the nodes it does not hold
    free = ~face
    impulse = np.sum(sim.nodes.mass[free] * sim.nodes.v[free, 0])
    jump = 0.5 * np.sum(sim.nodes.mass[face]) * v0**2
    assert sim.energies["external_work"] == pytest.approx(v0 * impulse + jump, rel=0.05)


class PointLoads:
    """A traction that pushes each of some nodes with the same constant force [N]."""

    def __init__(self, nodes, force):
        self.nodes, self.force = np.asarray(nodes), np.asarray(force, dtype=float)

    def add_nodal_forces(self, t, x, f, failed=None):
        f[self.nodes] += self.force


def test_a_load_on_a_node_too_light_to_carry_it_goes_to_the_material_around_it():
    """The top face of a block is loaded node by node, and so is a node just outside the
    block, which lumps almost no mass (the points' shape functions there are tiny): its load
    is spread, through the points that lump its mass and their shape functions, over the
    block's nodes, keeping the total force; the loads of the face's nodes stay where they
    are, and without the outside node nothing changes."""
    from pyotm.state import Nodes
    d = from_tetrahedra(*box_mesh((1.0, 1.0, 1.0), (4, 4, 4)), density=STEEL.density)
    x = np.vstack([d.nodes.x, [[0.5, 0.5, 1.0 + 0.45]]])  # 1.8 spacings above the top face
    light = len(x) - 1
    top = np.flatnonzero(x[:-1, 2] == 1.0)
    load = np.array([0.0, 0.0, -1e3])

    def forces(loaded):
        sim = Simulation(Problem(Nodes.at_rest(x), d.material_points, STEEL,
                                 tractions=[PointLoads(loaded, load)]), threads=1)
        sim.compute_nodal_mass_and_forces()
        return sim

    sim = forces(np.append(top, light))
    assert 0 < sim.nodes.mass[light] < 0.01 * np.median(sim.nodes.mass[top])
    assert sim.light_loads_spread == 1
    f = sim.nodes.force_external
    # what comes back to it is its own tiny share of the points' shape functions
    assert np.linalg.norm(f[light]) < 1e-3 * np.linalg.norm(load)
    np.testing.assert_allclose(f.sum(axis=0), (len(top) + 1) * load, rtol=1e-12)
    moved = f - forces(top).nodes.force_external
    assert np.count_nonzero(np.any(moved != 0, axis=1)) > 8  # spread over the block's top
    plain = forces(top)
    assert plain.light_loads_spread == 0
    np.testing.assert_array_equal(plain.nodes.force_external[top], np.tile(load, (len(top), 1)))

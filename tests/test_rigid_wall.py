"""The rigid frictionless wall (pyotm.rigid_wall): no node crosses it, the impulse it books is
the change of the body's momentum (step by step, to round-off), it acts along its normal only,
and an elastic bar bounces off it as 1-D wave theory says: contact for 2 L / c, mean force
rho c A v0, rebound at v0, each to within the discretisation error, which falls with the spacing."""

import numpy as np
import pytest

from pyotm.discretisation import box_mesh, from_tetrahedra
from pyotm.material import NeoHookean
from pyotm.rigid_wall import RigidWall
from pyotm.solver import Problem, Simulation

STEEL = NeoHookean(E=200e9, nu=0.3, density=8000.0)


def bar_onto_wall(nx, v0=1.0, lateral_fixed=True, direction=(-1.0, 0.0, 0.0), normal=(1, 0, 0)):
    """A steel bar [0, 1] x [0, 1/nx]^2 m moving at v0 along ``direction`` onto the wall x = 0."""
    L = 1.0
    d = from_tetrahedra(*box_mesh((L, L / nx, L / nx), (nx, 1, 1)), density=STEEL.density)
    d.nodes.v[:] = v0 * np.asarray(direction)
    if lateral_fixed:  # uniaxial strain: the 1-D wave speed is sqrt((lambda + 2 mu) / rho)
        d.nodes.fixed[:, 1:] = True
        d.nodes.prescribed_velocity[:, 1:] = d.nodes.v[:, 1:]
    wall = RigidWall([0.0, 0.0, 0.0], normal)
    sim = Simulation(Problem(d.nodes, d.material_points, STEEL, constraints=[wall], cfl=0.2),
                     threads=1)
    return sim, wall


def test_the_wall_impulse_is_the_change_of_momentum_step_by_step():
    """Each step: sum_a m_a,k (v_a,k+1 - v_a,k) = (dt_k + dt_k-1)/2 sum_a f_a,k + wall impulse,
    with sum_a f_a = 0 (the max-ent gradients sum to zero): the momentum the body gains is the
    wall's impulse, to round-off; none of it is tangential (frictionless); no node is beyond the
    plane after any step."""
    direction = np.array([-1.0, 0.6, 0.3]) / np.linalg.norm([-1.0, 0.6, 0.3])
    sim, wall = bar_onto_wall(8, v0=2.0, lateral_fixed=False, direction=direction)
    M = sim.material_points.mass.sum()
    c = STEEL.wave_speed({})
    total, relumping, contact_steps = np.zeros(3), np.zeros(3), 0
    p_start = p_after = None
    while sim.time < 3.0 / c:
        v_before = sim.nodes.v.copy()
        dt_previous = sim.state.dt_previous
        dt = sim.step()
        m = sim.nodes.mass  # the masses lumped for this step
        p_before = np.sum(m[:, None] * v_before, axis=0)
        gained = np.sum(m[:, None] * (sim.nodes.v - v_before), axis=0)
        forces = 0.5 * (dt + dt_previous) * np.sum(sim.force, axis=0)
        np.testing.assert_allclose(gained, forces + wall.step_impulse, rtol=0, atol=1e-13 * M)
        np.testing.assert_allclose(forces, 0.0, atol=1e-13 * M)
        assert np.cross(wall.step_impulse, wall.normal) == pytest.approx(np.zeros(3), abs=1e-300)
        assert wall.gap(sim.nodes.x).min() >= -1e-15
        if p_start is None:
            p_start = p_before
        else:  # the momentum re-lumping the masses on the moved nodes changed
            relumping += p_before - p_after
        p_after = np.sum(m[:, None] * sim.nodes.v, axis=0)
        total += wall.step_impulse
        contact_steps += wall.contacts > 0
    assert contact_steps > 10 and wall.impulse[0] > 0
    np.testing.assert_allclose(wall.impulse, total, rtol=1e-14)
    # over the whole bounce: momentum change = wall impulse + the re-lumping changes, to
    # round-off; those are a few 1e-6 of the momentum (O(dt^2) per step), so the tangential
    # momentum is kept to that level
    np.testing.assert_allclose(p_after - p_start, wall.impulse + relumping, rtol=0, atol=1e-12 * M)
    assert np.abs(relumping).max() < 1e-5 * M * 2.0


@pytest.fixture(scope="module")
def bounces():
    """(nx, contact start and end times, wall impulse, final momentum) of the elastic bar."""
    results = []
    for nx in (10, 20):
        sim, wall = bar_onto_wall(nx)
        c = np.sqrt((STEEL.lame_lambda + 2 * STEEL.shear_modulus) / STEEL.density)
        contact = []
        while sim.time < 3.0 / c:
            sim.step()
            if wall.contacts:
                contact.append(sim.time)
        results.append({"nx": nx, "c": c, "contact": (contact[0], contact[-1]),
                        "impulse": wall.impulse[0], "mass": sim.material_points.mass.sum(),
                        "momentum": sim.linear_momentum()[0], "area": (1.0 / nx) ** 2})
    return results


def test_an_elastic_bar_bounces_as_the_wave_solution_says(bounces):
    """1-D: the compression wave from the impact reaches the free end at L / c, the unloading wave
    comes back at 2 L / c, when the bar leaves the wall with velocity +v0; the wall pushes with
    rho c A v0 meanwhile. Measured at nx = 10, 20 (rebound 0.90, 0.94 v0; contact 2.10, 2.06
    L / c; nx = 40 gives 0.964 and 2.03): each error falls with the spacing, and is a few % at 20."""
    errors = []
    for b in bounces:
        t0, t1 = b["contact"]
        duration = (t1 - t0) * b["c"] / 1.0
        rebound = b["momentum"] / b["mass"]
        mean_force = b["impulse"] / (t1 - t0) / (STEEL.density * b["c"] * b["area"] * 1.0)
        errors.append((abs(duration - 2.0) / 2.0, abs(rebound - 1.0), abs(mean_force - 1.0)))
    coarse, fine = errors
    assert all(f < c for f, c in zip(fine, coarse))
    assert fine[0] < 0.04 and fine[1] < 0.07 and fine[2] < 0.07


def test_a_wall_needs_a_normal():
    with pytest.raises(ValueError, match="normal"):
        RigidWall([0, 0, 0], [0, 0, 0])


def test_the_ranks_booked_reactions_add_up_to_the_whole_one():
    """``constrain(..., owned=)`` on each of three sets of nodes that split the nodes, then
    ``sum_over_ranks`` (ranks adding in order): the velocities of one call on every node, and
    its impulse, force and contacts to round-off; the same for a symmetry plane's impulse."""
    from pyotm.symmetry import SymmetryPlane

    rng = np.random.default_rng(4)
    n = 200
    x = rng.uniform(-0.01, 1.0, (n, 3))
    v = rng.standard_normal((n, 3))
    mass = rng.random(n)
    owner = rng.integers(3, size=n)

    class Ranks:  # sums of each rank's values, as pyotm.distributed.Ranks.sums gives them
        def __init__(self, parts):
            self.parts = parts

        def sums(self, *values):
            return tuple(float(np.sum([part[k] for part in self.parts]))
                         for k in range(len(values)))

    for make in (lambda: RigidWall([0, 0, 0], [0, 0, 1]),
                 lambda: SymmetryPlane(np.flatnonzero(x[:, 1] < 0.3), [0, 1, 0])):
        whole, v_whole = make(), v.copy()
        whole.constrain(x, v_whole, mass, 1e-3)
        ranks = []
        for r in range(3):
            c, v_rank = make(), v.copy()
            c.constrain(x, v_rank, mass, 1e-3, owned=owner == r)
            assert np.array_equal(v_rank, v_whole)
            ranks.append(c)
        wall = isinstance(whole, RigidWall)
        parts = [(c._step_normal_impulse, float(c.contacts)) if wall else
                 (c._step_normal_impulse,) for c in ranks]
        for c in ranks:
            c.sum_over_ranks(Ranks(parts))
            np.testing.assert_allclose(c.impulse, whole.impulse, rtol=1e-13, atol=1e-15)
            if wall:
                np.testing.assert_allclose(c.force, whole.force, rtol=1e-13)
                assert c.contacts == whole.contacts > 0
        assert np.linalg.norm(whole.impulse) > 0

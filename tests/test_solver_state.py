"""The solver's state is three objects: Nodes, MaterialPoints and SolverState. A checkpoint holds
exactly them, a restored simulation steps bitwise as the original, and a checkpoint of version 1
(the solver's arrays in ``extra``) is read into them."""

import dataclasses

import numpy as np
import pytest

from pyotm import config as configuration
from pyotm.cases.cap.problem import build
from pyotm.output import checkpoint
from pyotm.output.checkpoint import load_checkpoint, save_checkpoint
from pyotm.solver import Simulation
from pyotm.state import SolverState


def tiny_cap(threads=1):
    config = configuration.merge(configuration.defaults(), {"resolution": {"preset": "tiny"}},
                                 "test")
    return Simulation(build(configuration.validate(config)).problem, threads=threads)


@pytest.fixture(scope="module")
def eroding():
    """A tiny cap stepped into the erosion regime (points failed and discarded)."""
    sim = tiny_cap()
    while not sim.discarded.any():
        sim.step()
    for _ in range(5):
        sim.step()
    return sim


def arrays_of(obj):
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)
            if isinstance(getattr(obj, f.name), np.ndarray)}


def digest(sim):
    return [a.copy() for a in (sim.nodes.x, sim.nodes.v, sim.material_points.x,
                               sim.material_points.F, sim.material_points.stress,
                               sim.material_points.failed, sim.discarded)]


def continue_both(original, restored, steps=8):
    for _ in range(steps):
        original.step()
        restored.step()
    for a, b in zip(digest(original), digest(restored)):
        np.testing.assert_array_equal(a, b)
    assert dataclasses.asdict(original.state) == dataclasses.asdict(restored.state)


def test_a_checkpoint_holds_the_three_objects_and_nothing_else(eroding, tmp_path):
    sim = eroding
    assert sim.discarded is sim.material_points.discarded and sim.discarded.any()
    extra = sim.solver_state()
    assert not any(isinstance(v, np.ndarray) for v in extra.values())
    assert set(extra) == {f.name for f in dataclasses.fields(SolverState)} - {"time", "step"}
    path = save_checkpoint(tmp_path / "c.npz", nodes=sim.nodes, material_points=sim.material_points,
                           time=sim.time, step=sim.step_count, extra=extra)
    nodes, mp, t, step, state = load_checkpoint(path)
    for mine, theirs in ((sim.nodes, nodes), (sim.material_points, mp)):
        for name, value in arrays_of(mine).items():
            np.testing.assert_array_equal(getattr(theirs, name), value)
    assert (t, step) == (sim.time, sim.step_count) and state == extra


def restored_copy(original, tmp_path):
    """A new tiny cap restored from a checkpoint of ``original``."""
    path = save_checkpoint(tmp_path / "c.npz", nodes=original.nodes,
                           material_points=original.material_points, time=original.time,
                           step=original.step_count, extra=original.solver_state())
    restored = tiny_cap()
    restored.restore(*load_checkpoint(path))
    return restored


def test_restored_simulation_steps_bitwise_as_the_original(eroding, tmp_path):
    continue_both(eroding, restored_copy(eroding, tmp_path))


def test_released_work_arrays_are_remade_and_the_run_goes_on_bitwise(eroding, tmp_path):
    """release_work_arrays (before the end-of-run analysis) drops the shape functions, their
    buffers, both neighbour lists and the assembly slabs; a step after it makes them again, and
    the run goes on bitwise as one that never released them."""
    original = eroding
    released = restored_copy(original, tmp_path)
    released.step()
    original.step()
    released.release_work_arrays()
    eps = released.problem.erosion.neighbours
    assert released.shape is None and released._buffers is None
    assert released._assembly_work is None
    assert released.neighbourhoods.indices is None and eps.indices is None
    continue_both(original, released)


def test_a_checkpoint_of_the_points_in_another_order_is_refused(eroding):
    """A checkpoint holds the points by number: the same body in another order (a mesh
    numbered otherwise) is not this problem's, though every size agrees."""
    from pyotm.distributed import owned_points

    body = eroding.material_points
    reordered = owned_points(body, np.arange(len(body))[::-1])
    with pytest.raises(ValueError, match="reference volumes differ"):
        tiny_cap().restore(eroding.nodes, reordered, eroding.time, eroding.step_count,
                           eroding.solver_state())


def test_a_version_1_checkpoint_is_read_into_the_dataclasses(tmp_path, monkeypatch):
    """Version 1 kept discarded, the stretches, lam0, force_external and
    displacement_previous in ``extra`` and had no reference spacing: written so, it restores
    to a simulation that steps bitwise as the original."""
    original = tiny_cap()
    while not original.discarded.any():
        original.step()
    mp, nodes = original.material_points, original.nodes
    legacy = {**original.solver_state(), "discarded": mp.discarded, "stretch_min": mp.stretch_min,
              "stretch_max": mp.stretch_max, "lam0": mp.lam0,
              "force_external": nodes.force_external,
              "displacement_previous": nodes.displacement_previous}
    monkeypatch.setattr(checkpoint, "VERSION", 1)
    fields = dataclasses.fields
    path = tmp_path / "v1.npz"
    with monkeypatch.context() as m:  # the version-1 layout: no solver arrays in the dataclasses
        m.setattr(checkpoint.dataclasses, "fields", lambda obj: [
            f for f in fields(obj) if f.name not in checkpoint._VERSION_1_ARRAYS
            and f.name != "spacing0"])
        save_checkpoint(path, nodes=nodes, material_points=mp, time=original.time,
                        step=original.step_count, extra=legacy)
    monkeypatch.undo()
    nodes2, mp2, t, step, state = load_checkpoint(path)
    assert state["checkpoint_version"] == 1
    np.testing.assert_array_equal(mp2.discarded, mp.discarded)
    restored = tiny_cap()
    restored.restore(nodes2, mp2, t, step, state)
    np.testing.assert_array_equal(restored.material_points.spacing0, mp.spacing0)
    continue_both(original, restored)


def test_the_extrapolated_warm_start_saves_newton_iterations_and_changes_nothing(monkeypatch):
    """Newton starts from the cubic in time through the last four multipliers (``WARM_START_DEGREE``):
    over the tiny cap's steps 60-120 (after the first 60, while the drive sets the shell in
    motion) it needs fewer iterations than from the last multipliers (measured: 1.97 against
    2.5 per point), the state agrees with that run to round-off, and ``lam_past`` holds the
    multipliers of the updates before."""
    from pyotm import solver

    runs = {}
    for degree in (0, solver.WARM_START_DEGREE):
        monkeypatch.setattr(solver, "WARM_START_DEGREE", degree)
        sim = tiny_cap()
        iterations = 0
        for step in range(120):
            previous = sim.shape.lam.copy()
            sim.step()
            if step >= 60:
                iterations += int(sim.shape.iterations.sum())
        np.testing.assert_array_equal(sim.material_points.lam_past[:, 0], previous)
        assert len(sim.state.lam_past_times) == 3
        runs[degree] = sim, iterations
    (plain, plain_iterations), (cubic, cubic_iterations) = runs[0], runs[3]
    assert cubic_iterations < 0.85 * plain_iterations
    (x, v, xp, F, stress, failed, discarded), mine = digest(plain), digest(cubic)
    for a, b in zip((x, v, xp, F), mine):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * np.abs(a).max())
    # the stress of an F within that 1e-12 (|d sigma / dF| is of the order of E; measured
    # after 120 steps: |dF| 6e-13, |d sigma| 0.04 Pa of 4.5 GPa)
    np.testing.assert_allclose(mine[4], stress, rtol=0,
                               atol=plain.material.E * 1e-12 * np.abs(F).max())
    np.testing.assert_array_equal(mine[5], failed)
    np.testing.assert_array_equal(mine[6], discarded)


def test_an_update_between_steps_adds_nothing_to_the_history_of_multipliers():
    """``update_shape_functions`` called between steps (no time passes) starts Newton from the
    last multipliers and leaves ``lam_past`` and its times as they were, so the next step
    extrapolates through distinct times as before."""
    sim = tiny_cap()
    for _ in range(5):
        sim.step()
    times, past, last = sim.state.lam_past_times, sim.material_points.lam_past.copy(), \
        sim.shape.lam.copy()
    sim.update_shape_functions()
    assert sim.state.lam_past_times == times
    np.testing.assert_array_equal(sim.material_points.lam_past, past)
    np.testing.assert_array_equal(sim.material_points.lam0, last)
    assert sim.shape.iterations.max() <= 1  # the same positions: converged at the start
    sim.step()
    assert len(set(sim.state.lam_past_times)) == 3 and np.isfinite(sim.material_points.lam0).all()

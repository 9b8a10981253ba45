"""The solver's persistent shape-function buffers and its bookkeeping kernels (fortran/csr.f90)
change no result: a run that reuses the buffers equals one that allocates at every step, bit for
bit; the kinetic energy booked for discarded points, the supports and the unconnected failed
points equal their numpy definitions."""

import math
import sys
from pathlib import Path

import numpy as np

import reference_erosion as ref
from pyotm import _kernels
from pyotm._threads import using_threads
from pyotm.erosion import discarded_points

sys.path.insert(0, str(Path(__file__).parent))
from test_fracture_solver import split_bar  # noqa: E402


def run(sim, steps):
    energies = []
    for _ in range(steps):
        sim.step()
        energies.append(sim.discarded_kinetic_energy)
    return energies


def test_reused_buffers_give_the_results_of_fresh_arrays():
    reused, fresh = split_bar(), split_bar()
    fresh._shape_buffers = lambda nnz, compact: None  # maxent.shape_functions allocates
    buffers = []
    for _ in range(30):
        reused.step()
        fresh.step()
        buffers.append((reused.shape.values.ctypes.data,
                        reused.shape.gradient_matrix.ctypes.data))
        for a, b in ((reused.nodes.x, fresh.nodes.x), (reused.nodes.v, fresh.nodes.v),
                     (reused.material_points.F, fresh.material_points.F),
                     (reused.material_points.failed, fresh.material_points.failed),
                     (reused.discarded, fresh.discarded), (reused.shape.values, fresh.shape.values),
                     (reused.shape.gradient_matrix, fresh.shape.gradient_matrix),
                     (reused.shape.gradient_offset, fresh.shape.gradient_offset)):
            assert np.array_equal(a, b)
        assert reused.discarded_kinetic_energy == fresh.discarded_kinetic_energy
    assert fresh.discarded_kinetic_energy > 0  # points were discarded while the nodes moved
    # one set of buffers, overwritten in place (the split bar never outgrows its first)
    assert len({v for v, _ in buffers}) == 1 and len({g for _, g in buffers}) == 1


def test_buffers_grow_once_with_headroom_and_the_old_pair_is_released():
    """Rows that outgrow the buffers get a pair BUFFER_HEADROOM larger; the old pair is gone
    (``_release_shape``, at the lists' update, let go of the functions that viewed it); rows a
    little smaller use the same pair, rows much smaller (compact rows after the Verlet rows of
    the construction) a smaller one; the points' coefficients keep their buffers."""
    import gc
    import weakref

    from pyotm.solver import BUFFER_HEADROOM

    sim = split_bar()
    values, _ = sim._buffers
    coefficients = sim._point_buffers
    nnz = len(sim.shape.values)  # the Verlet rows of the construction
    assert len(values) == int(nnz * (1 + BUFFER_HEADROOM)) + 1
    old = weakref.ref(values)
    del values
    larger = len(sim._buffers[0]) + 1  # than the capacity
    sim._release_shape()
    v, i, *points = sim._shape_buffers(larger, False)
    gc.collect()
    assert old() is None and sim.shape is None
    assert v.shape == (larger,) and i is None  # no ids for the Verlet rows
    assert len(sim._buffers[0]) == int(larger * (1 + BUFFER_HEADROOM)) + 1
    assert np.shares_memory(v, sim._buffers[0]) and sim._buffers[1] is None
    assert all(a is b for a, b in zip(points, coefficients))  # the points' buffers stay
    m, n = len(sim.material_points), len(sim.nodes)
    assert [b.shape for b in points] == [(m, 3, 3), (m, 3), (m, 3), (n, 3)]
    assert sim._shape_buffers(larger - 10, False)[0].base is sim._buffers[0]  # the same pair
    within = int(len(sim._buffers[0]) / (1 + 0.5 * BUFFER_HEADROOM)) + 1  # half the headroom
    sim._shape_buffers(within, False)
    assert len(sim._buffers[0]) == int(within * (1 + BUFFER_HEADROOM)) + 1
    v, i, *_ = sim._shape_buffers(nnz // 2, True)  # compact rows: the whole (smaller) pair
    assert len(v) == int(nnz // 2 * (1 + BUFFER_HEADROOM)) + 1
    assert all(a is b for a, b in zip((v, i), sim._buffers))
    assert i.dtype == np.intc and i.shape == v.shape


def test_discarded_kinetic_energy_is_the_lumped_nodal_energy(no_array_copies):
    sim = split_bar()
    run(sim, 5)
    shape, v2 = sim.shape, np.sum(sim.nodes.v**2, axis=1)
    rows = np.flatnonzero(~sim.discarded).astype(np.intc)
    lumped = np.empty(len(rows))
    with no_array_copies():
        _kernels.lumped_speed_squared(shape.indptr, shape.indices, shape.values, v2, rows, lumped)
    expected = [shape.values[shape.indptr[p]:shape.indptr[p + 1]]
                @ v2[shape.indices[shape.indptr[p]:shape.indptr[p + 1]]] for p in rows]
    np.testing.assert_allclose(lumped, expected, rtol=1e-14, atol=0)
    sim.discarded_kinetic_energy = 0.0
    newly = sim.discarded.copy()
    newly[rows[:3]] = True
    sim.material_points.failed[rows[:3]] = True
    sim._discard(newly)
    # correctly rounded (math.fsum), so the same bits whatever the BLAS and its alignment
    assert sim.discarded_kinetic_energy == 0.5 * math.fsum(sim.material_points.mass[rows[:3]]
                                                           * lumped[:3])


def test_supports_and_unconnected_points_equal_their_definitions(no_array_copies):
    sim = split_bar()
    run(sim, 10)
    with no_array_copies():
        indptr, indices = sim.support()
        discarded = discarded_points(indptr, indices, sim.material_points.failed)
    shape = sim.shape
    for p in range(len(sim.material_points)):
        row = slice(shape.indptr[p], shape.indptr[p + 1])
        assert np.array_equal(indices[indptr[p]:indptr[p + 1]],
                              shape.indices[row][shape.values[row] != 0])
    failed = sim.material_points.failed
    assert np.array_equal(discarded, ref.discarded_points(indptr, indices, failed))
    assert np.any(discarded) and np.any(failed & ~discarded)
    for threads in (1, 2, 3):  # the same set whatever the threads
        with using_threads(threads):
            assert np.array_equal(discarded_points(shape.indptr, shape.indices, failed,
                                                   values=shape.values), discarded)


def test_the_discard_test_split_between_ranks_equals_the_whole(no_array_copies):
    """The rows of a distributed run's ranks find their unconnected points from the live nodes
    of every rank (``combine_live``, the ranks' logical or): the set of one process, which a
    rank's own live nodes alone do not give (here one "rank" holds the bar's failed points,
    and their live nodes are all the other's). ``live_nodes`` is the numpy definition."""
    from pyotm.erosion import unconnected_failed

    sim = split_bar()
    run(sim, 10)
    shape, failed = sim.shape, sim.material_points.failed
    whole = discarded_points(shape.indptr, shape.indices, failed, values=shape.values)
    m, n = len(failed), len(sim.nodes)

    def rows(points):
        lengths = np.diff(shape.indptr)[points]
        ptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.intc)
        entries = np.concatenate([np.arange(shape.indptr[p], shape.indptr[p + 1]) for p in points])
        return ptr, shape.indices[entries], shape.values[entries], failed[points]

    def live_of(ptr, indices, values, failed_rows):
        live = np.zeros(n, dtype=np.intc)
        with no_array_copies():
            _kernels.live_nodes(ptr, indices, values, 1, failed_rows.astype(np.intc), live)
        point = np.repeat(np.arange(len(failed_rows)), np.diff(ptr))
        expected = np.zeros(n, dtype=np.intc)
        expected[indices[(values != 0) & ~failed_rows[point]]] = 1
        assert np.array_equal(live, expected)
        return live

    broken, intact = np.flatnonzero(failed), np.flatnonzero(~failed)
    alone = []
    for mine, other in ((broken, intact), (intact, broken)):
        ptr, indices, values, failed_rows = rows(mine)
        others = live_of(*rows(other))
        calls = []

        def combine(live):
            calls.append(1)
            np.maximum(live, others, out=live)

        part = unconnected_failed(ptr, indices, failed_rows, None, values, n, combine)
        assert calls == [1] and np.array_equal(part, whole[mine])
        alone.append(np.array_equal(unconnected_failed(ptr, indices, failed_rows, None, values,
                                                       n), whole[mine]))
    assert np.any(whole) and not all(alone)


def test_a_rebuild_of_the_lists_does_not_hold_the_old_ones(monkeypatch):
    """At a rebuild of the nodal Verlet lists and of the epsilon-lists, the old lists are gone
    when the new ones are made: nothing else (the shape functions, the erosion's check) holds
    them, so the two never coexist."""
    import gc
    import weakref

    import pyotm.erosion as erosion_module
    import pyotm.neighbours as neighbours_module

    sim = split_bar()
    run(sim, 3)
    nb, eps = sim.neighbourhoods, sim.problem.erosion.neighbours
    old = {"nodal": weakref.ref(nb.indices), "epsilon": weakref.ref(eps.indices)}
    alive_at_build = {}

    def spying(name, search):
        def within_radius(*args, **kwargs):
            gc.collect()
            alive_at_build[name] = old[name]() is not None
            return search(*args, **kwargs)
        return within_radius

    monkeypatch.setattr(neighbours_module, "within_radius",
                        spying("nodal", neighbours_module.within_radius))
    monkeypatch.setattr(erosion_module, "within_radius",
                        spying("epsilon", erosion_module.within_radius))
    sim._release_shape()  # as at the lists' update (line 9)
    nb._build(sim.nodes.x, sim.material_points.x, sim.support_radius(), sim.discarded)
    eps._build(sim.material_points.x, ~sim.material_points.failed)
    assert alive_at_build == {"nodal": False, "epsilon": False}


def test_a_step_runs_numpys_blas_on_one_thread(monkeypatch):
    """Simulation.step limits the BLAS under numpy to _threads.BLAS_THREADS for its phases, run
    or scripted (OpenBLAS's pool spins beside the kernels' threads after each call), and gives
    the limit back after the step."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from pyotm._threads import BLAS_THREADS

    def blas_threads():
        return sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})

    sim, seen = split_bar(), []
    erode = sim.erode

    def recorded():
        seen.append(blas_threads())
        erode()

    monkeypatch.setattr(sim, "erode", recorded)
    with threadpool_limits(limits=2, user_api="blas"):
        assert blas_threads() == [2]
        sim.step()
        assert seen == [[BLAS_THREADS]] and blas_threads() == [2]

"""The OpenMP threads are pinned to cores only when a run is alone on the cores it may use."""

import json
import os
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import pytest

from pyotm.binding import PINNED, omp_threads, should_pin, usable_cores
from pyotm.cli import _requested_threads

CLEAN = {k: v for k, v in os.environ.items()
         if not k.startswith(("OMP_", "GOMP_", "KMP_", "OMPI_", "PMI_", "MV2_"))}


@pytest.mark.parametrize("threads, environ, cores, pin", [
    (None, {}, 2, True),                                   # the default: every core
    (2, {}, 2, True),
    (None, {"OMP_NUM_THREADS": "2"}, 2, True),
    (None, {"OMP_NUM_THREADS": "4,2"}, 4, True),           # nested lists: the outer count
    (1, {}, 2, False),                                     # two such runs would share core 0
    (None, {"OMP_NUM_THREADS": "1"}, 2, False),
    (4, {}, 2, False),                                     # oversubscribed
    (None, {}, 1, False),                                  # one core: nothing to pin
    (None, {"OMP_PROC_BIND": "false"}, 2, False),          # the user's choice stands
    (None, {"OMP_PLACES": "threads"}, 2, False),
    (None, {"GOMP_CPU_AFFINITY": "0-1"}, 2, False),
    (None, {"OMPI_COMM_WORLD_SIZE": "2", "OMPI_COMM_WORLD_RANK": "0"}, 2, False),
    (None, {"PMI_SIZE": "2", "PMI_RANK": "1"}, 2, False),  # ranks: the launcher binds them
    (None, {"PMI_SIZE": "1", "PMI_RANK": "0"}, 2, True),   # a launch of one rank is alone
])
def test_should_pin(threads, environ, cores, pin):
    assert should_pin(threads, environ, cores) is pin


def test_omp_threads_reads_the_environment_only_without_a_count():
    assert omp_threads(3, {"OMP_NUM_THREADS": "2"}) == 3
    assert omp_threads(None, {"OMP_NUM_THREADS": " 2 "}) == 2
    assert omp_threads(None, {"OMP_NUM_THREADS": "x"}) is None
    assert omp_threads(None, {"OMP_NUM_THREADS": "0"}) is None
    assert omp_threads(None, {}) is None


#: a fresh interpreter loads the kernels as ``pyotm run`` does and reports the policy, the
#: environment afterwards and the cores the main thread may then run on after a parallel kernel
PROBE = textwrap.dedent("""
    import json, os, sys
    import numpy as np
    from pyotm.binding import pinned_if_alone, proc_bind
    with pinned_if_alone(None) as pinned:
        from pyotm import _kernels
    x = np.random.default_rng(0).random((10_000, 3)).T  # (3, n), Fortran order
    _kernels.bounding_box(x, np.ones(10_000, np.int32))  # a parallel region binds the threads
    print(json.dumps({"pinned": pinned, "policy": proc_bind(),
                      "env": {k: os.environ.get(k) for k in ("OMP_PROC_BIND", "OMP_PLACES")},
                      "cores": sorted(os.sched_getaffinity(0))}))
""")


def probe(**environ) -> dict:
    result = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                            env={**CLEAN, **environ}, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.mark.skipif(usable_cores() < 2, reason="pinning needs two cores")
def test_a_process_alone_runs_pinned_and_leaves_the_environment_as_it_was():
    alone = probe()
    assert alone["pinned"] and alone["policy"] == "close", alone
    assert alone["env"] == {"OMP_PROC_BIND": None, "OMP_PLACES": None}, alone
    # the initial thread is bound to the first core it may use: it runs on one core now
    assert alone["cores"] == [min(os.sched_getaffinity(0))], alone


def test_a_user_affinity_or_an_mpi_launch_is_left_alone():
    own = probe(OMP_PROC_BIND="spread")
    assert not own["pinned"] and own["policy"] == "spread", own
    ranked = probe(PMI_SIZE="2", PMI_RANK="0")
    assert not ranked["pinned"] and ranked["policy"] == "false", ranked
    assert ranked["cores"] == sorted(os.sched_getaffinity(0)), ranked
    single = probe(OMP_NUM_THREADS="1")
    assert not single["pinned"] and single["policy"] == "false", single


def test_the_threads_a_run_asks_for_are_read_before_the_kernels_load(tmp_path):
    def args(**given):
        return SimpleNamespace(**{"threads": None, "resume": None, "config": None, **given})

    assert _requested_threads(args(threads=3)) == 3
    (tmp_path / "config.toml").write_text("[run]\nthreads = 1\n")
    assert _requested_threads(args(resume=str(tmp_path))) == 1
    assert _requested_threads(args(config=str(tmp_path / "config.toml"))) == 1
    assert _requested_threads(args(threads=2, resume=str(tmp_path))) == 2
    (tmp_path / "bad.toml").write_text("[run\n")
    assert _requested_threads(args(config=str(tmp_path / "bad.toml"))) is None
    assert _requested_threads(args(config=str(tmp_path / "missing.toml"))) is None
    assert _requested_threads(args()) is None
    assert set(PINNED) == {"OMP_PROC_BIND", "OMP_PLACES"}

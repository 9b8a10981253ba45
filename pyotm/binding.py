"""The OpenMP threads pinned to cores when a run has the cores it may use to itself.

A kernel's threads that move between cores lose their caches and, in the serial phases between
kernels, wake on a core other than the one whose cache holds the data. ``OMP_PROC_BIND=close
OMP_PLACES=cores`` keeps thread k on core k. That is right only for a process that owns its
cores: a pinned process always starts its threads on the first core it may use, so two 1-thread
runs side by side, or MPI ranks that the launcher does not bind, would share one core.
:func:`pinned_if_alone` therefore pins only a single process (no MPI launch) whose thread count
is the number of cores it may use, and only where the user has set no affinity of their own.

libgomp reads these variables once, when the kernels' library is loaded, so ``pyotm run`` calls
this before its first import of :mod:`pyotm._kernels`; where the kernels are already loaded (a
Python session that ran something before) nothing changes. docs/parallel.md, "Threads", has the
measurements.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

from .launch import launched_ranks

#: the affinity a process that is alone on its cores runs with
PINNED = {"OMP_PROC_BIND": "close", "OMP_PLACES": "cores"}
#: variables by which a user (or a launcher) has chosen an affinity: then pyotm sets none
USER_AFFINITY = ("OMP_PROC_BIND", "OMP_PLACES", "GOMP_CPU_AFFINITY", "KMP_AFFINITY")
#: omp_get_proc_bind()'s values, by name
PROC_BIND_NAMES = {0: "false", 1: "true", 2: "primary", 3: "close", 4: "spread"}


def usable_cores() -> int:
    """The number of cores this process may run on (its affinity mask)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def omp_threads(threads: int | None, environ) -> int | None:
    """The threads a run will use: ``threads``, else the first of ``OMP_NUM_THREADS``, else
    ``None`` (OpenMP's default, one per usable core)."""
    if threads is not None:
        return threads
    text = environ.get("OMP_NUM_THREADS", "").split(",")[0].strip()
    return int(text) if text.isdigit() and int(text) > 0 else None


def should_pin(threads: int | None, environ, cores: int) -> bool:
    """Whether a run of ``threads`` OpenMP threads (``None``: the default) is alone on its
    ``cores``: one process, every usable core used, no affinity chosen by the user."""
    if launched_ranks(environ)[0] > 1 or any(name in environ for name in USER_AFFINITY):
        return False
    threads = omp_threads(threads, environ)
    return cores > 1 and threads in (None, cores)


@contextmanager
def pinned_if_alone(threads: int | None):
    """Load the kernels inside this block with their threads pinned where :func:`should_pin`
    says so; the environment is as before after it. Yields whether it pinned."""
    pin = ("pyotm._kernels" not in sys.modules
           and should_pin(threads, os.environ, usable_cores()))
    saved = {name: os.environ.get(name) for name in PINNED}
    if pin:
        os.environ.update(PINNED)
    try:
        yield pin
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def proc_bind() -> str:
    """The OpenMP affinity policy the kernels run with (``"false"`` when not pinned)."""
    from . import _kernels

    return PROC_BIND_NAMES.get(int(_kernels.get_affinity_policy()), "unknown")

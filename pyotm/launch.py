"""The MPI launch this process belongs to, read from the launcher's environment.

pyotm runs on one process (OpenMP threads inside it); the domain decomposition over MPI ranks is
not built yet. Started by ``mpiexec -n R`` with R > 1, every rank would run the whole problem
and write into the same run directory, so ``pyotm run`` refuses instead: rank 0 says why in one
line and every rank exits with status 2. The launchers' own variables are read (no mpi4py
needed): Open MPI, MPICH / Intel MPI (Hydra's PMI) and MVAPICH2.
"""

from __future__ import annotations

import os

#: (size, rank) environment variables of each launcher
LAUNCHER_VARIABLES = (("OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"),
                      ("PMI_SIZE", "PMI_RANK"),
                      ("MV2_COMM_WORLD_SIZE", "MV2_COMM_WORLD_RANK"))


def launched_ranks(environ=None) -> tuple[int, int]:
    """``(size, rank)`` of the MPI launch of this process; ``(1, 0)`` when none."""
    environ = os.environ if environ is None else environ
    for size_name, rank_name in LAUNCHER_VARIABLES:
        size = environ.get(size_name)
        if size is not None:
            try:
                return max(int(size), 1), int(environ.get(rank_name, 0))
            except ValueError:
                continue
    return 1, 0


def one_rank_message(size: int) -> str:
    return (f"pyotm was started on {size} MPI ranks, but it runs on one (the MPI decomposition is "
            f"not built yet): run it without mpiexec, with --threads for the cores of the machine")

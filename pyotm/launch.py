"""The MPI launch this process belongs to, read from the launcher's environment.

Started by ``mpiexec -n R`` with R > 1, ``pyotm run`` splits the material points between the
ranks (:mod:`pyotm.distributed`, through mpi4py); without a launcher it runs on one process and
never imports mpi4py. The launchers' own variables are read, so that the question needs no MPI:
Open MPI, MPICH / Intel MPI (Hydra's PMI) and MVAPICH2.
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

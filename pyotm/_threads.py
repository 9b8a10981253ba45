"""Thread count of the OpenMP kernels.

By default the kernels use ``OMP_NUM_THREADS`` (or every core when it is unset). The public entry
points take ``threads=`` to override it for the duration of one call.
"""

from contextlib import contextmanager

from . import _kernels


def max_threads() -> int:
    """Number of OpenMP threads the kernels use now."""
    return int(_kernels.get_max_threads())


@contextmanager
def using_threads(threads: int | None):
    """Run the enclosed kernels with ``threads`` OpenMP threads (``None``: leave as is)."""
    if threads is None:
        yield
        return
    if not isinstance(threads, (int,)) or isinstance(threads, bool) or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    previous = max_threads()
    _kernels.set_num_threads(threads)
    try:
        yield
    finally:
        _kernels.set_num_threads(previous)

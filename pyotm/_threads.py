"""Thread count of the OpenMP kernels, and of the BLAS under numpy beside them.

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


#: threads of the BLAS under numpy while pyotm computes: its calls here are small (dot products
#: of per-point arrays, 3 x 3 algebra), and OpenBLAS's own pool of a thread per core spins after
#: each call beside the OpenMP kernels' threads (docs/parallel.md, "Threads")
BLAS_THREADS = 1

_controller = None  # threadpoolctl's view of the loaded libraries, made once (a scan: 0.4 ms)


@contextmanager
def limited_blas():
    """The enclosed code with numpy's BLAS on ``BLAS_THREADS`` threads (threadpoolctl)."""
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController
        _controller = ThreadpoolController()
    with _controller.limit(limits=BLAS_THREADS, user_api="blas"):
        yield

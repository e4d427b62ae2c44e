"""Thread count of the compiled kernels for small jobs."""

from __future__ import annotations

import contextlib

#: below this many cells (or points) the numba kernels run on one thread: on a busy
#: machine the parallel threads' barrier costs milliseconds, more than the work
SERIAL_BELOW = 32768


def parallel_pays(work: int, threshold: int = SERIAL_BELOW) -> bool:
    """Whether a kernel with a serial and a parallel variant should run the parallel one
    on ``work`` cells: from ``threshold`` on, and when numba may use more than one thread.

    The parallel variants are compiled only when first chosen: a parallel loop costs
    numba several seconds more to compile than a serial one, which small grids (every
    first run) need not pay.  Both variants give the same result, bit for bit: each cell
    is computed on its own."""
    import numba

    return work >= threshold and numba.get_num_threads() > 1


@contextlib.contextmanager
def serial_below(work: int, threshold: int = SERIAL_BELOW):
    """Run the enclosed numba kernels on one thread when ``work < threshold``."""
    import numba

    before = numba.get_num_threads()
    if work < threshold and before > 1:
        numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


#: from this many query points scipy's k-d tree queries run on all cores
QUERY_THREADS_FROM = 4096


def query_workers(work: int, threshold: int = QUERY_THREADS_FROM) -> int:
    """``workers`` for scipy's ``cKDTree`` queries of ``work`` points: all cores (``-1``)
    for large queries, one thread for small ones -- and one thread whenever numba runs on
    one (``NUMBA_NUM_THREADS=1``, or :func:`numba.set_num_threads`), so that a process
    told to use one core (an ensemble's task beside others) uses one.  A query's answer
    does not depend on it."""
    import numba

    return -1 if work >= threshold and numba.get_num_threads() > 1 else 1

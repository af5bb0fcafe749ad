"""Parallel loops of the kernels: independent work items on Python threads running ``nogil`` kernels.

A kernel's parallel loop over rows, bands or chunks of triangles is written as a plain
``@njit(cache=True, nogil=True)`` function over a half-open range of items ``[lo, hi)``;
:func:`run_items` cuts the items into a few ranges per thread and runs them on a thread
pool. This replaces ``parallel=True`` + ``prange``: the parfor passes re-type and re-optimise
a loop's whole body a second time, which cost 1.5-5 s of compile per kernel (measured on the
comparison and raster kernels), while threads over a nogil function cost nothing extra.

The items write disjoint outputs, so the result does not depend on how they are cut or in
which order they run: bit-identical whatever the thread count. The thread count is Numba's
(``NUMBA_NUM_THREADS``, ``numba.set_num_threads``), so existing controls keep working.
"""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numba
from numba.np.ufunc import parallel as numba_parallel

# Ranges per thread: enough to balance uneven items (dense bands, big triangles), few enough
# that the per-range overhead (a few microseconds) does not count.
RANGES_PER_THREAD = 8

_pools: dict = {}
_pools_lock = threading.Lock()


def _pool(threads: int) -> ThreadPoolExecutor:
    """The process's pool of ``threads`` worker threads (made on first use)."""
    with _pools_lock:
        pool = _pools.get(threads)
        if pool is None:
            pool = _pools[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="shadowlab")
        return pool


def thread_count() -> int:
    """Numba's thread count for the calling thread (``numba.get_num_threads()``), without
    launching Numba's own thread pool when nothing has set it: ``numba.set_num_threads``
    launches the pool first, so before that the count is ``NUMBA_NUM_THREADS``. No kernel here
    uses Numba's pool, and launching it cost ~30 ms of every command's start."""
    if getattr(numba_parallel, "_is_initialized", True):
        return numba.get_num_threads()
    return numba.config.NUMBA_NUM_THREADS


def run_items(kernel, n_items: int, *args) -> None:
    """Run ``kernel(*args, lo, hi)`` over items ``[0, n_items)`` cut into ranges, in parallel.

    ``kernel`` is an ``@njit(nogil=True)`` dispatcher whose last two arguments are the int64
    bounds of its range; it must write only its own items' outputs. With one thread (or one
    item) it runs once, in the calling thread. The first range of a dispatcher not yet
    compiled in this process runs in the calling thread first, so it is compiled (or loaded
    from the cache) once, not by every worker at the same time. Exceptions propagate.
    """
    threads = thread_count()
    if n_items <= 0:
        return
    if threads <= 1 or n_items == 1:
        kernel(*args, 0, n_items)
        return
    n_ranges = min(n_items, threads * RANGES_PER_THREAD)
    bounds = [n_items * i // n_ranges for i in range(n_ranges + 1)]
    first = 0
    if not kernel.signatures:
        kernel(*args, bounds[0], bounds[1])
        first = 1
    pool = _pool(threads)
    futures = [pool.submit(kernel, *args, bounds[i], bounds[i + 1]) for i in range(first, n_ranges)]
    for future in futures:
        future.result()

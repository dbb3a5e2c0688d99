"""Parallel loops over compiled kernels on a thread pool (instead of numba's ``parallel=True``).

A kernel written as ``@njit(cache=True, nogil=True)`` over a half-open range ``lo:hi`` of its
loop releases the GIL while it runs, so Python threads running it on disjoint ranges use all
cores, as a ``prange`` loop does. Compiling is the difference: numba's parfor pass outlines a
``prange`` body into a separate function and re-optimises everything it calls two more times,
which doubled the first-run compile time of the demo's kernels (60 s of CPU against 34 s
serial). :func:`run_chunks` runs the same loop from a thread pool and compiles nothing extra.

The pool has :func:`numba.get_num_threads` workers (``NUMBA_NUM_THREADS``,
``numba.set_num_threads``) and is made again after a fork.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

#: Chunks per worker thread: small enough to balance uneven work, large enough that the
#: dispatch (tens of microseconds a chunk) never shows.
CHUNKS_PER_THREAD = 4

_pools: dict[tuple[int, int], ThreadPoolExecutor] = {}
_lock = threading.Lock()
_worker = threading.local()


def _mark_worker() -> None:
    _worker.inside = True


def _pool(nthreads: int) -> ThreadPoolExecutor:
    key = (os.getpid(), nthreads)  # a forked child has the parent's dict but none of its threads
    with _lock:
        pool = _pools.get(key)
        if pool is None:
            pool = _pools[key] = ThreadPoolExecutor(nthreads, thread_name_prefix="crossdomain-kernel",
                                                    initializer=_mark_worker)
        return pool


def chunk_bounds(n: int, nchunks: int) -> list[tuple[int, int]]:
    """``nchunks`` (at most ``n``) contiguous, near-equal, non-empty ranges covering ``0:n``.

    Examples
    --------
    >>> chunk_bounds(10, 3)
    [(0, 3), (3, 6), (6, 10)]
    >>> chunk_bounds(2, 4)
    [(0, 1), (1, 2)]
    """
    nchunks = max(1, min(nchunks, n))
    return [(n * c // nchunks, n * (c + 1) // nchunks) for c in range(nchunks)]


def run_chunks(kernel: Callable[..., Any], n: int, *args: Any, min_chunk: int = 1) -> list[Any]:
    """``[kernel(lo, hi, *args) for (lo, hi) in chunks of 0:n]``, the calls spread over threads.

    ``kernel`` must release the GIL (``@njit(nogil=True)``) and write only its own range of
    any output, so the result never depends on the chunking. Ranges hold at least
    ``min_chunk`` items where ``n`` allows; with one thread, ``n < 2 * min_chunk`` or when
    called from a pool thread, one call ``kernel(0, n, *args)`` runs in the caller's thread.
    Results come back in range order.

    Examples
    --------
    >>> sum(run_chunks(lambda lo, hi, scale: scale * (hi - lo), 10, 2))
    20
    """
    import numba

    nthreads = numba.get_num_threads()
    nchunks = min(nthreads * CHUNKS_PER_THREAD, max(1, n // max(1, min_chunk)))
    if nthreads == 1 or nchunks == 1 or n <= 1 or getattr(_worker, "inside", False):
        return [kernel(0, n, *args)]
    bounds = chunk_bounds(n, nchunks)
    pool = _pool(nthreads)
    futures = [pool.submit(kernel, lo, hi, *args) for lo, hi in bounds]
    return [f.result() for f in futures]

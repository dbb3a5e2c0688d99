"""Parallel loops over compiled kernels on a thread pool (instead of numba's ``parallel=True``).

A kernel written as ``@njit(cache=True, nogil=True)`` over a half-open range ``lo:hi`` of its
loop releases the GIL while it runs, so Python threads running it on disjoint ranges use all
cores, as a ``prange`` loop does. Compiling is the difference: numba's parfor pass outlines a
``prange`` body into a separate function and re-optimises everything it calls two more times,
which doubled the first-run compile time of the demo's kernels (60 s of CPU against 34 s
serial). :func:`run_chunks` runs the same loop from a thread pool and compiles nothing extra.

The pool has :func:`kernel_threads` workers: :func:`numba.get_num_threads` (``NUMBA_NUM_THREADS``,
``numba.set_num_threads``) or the process's pin by :func:`set_kernel_threads` when that is fewer (a
Dask worker process sharing a machine's cores with others); it is made again after a fork.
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
_pinned: int | None = None
_limits: Any = None
_saved_env: dict[str, str | None] = {}
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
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


def available_cores() -> int:
    """CPUs this process may run on (its affinity mask, e.g. ``taskset`` or a container's
    cpuset), else :func:`os.cpu_count`.

    Examples
    --------
    >>> 1 <= available_cores() <= (os.cpu_count() or 1)
    True
    """
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def kernel_threads() -> int:
    """Threads a parallel kernel loop uses in this process (module docstring).

    Examples
    --------
    >>> kernel_threads() >= 1
    True
    """
    import numba

    n = numba.get_num_threads()
    return n if _pinned is None else min(n, _pinned)


def set_kernel_threads(nthreads: int | None) -> int | None:
    """Pin this process's compute threads to ``nthreads`` (None: unpin); returns the previous pin.

    Sets the kernels' pool (:func:`run_chunks`), OpenCV's (``cv2.setNumThreads``), the BLAS /
    OpenMP pools that threadpoolctl finds, torch's intra-op threads when torch is loaded, and
    ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS`` for libraries loaded
    later. One Dask worker process of W on a machine of C cores pins itself to ``C // W``, so W
    workers use the C cores once instead of W x C threads fighting over them.

    Examples
    --------
    >>> previous = set_kernel_threads(1)
    >>> kernel_threads()
    1
    >>> _ = set_kernel_threads(previous)
    """
    global _pinned, _limits
    import sys

    if nthreads is not None and int(nthreads) < 1:
        raise ValueError(f"nthreads: expected >= 1 or None, got {nthreads}")
    previous, _pinned = _pinned, None if nthreads is None else int(nthreads)
    if previous is None and _pinned is not None:
        _saved_env.update({var: os.environ.get(var) for var in _THREAD_VARS})
    if _pinned is None:   # unpin: the libraries' defaults and the environment as they were
        for var, value in _saved_env.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value
        _saved_env.clear()
        if _limits is not None:
            _limits.restore_original_limits()
            _limits = None
    for var in _THREAD_VARS if _pinned is not None else ():
        os.environ[var] = str(_pinned)
    try:
        import cv2

        cv2.setNumThreads(-1 if _pinned is None else _pinned)   # -1: OpenCV's default
    except ImportError:  # pragma: no cover - opencv is a dependency
        pass
    if _pinned is not None:
        kernel_threads()   # numba loads its threading layer (an OpenMP runtime may come with it) first
        try:
            from threadpoolctl import threadpool_limits

            if _limits is not None:
                _limits.restore_original_limits()
            _limits = threadpool_limits(limits=_pinned)   # not used as a context: stays until unpinned
        except ImportError:  # pragma: no cover - optional
            pass
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        torch.set_num_threads(_pinned if _pinned is not None else os.cpu_count() or 1)
    return previous


def pin_late_libraries() -> None:
    """Apply this process's pin to torch when it was loaded after :func:`set_kernel_threads`
    (a segmenter built inside a worker); cheap, so called once per built segmenter."""
    import sys

    if _pinned is not None and "torch" in sys.modules:
        torch = sys.modules["torch"]
        if torch.get_num_threads() != _pinned:
            torch.set_num_threads(_pinned)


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
    nthreads = kernel_threads()
    nchunks = min(nthreads * CHUNKS_PER_THREAD, max(1, n // max(1, min_chunk)))
    if nthreads == 1 or nchunks == 1 or n <= 1 or getattr(_worker, "inside", False):
        return [kernel(0, n, *args)]
    bounds = chunk_bounds(n, nchunks)
    pool = _pool(nthreads)
    futures = [pool.submit(kernel, lo, hi, *args) for lo, hi in bounds]
    return [f.result() for f in futures]

"""Kernel loops on the thread pool: results independent of the thread count and the chunking."""

import threading

import numba
import numpy as np
import pytest

from crossdomain import _threads
from crossdomain._threads import chunk_bounds, run_chunks


@pytest.mark.parametrize("n, nchunks", [(0, 3), (1, 8), (7, 3), (100, 8), (5, 5)])
def test_chunks_cover_the_range_once_in_order(n, nchunks):
    bounds = chunk_bounds(n, nchunks)
    covered = [i for lo, hi in bounds for i in range(lo, hi)]
    assert covered == list(range(n))
    assert all(hi > lo for lo, hi in bounds) or n == 0
    assert len(bounds) == max(1, min(nchunks, n))


def test_results_come_back_in_range_order_from_several_threads():
    seen = set()

    def kernel(lo, hi, scale):
        seen.add(threading.current_thread().name)
        return [scale * i for i in range(lo, hi)]

    parts = run_chunks(kernel, 1000, 3)
    assert [x for part in parts for x in part] == [3 * i for i in range(1000)]
    if numba.get_num_threads() > 1:
        assert any(name.startswith("crossdomain-kernel") for name in seen)


def test_min_chunk_and_one_thread_run_in_the_callers_thread():
    caller = threading.current_thread().name
    names = []
    run_chunks(lambda lo, hi: names.append(threading.current_thread().name), 100, min_chunk=100)
    assert names == [caller]
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        names.clear()
        assert run_chunks(lambda lo, hi: (lo, hi), 100) == [(0, 100)]
    finally:
        numba.set_num_threads(previous)


def test_a_call_from_a_pool_thread_does_not_wait_on_the_pool():
    # nested use (a kernel wrapper called inside a pool task) runs serially instead of deadlocking
    inner = run_chunks(lambda lo, hi: (threading.current_thread().name, run_chunks(lambda a, b: (a, b), 50)), 4)
    assert all(parts == [(0, 50)] for _, parts in inner)  # one call in the pool thread itself


def test_an_exception_in_a_chunk_reaches_the_caller():
    def kernel(lo, hi):
        if lo > 0:
            raise ValueError(f"chunk {lo}")
        return hi

    with pytest.raises(ValueError, match="chunk"):
        run_chunks(kernel, 100)


def test_knn_features_and_regions_do_not_depend_on_the_thread_count():
    from crossdomain.refine import compute_features, knn_graph, region_growing

    rng = np.random.default_rng(3)
    n = 40_000  # > 2 chunks of the grid kernels (2 * MIN_CHUNK points)
    xyz = np.column_stack([rng.random((n, 2)) * 40.0, 0.01 * rng.standard_normal(n)])
    xyz[: n // 4, 2] += xyz[: n // 4, 0] * 0.5  # a ramp: two surfaces
    results = []
    previous = numba.get_num_threads()
    for threads in (1, previous):
        numba.set_num_threads(threads)
        try:
            g = knn_graph(xyz, k=12)
            f = compute_features(xyz, graph=g)
            results.append((g.indices.copy(), g.distances.copy(), f["planarity"].copy(),
                            region_growing(xyz, graph=g, features=f, min_region_size=20)))
        finally:
            numba.set_num_threads(previous)
    for a, b in zip(*results):
        np.testing.assert_array_equal(a, b)
    assert _threads.CHUNKS_PER_THREAD >= 1


def test_a_pin_caps_the_kernel_pool_opencv_and_blas_and_unpinning_restores_them():
    import os

    import cv2
    from threadpoolctl import threadpool_info

    from crossdomain._threads import kernel_threads, set_kernel_threads

    cv_default, omp = cv2.getNumThreads(), os.environ.get("OMP_NUM_THREADS")
    blas_default = {p["filepath"]: p["num_threads"] for p in threadpool_info()}
    previous = set_kernel_threads(1)
    try:
        assert previous is None
        assert kernel_threads() == 1 and cv2.getNumThreads() == 1
        assert os.environ["OMP_NUM_THREADS"] == "1"
        assert [(p["internal_api"], p["num_threads"]) for p in threadpool_info() if p["num_threads"] != 1] == []
        threads = []
        run_chunks(lambda lo, hi: threads.append(threading.current_thread().name), 1000)
        assert threads == [threading.current_thread().name]   # one call, in the caller's thread
    finally:
        set_kernel_threads(None)
    assert kernel_threads() == numba.get_num_threads()
    assert cv2.getNumThreads() == cv_default and os.environ.get("OMP_NUM_THREADS") == omp
    restored = {p["filepath"]: p["num_threads"] for p in threadpool_info()}
    assert {f: restored[f] for f in blas_default} == blas_default
    with pytest.raises(ValueError, match="nthreads"):
        set_kernel_threads(0)


def test_torch_loaded_after_the_pin_gets_it_from_the_segmenter_build():
    torch = pytest.importorskip("torch")
    from crossdomain._threads import pin_late_libraries, set_kernel_threads

    before = torch.get_num_threads()
    try:
        set_kernel_threads(1)
        torch.set_num_threads(max(2, before))   # as a torch loaded after the pin starts
        pin_late_libraries()
        assert torch.get_num_threads() == 1
    finally:
        set_kernel_threads(None)
        torch.set_num_threads(before)

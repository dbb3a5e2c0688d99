"""Benchmark: our z-buffer (depth + index) against Open3D's ``project_to_depth_image`` (depth only).

Same random points (uniform over a 1920x1080 view, depth 1-10 m), same process, warm-up first,
best of ``--repeats`` runs (ours with and without splat interleaved; Open3D, ten times slower, a
third as often). Prints points/s of both, their ratio, the memory-bandwidth floor (bytes the
z-buffer must read and write / the measured NumPy copy speed), the peak memory of one call
(tracemalloc: NumPy allocations, as a multiple of the input's size) and the cost of a 3x3 splat
(radius 1) relative to none.

    python benchmarks/zbuffer.py [--sizes 1000000 10000000] [--repeats 9]

Targets (issue 3, on 2 cores): 10M points in <= 0.10 s and >= 5x Open3D, 1M in <= 15 ms,
splat r=1 <= 1.5x none, peak memory < 3x the input.
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tracemalloc

import numba
import numpy as np

from crossdomain.core import PinholeCamera, Rigid3
from crossdomain.geometry import zbuffer

WIDTH, HEIGHT = 1920, 1080
CAMERA = PinholeCamera(width=WIDTH, height=HEIGHT, fx=1000.0, fy=1000.0, cx=959.5, cy=539.5)


def random_points(n: int, rng: np.random.Generator) -> np.ndarray:
    z = rng.uniform(1.0, 10.0, n)
    u = rng.uniform(-0.5, WIDTH - 0.5, n)
    v = rng.uniform(-0.5, HEIGHT - 0.5, n)
    return np.stack([(u - CAMERA.cx) / CAMERA.fx * z, (v - CAMERA.cy) / CAMERA.fy * z, z], axis=1)


def best_of(fns: dict, repeats: int) -> dict:
    """Best wall-clock and process CPU seconds of each function over ``repeats`` rounds, after
    a warm-up round (compilation, page faults of the scratch buffers). The functions run
    interleaved, so that a change in the machine's load hits all of them alike."""
    for fn in fns.values():
        fn()
    best = {name: (np.inf, np.inf) for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            best[name] = min(best[name], (time.perf_counter() - t0, time.process_time() - c0))
    return best


def copy_bandwidth(nbytes: int, repeats: int) -> float:
    """Bytes per second moved (read + write) by ``np.copyto`` of an ``nbytes`` array."""
    src = np.ones(nbytes // 8)
    dst = np.empty_like(src)
    t = best_of({"copy": lambda: np.copyto(dst, src)}, repeats)["copy"][0]
    return 2 * src.nbytes / t


def peak_bytes(fn) -> int:
    tracemalloc.start()
    tracemalloc.reset_peak()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def _cpu_pressure() -> str:
    try:
        with open("/proc/pressure/cpu") as f:
            return f.readline().strip()
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000_000, 10_000_000])
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()

    import open3d as o3d

    rng = np.random.default_rng(0)
    identity = Rigid3.identity()
    intrinsics = o3d.core.Tensor(CAMERA.K)
    extrinsics = o3d.core.Tensor(np.eye(4))
    zbuffer(CAMERA, identity, random_points(10, rng))  # compile / load the cached kernels
    print(f"{os.cpu_count()} CPUs, numba {numba.get_num_threads()} threads ({numba.threading_layer()}), "
          f"view {WIDTH}x{HEIGHT}")
    bandwidth = copy_bandwidth(256 * 2**20, args.repeats)
    print(f"numpy copy bandwidth (read + write): {bandwidth / 1e9:.1f} GB/s")
    for n in args.sizes:
        points = random_points(n, rng)
        cloud_o3d = o3d.t.geometry.PointCloud(o3d.core.Tensor(points.astype(np.float32)))  # Open3D wants float32

        def ours(radius: int = 0) -> None:
            zbuffer(CAMERA, identity, points, radius_px=radius)

        def theirs() -> None:
            cloud_o3d.project_to_depth_image(WIDTH, HEIGHT, intrinsics, extrinsics, depth_scale=1.0, depth_max=100.0)

        best = best_of({"ours": ours, "splat": lambda: ours(1)}, args.repeats)
        best.update(best_of({"open3d": theirs}, max(2, args.repeats // 3)))
        (t_ours, cpu_ours), (t_splat, _), (t_o3d, cpu_o3d) = best["ours"], best["splat"], best["open3d"]
        moved = points.nbytes + WIDTH * HEIGHT * (4 + 8)  # read the points, write depth + index
        floor = moved / bandwidth
        peak = peak_bytes(ours)
        peak_splat = peak_bytes(lambda: ours(1))
        print(f"\n{n:,} points ({points.nbytes / 2**20:.0f} MiB float64)")
        print(f"  ours   depth+index {t_ours * 1e3:8.1f} ms  {n / t_ours / 1e6:8.1f} Mpoints/s  "
              f"(CPU {cpu_ours * 1e3:.0f} ms)")
        print(f"  open3d depth only  {t_o3d * 1e3:8.1f} ms  {n / t_o3d / 1e6:8.1f} Mpoints/s  "
              f"(CPU {cpu_o3d * 1e3:.0f} ms)")
        print(f"  ratio open3d / ours: {t_o3d / t_ours:.2f}x")
        print(f"  bandwidth floor {floor * 1e3:.1f} ms ({moved / 2**20:.0f} MiB at {bandwidth / 1e9:.1f} GB/s); "
              f"ours at {t_ours / floor:.1f}x the floor")
        print(f"  splat r=1 (3x3) {t_splat * 1e3:.1f} ms = {t_splat / t_ours:.2f}x none")
        print(f"  peak memory of one call: {peak / 2**20:.0f} MiB = {peak / points.nbytes:.2f}x input "
              f"(r=1: {peak_splat / 2**20:.0f} MiB = {peak_splat / points.nbytes:.2f}x); scratch kept between "
              f"calls: {(numba.get_num_threads() * (WIDTH + 2) * (HEIGHT + 2) * 8) / 2**20:.0f} MiB")
    print("\nwall-clock figures are only meaningful on an otherwise idle machine; CPU pressure now: "
          + _cpu_pressure())
    print(f"max RSS of the process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10:.0f} MiB")


if __name__ == "__main__":
    main()

"""Benchmark: kNN graph, PCA features and region growing, ours against the peers in one process.

    python benchmarks/refine.py [--points 1000000] [--big 10000000] [--repeats 2] [--order shuffled]

On the same synthetic survey (ground, walls, columns, vegetation; UTM-sized coordinates), k = 20:

1. kNN graph: ours (``knn_graph``, numba grid; the graph as the kernels read it, and with the
   permutation to the caller's rows that ``.indices`` costs on first use) vs scipy ``cKDTree``
   (``workers=-1``), pgeof's nanoflann ``knn_search`` and Open3D's ``core.nns`` where installed.
2. Features including the kNN: ours vs pgeof (``knn_search`` + ``compute_features``),
   jakteristics (radius search, radius = our median 20-NN distance), Open3D
   ``estimate_covariances`` + NumPy, and plain NumPy (cKDTree + batched ``eigh``).
3. Features on a given graph: ours vs pgeof ``compute_features`` on the same CSR.
4. Region growing: ours (``region_growing(xyz, k=20)``, which keeps everything in spatial
   order; the three public steps; the growth alone) vs cKDTree + NumPy edge filter +
   ``scipy.sparse.csgraph.connected_components`` on our features.
5. ``--big`` points (default 10M): ours only: region growing end to end, kNN, features.

``--table`` prints instead the table of issue 32: at ``--points`` (1M) kNN (caller-order
``.indices`` included) and kNN + features, ours and pgeof, on shuffled and on scan-order input
(``spatial_order``), the two timed alternately in one process (best of ``--repeats``); then at
``--big`` points in scan order region growing end to end against pgeof's kNN + features on the
same points, with each one's peak memory above the input.

Prints seconds (best of ``--repeats`` in this process, after a warm-up that compiles), million
points per second, the peak resident memory above the start of the call (one run in a fresh
process, sampled every 2 ms, so no implementation inherits another's freed heap) and the ratio
peer / ours (> 1: ours is faster). ``--order sorted`` feeds the points in spatial order (as
scanners roughly deliver them); ``shuffled`` is the worst case for every implementation.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import os
import time

import numpy as np

from crossdomain.refine import compute_features, knn_graph, region_growing, spatial_order

K = 20


def scene(n: int, seed: int = 0) -> np.ndarray:
    """A bridge-like survey of n points: half ground, a wall, columns and vegetation clumps."""
    rng = np.random.default_rng(seed)
    s = np.sqrt(n / 1e6)
    n_ground, n_wall, n_col = n // 2, n // 4, n // 8
    n_veg = n - n_ground - n_wall - n_col
    ground = np.c_[rng.uniform(0, 100 * s, n_ground), rng.uniform(0, 50 * s, n_ground), rng.normal(0, 0.005, n_ground)]
    wall = np.c_[rng.uniform(0, 100 * s, n_wall), rng.normal(20 * s, 0.005, n_wall), rng.uniform(0, 25 * s, n_wall)]
    theta = rng.uniform(0, 2 * np.pi, n_col)
    which = rng.integers(0, 4, n_col)
    cx, cy = 20 * s + 20 * s * which, 35 * s
    col = np.c_[cx + 1.5 * np.cos(theta), cy + 1.5 * np.sin(theta), rng.uniform(0, 15 * s, n_col)]
    centres = rng.uniform([0, 0, 1], [100 * s, 50 * s, 4], size=(max(1, n_veg // 20_000), 3))
    veg = centres[rng.integers(0, len(centres), n_veg)] + rng.normal(0, [1.5, 1.5, 1.0], (n_veg, 3))
    xyz = np.concatenate([ground, wall, col, veg]) + np.array([455_000.0, 5_400_000.0, 500.0])
    return xyz[rng.permutation(n)]


def _sample(pid: int, conn) -> None:
    page = os.sysconf("SC_PAGE_SIZE")
    path = f"/proc/{pid}/statm"

    def rss() -> int:
        with open(path) as f:
            return int(f.read().split()[1]) * page

    while True:
        conn.recv()  # start
        start = peak = rss()
        while not conn.poll(0.002):
            peak = max(peak, rss())
        conn.recv()  # stop
        conn.send(max(peak, rss()) - start)


class PeakRSS:
    """Peak resident set size above the value at entry, in MB, sampled every 2 ms by a separate
    process (a thread would not run while a compiled kernel holds the GIL)."""

    _conn = None

    def __enter__(self):
        if PeakRSS._conn is None:
            import multiprocessing as mp
            ours, theirs = mp.get_context("fork").Pipe()
            mp.get_context("fork").Process(target=_sample, args=(os.getpid(), theirs), daemon=True).start()
            PeakRSS._conn = ours
        PeakRSS._conn.send("start")
        time.sleep(0.01)
        return self

    def __exit__(self, *exc):
        PeakRSS._conn.send("stop")
        self.mb = PeakRSS._conn.recv() / 2 ** 20


def _fixed_mmap_threshold() -> None:
    """Make glibc hand every block >= 128 kB straight back to the system when freed, so that
    the RSS peak of one stage is not hidden by memory an earlier stage freed into the heap."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 128 * 1024)  # M_MMAP_THRESHOLD (also stops its dynamic growth)
        libc.mallopt(-1, 128 * 1024)  # M_TRIM_THRESHOLD
    except OSError:
        pass


def measure(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls (no memory sampler running: it would take CPU)."""
    best = np.inf
    for _ in range(repeats):
        gc.collect()
        t = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t)
        del result
    return best


def peak_of_one_call(fn) -> float:
    """Peak RSS increase in MB of one call of ``fn``."""
    gc.collect()
    with PeakRSS() as mem:
        result = fn()
    del result
    return mem.mb


# --- peers ------------------------------------------------------------------------------------

def ckdtree_knn(xyz):
    from scipy.spatial import cKDTree
    return cKDTree(xyz).query(xyz, k=K, workers=-1)


def pgeof_knn(xyz):
    import pgeof
    local = (xyz - xyz.mean(axis=0)).astype(np.float32)
    return pgeof.knn_search(local, local, K)


def pgeof_features(xyz):
    import pgeof
    local = (xyz - xyz.mean(axis=0)).astype(np.float32)
    nn, _ = pgeof.knn_search(local, local, K)
    ptr = np.arange(0, nn.size + 1, K, dtype=np.uint32)
    return pgeof.compute_features(local, nn.ravel(), ptr)


def open3d_knn(xyz):
    import open3d as o3d
    local = o3d.core.Tensor((xyz - xyz.mean(axis=0)).astype(np.float32))
    nns = o3d.core.nns.NearestNeighborSearch(local)
    nns.knn_index()
    return nns.knn_search(local, K)


def numpy_features_from_covariances(cov: np.ndarray) -> dict:
    w, v = np.linalg.eigh(cov)
    l3, l2, l1 = w[:, 0], w[:, 1], w[:, 2]
    normal = v[:, :, 0]
    return {"planarity": (l2 - l3) / l1, "linearity": (l1 - l2) / l1, "surface_variation": l3 / (l1 + l2 + l3),
            "verticality": np.degrees(np.arccos(np.abs(normal[:, 2])))}


def open3d_features(xyz):
    import open3d as o3d
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz - xyz.mean(axis=0)))
    pc.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(K))
    return numpy_features_from_covariances(np.asarray(pc.covariances))


def numpy_features(xyz):
    from scipy.spatial import cKDTree
    local = xyz - xyz.mean(axis=0)
    _, idx = cKDTree(local).query(local, k=K, workers=-1)
    cov = np.empty((len(xyz), 3, 3))
    for start in range(0, len(xyz), 200_000):  # chunks keep the (n, k, 3) gather bounded
        nb = local[idx[start:start + 200_000]]
        nb -= nb.mean(axis=1, keepdims=True)
        cov[start:start + 200_000] = np.einsum("nki,nkj->nij", nb, nb) / K
    return numpy_features_from_covariances(cov)


def jakteristics_features(xyz, radius):
    import jakteristics
    local = np.ascontiguousarray(xyz - xyz.mean(axis=0))
    return jakteristics.compute_features(local, search_radius=radius, max_k_neighbors=4 * K,
                                         feature_names=["planarity", "linearity", "surface_variation", "verticality",
                                                        "nx", "ny", "nz"])


def csgraph_regions(xyz, features, tc=0.01, tv=5.0):
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    _, idx = cKDTree(xyz).query(xyz, k=K, workers=-1)
    rows = np.repeat(np.arange(len(xyz)), K)
    cols = idx.ravel()
    c, v = features["surface_variation"], features["verticality"]
    ok = (np.abs(c[rows] - c[cols]) < tc) & (np.abs(v[rows] - v[cols]) < tv) & (rows != cols)
    m = csr_matrix((np.ones(int(ok.sum()), np.int8), (rows[ok], cols[ok])), shape=(len(xyz), len(xyz)))
    return connected_components(m, directed=True, connection="weak")


# --- main -------------------------------------------------------------------------------------

def available(name: str) -> bool:
    try:
        __import__(name)
        return True
    except ImportError:
        return False


class Data:
    """The scene and what the implementations need of it, built on first use."""

    def __init__(self, n: int, order: str, seed: int = 0):
        self.xyz = scene(n, seed)
        if order == "sorted":
            self.xyz = np.ascontiguousarray(self.xyz[spatial_order(self.xyz)])
        self._graph = self._features = None

    @property
    def graph(self):
        if self._graph is None:
            self._graph = knn_graph(self.xyz, k=K)
        return self._graph

    @property
    def features(self):
        if self._features is None:
            self._features = compute_features(self.xyz, graph=self.graph)
        return self._features

    @property
    def radius(self) -> float:
        return float(np.median(self.graph.as_dense()[1][:, -1]))


def _ours_public_steps(xyz):
    g = knn_graph(xyz, k=K)
    return region_growing(xyz, graph=g, features=compute_features(xyz, graph=g))


def _ours_knn_caller_order(xyz):
    g = knn_graph(xyz, k=K)
    return g.indices, g.distances  # the permutation to the caller's rows, as cKDTree returns them


def _pgeof_on_graph(d: Data):
    import pgeof
    local = (d.xyz - d.xyz.mean(axis=0)).astype(np.float32)
    nn, ptr = d.graph.indices.astype(np.uint32), d.graph.indptr.astype(np.uint32)
    return lambda: pgeof.compute_features(local, nn, ptr)


#: stage -> [(label, required module or None, slow peer?, d -> zero-argument callable)]; ours first.
STAGES = {
    "1. kNN graph": [
        ("ours knn_graph + .indices (caller's order)", None, False, lambda d: lambda: _ours_knn_caller_order(d.xyz)),
        ("ours knn_graph (spatial order, what kernels read)", None, False, lambda d: lambda: knn_graph(d.xyz, k=K)),
        ("scipy cKDTree build + query (workers=-1)", None, True, lambda d: lambda: ckdtree_knn(d.xyz)),
        ("pgeof knn_search (nanoflann, float32)", "pgeof", False, lambda d: lambda: pgeof_knn(d.xyz)),
        ("open3d core.nns knn_search (float32)", "open3d", True, lambda d: lambda: open3d_knn(d.xyz)),
    ],
    "2. features including the kNN": [
        ("ours knn_graph + compute_features", None, False, lambda d: lambda: compute_features(d.xyz, k=K)),
        ("pgeof knn_search + compute_features", "pgeof", False, lambda d: lambda: pgeof_features(d.xyz)),
        ("jakteristics (radius = median 20-NN distance)", "jakteristics", False,
         lambda d: (lambda r: lambda: jakteristics_features(d.xyz, r))(d.radius)),
        ("open3d estimate_covariances + numpy eigh", "open3d", True, lambda d: lambda: open3d_features(d.xyz)),
        ("numpy: cKDTree + gather + batched eigh", None, True, lambda d: lambda: numpy_features(d.xyz)),
    ],
    "3. features on a given graph": [
        ("ours compute_features(graph=...)", None, False,
         lambda d: (lambda g: lambda: compute_features(d.xyz, graph=g))(d.graph)),
        ("pgeof compute_features (same CSR)", "pgeof", False, _pgeof_on_graph),
    ],
    "4. region growing": [
        ("ours region_growing(xyz, k=20): all inside", None, False, lambda d: lambda: region_growing(d.xyz, k=K)),
        ("ours knn_graph + compute_features + growing", None, False, lambda d: lambda: _ours_public_steps(d.xyz)),
        ("ours region_growing alone (graph, features)", None, False,
         lambda d: (lambda g, f: lambda: region_growing(d.xyz, graph=g, features=f))(d.graph, d.features)),
        ("cKDTree + edge filter + csgraph components", None, True,
         lambda d: (lambda f: lambda: csgraph_regions(d.xyz, f))(d.features)),
    ],
}


def _memory_worker(stage: str, index: int, n: int, order: str) -> None:
    """Run one implementation once in this fresh process and print its peak RSS increase (MB)."""
    _fixed_mmap_threshold()
    _warm_up()
    fn = STAGES[stage][index][3](Data(n, order))
    fn()  # first call: loads libraries, fills caches
    gc.collect()
    with PeakRSS() as mem:
        result = fn()
    del result
    print(f"{mem.mb:.1f}")


def memory_in_subprocess(stage: str, index: int, n: int, order: str) -> float:
    import subprocess
    import sys
    out = subprocess.run([sys.executable, __file__, "--memory-of", stage, str(index), "--points", str(n),
                          "--order", order], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def _warm_up() -> None:
    warm = scene(20_000, seed=1)  # compile (or load) the kernels outside the timings
    g = knn_graph(warm, k=K)
    region_growing(warm, graph=g, features=compute_features(warm, graph=g))


def report(stage: str, rows: list[tuple[str, float, float]], n: int) -> None:
    ours = rows[0][1]
    print(f"\n{stage} ({n:,} points)")
    print(f"  {'implementation':46s} {'seconds':>8s} {'Mpts/s':>7s} {'peak MB':>8s} {'peer/ours':>9s}")
    for name, sec, mb in rows:
        ratio = "" if name.startswith("ours") else f"{sec / ours:9.2f}"
        print(f"  {name:46s} {sec:8.2f} {n / sec / 1e6:7.2f} {mb:8.0f} {ratio}")


def _alternate(fns: list, repeats: int) -> list[float]:
    """Best wall time of each zero-argument callable, the callables run in turn ``repeats`` times
    (so a change of the machine's load hits all of them alike)."""
    best = [np.inf] * len(fns)
    for _ in range(repeats):
        for u, fn in enumerate(fns):
            gc.collect()
            t = time.perf_counter()
            result = fn()
            best[u] = min(best[u], time.perf_counter() - t)
            del result
    return best


def issue_table(n: int, big: int, repeats: int) -> None:
    """The table of issue 32 (module docstring, ``--table``)."""
    import pgeof  # noqa: F401  (the peer of this table)

    print(f"k = {K}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start; seconds: best of "
          f"{repeats}, ours and pgeof alternately in this process\n")
    print(f"| {n / 1e6:g}M points | ours | pgeof | pgeof / ours |")
    print("|---|---|---|---|")
    x0 = scene(n)
    for order in ("shuffled", "scan order"):
        xyz = x0 if order == "shuffled" else np.ascontiguousarray(x0[spatial_order(x0)])
        ours_knn, peer_knn, ours_f, peer_f = _alternate(
            [lambda: _ours_knn_caller_order(xyz), lambda: pgeof_knn(xyz), lambda: compute_features(xyz, k=K),
             lambda: pgeof_features(xyz)], repeats)
        print(f"| kNN, {order} input | {ours_knn:.2f} s | {peer_knn:.2f} s | {peer_knn / ours_knn:.2f}x |")
        print(f"| kNN + features, {order} | {ours_f:.2f} s | {peer_f:.2f} s | {peer_f / ours_f:.2f}x |", flush=True)
    del x0, xyz
    if not big:
        return
    gc.collect()
    xyz = scene(big, seed=2)
    xyz = np.ascontiguousarray(xyz[spatial_order(xyz)])
    ours, peer = _alternate([lambda: region_growing(xyz, k=K), lambda: pgeof_features(xyz)], repeats)
    ours_mb, peer_mb = peak_of_one_call(lambda: region_growing(xyz, k=K)), peak_of_one_call(lambda: pgeof_features(xyz))
    print(f"\n{big / 1e6:g}M points in scan order (input {xyz.nbytes / 2 ** 20:,.0f} MB): region growing end to end "
          f"{ours:.2f} s ({big / ours / 1e6:.2f} M points/s), pgeof kNN + features {peer:.2f} s: ours / pgeof "
          f"{ours / peer:.2f}x; peak memory above the input: ours +{ours_mb:,.0f} MB, pgeof +{peer_mb:,.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--big", type=int, default=10_000_000, help="points of the ours-only run (0: skip)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--order", choices=("shuffled", "sorted"), default="shuffled")
    ap.add_argument("--skip-slow-peers", action="store_true", help="skip the cKDTree-based and Open3D peers")
    ap.add_argument("--table", action="store_true", help="print the table of issue 32 (module docstring)")
    ap.add_argument("--memory-of", nargs=2, metavar=("STAGE", "INDEX"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_of:
        _memory_worker(args.memory_of[0], int(args.memory_of[1]), args.points, args.order)
        return
    n, rep = args.points, args.repeats
    _fixed_mmap_threshold()
    _warm_up()
    if args.table:
        issue_table(n, args.big, rep)
        return
    data = Data(n, args.order)
    print(f"scene: {n:,} points, order {args.order}, k = {K}, {os.cpu_count()} CPUs; "
          "seconds: best of the repeats in this process; peak MB: one run in a fresh process")
    for stage, impls in STAGES.items():
        rows = []
        for index, (label, module, slow, make) in enumerate(impls):
            if (module and not available(module)) or (slow and args.skip_slow_peers):
                continue
            seconds = measure(make(data), rep)
            rows.append((label, seconds, memory_in_subprocess(stage, index, n, args.order)))
        report(stage, rows, n)
    ids = region_growing(data.xyz, graph=data.graph, features=data.features)
    print(f"  regions: {ids.max() + 1}, points in none: {(ids < 0).mean():.1%}")

    if args.big:
        del data
        gc.collect()
        big = Data(args.big, args.order, seed=2).xyz
        print(f"\n5. ours at {args.big:,} points (best of {rep} in this process; peak: one more run)")
        for label, fn in [("region_growing(xyz, k=20), all inside", lambda: region_growing(big, k=K)),
                          ("knn_graph", lambda: knn_graph(big, k=K)),
                          ("compute_features(xyz, k=20)", lambda: compute_features(big, k=K))]:
            seconds = measure(fn, rep)
            peak = peak_of_one_call(fn)
            print(f"  {label:46s} {seconds:8.2f} s {args.big / seconds / 1e6:7.2f} Mpts/s  peak +{peak:,.0f} MB")


if __name__ == "__main__":
    main()

"""Survey scale: out-of-core tiled label transfer on a LocalCluster of 1 and 2 workers.

Data: the synthetic survey of ``crossdomain.synthetic.survey`` (a LAZ written in chunks:
ground + piers over 1000 m x 400 m) and a strip of ``--views`` photos of ``--megapixels`` whose
masks are made per view inside the segmenter (nothing on disk). Per run (a fresh process, like
``crossdomain transfer --tile-size``): stream the LAZ into tiles, vote per view over the
frustum-culled tiles on a ``dask.distributed`` LocalCluster of W one-thread worker processes
(NUMBA_NUM_THREADS=1, so a worker is a core; started and warmed up on a tiny survey first, so
that "views" is the steady state), write the labelled LAZ chunk by chunk. Reported:
wall and CPU seconds per phase (the tiles of the first run are reused by the later ones, as a
rerun of the command with the same ``--checkpoint`` folder does), seconds per view, peak RSS of the whole process tree (driver +
nanny + worker processes, sampled every 0.2 s) and the views phase's scaling efficiency.

Peer: the in-memory run (``read_cloud`` + ``transfer_labels``, one process, NUMBA_NUM_THREADS=1)
on the same files with ``--baseline`` (default: when ``--points`` <= 5M): its time, its peak and
a check that every label, confidence, vote and view count equals the tiled run's.

Targets (issue 17): peak memory under 8 GB whatever the cloud size; 2 workers at least 1.7x one.

    python benchmarks/scale.py --points 50000000 --views 100 --megapixels 24
    python benchmarks/scale.py --points 2000000 --views 10 --megapixels 4      # while developing
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import load  # noqa: E402


def child(args) -> None:
    """One run in this process; prints a JSON line of phase timings."""
    from crossdomain.io.las_stream import stream_las_fields
    from crossdomain.parallel.tiled import result_chunks, transfer_tiled
    from crossdomain.parallel.tiles import tile_las
    from crossdomain.synthetic.survey import ProceduralSegmentations, survey_views
    from crossdomain.transfer.labels import transfer_labels

    views = survey_views(args.views, megapixels=args.megapixels)
    seg = ProceduralSegmentations(views)
    work = Path(args.work)
    out: dict = {}
    t0, c0 = time.perf_counter(), time.process_time()
    if args.mode == "memory":
        from crossdomain.io import read_cloud, write_cloud

        cloud = read_cloud(args.cloud)
        res = transfer_labels(cloud, views, seg, progress=False)
        out["views_s"] = time.perf_counter() - t0
        write_cloud(res.cloud, work / "memory.laz", class_map=seg.class_map, las_template=args.cloud)
        np.savez(work / "memory_result.npz", **{k: res.cloud.fields[k] for k in ("labels", "confidence", "votes",
                                                                                  "views")})
    else:
        tiles = tile_las(args.cloud, args.tiles, tile_size_m=args.tile_size)   # reused by later runs
        t1 = time.perf_counter()
        out["tiling_s"], out["tiles"] = t1 - t0, len(tiles.tiles)
        from distributed import LocalCluster   # started here, so that "views" does not hold its start-up

        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            # warm-up: every worker imports and loads the compiled kernels once (a tiny survey)
            from crossdomain.parallel.tiles import tile_points
            from crossdomain.synthetic.survey import survey_chunk

            warm_views = survey_views(4 * args.workers, megapixels=0.05)
            warm = tile_points(survey_chunk(0, 20_000, extent_m=(1000.0, 400.0), seed=1), work / "warm" / "tiles",
                               tile_size_m=args.tile_size)
            transfer_tiled(warm, warm_views, ProceduralSegmentations(warm_views), None, work=work / "warm",
                           scheduler=cluster.scheduler_address, batch_size=len(warm_views), progress=False)
            t1b = time.perf_counter()
            out["cluster_start_s"] = t1b - t1
            reports = transfer_tiled(tiles, views, seg, None, work=work / "run", scheduler=cluster.scheduler_address,
                                     batch_size=args.batch_size, progress=False)
            t2 = time.perf_counter()
        out["views_s"] = t2 - t1b
        out["seen"] = int(sum(r.seen for r in reports))
        fields = {"labels": "i4", "confidence": "f4", "votes": "f4", "views": "i4"}
        parts = []

        def chunks():
            for r in result_chunks(tiles, work / "run"):
                if args.keep_result:
                    parts.append(r.copy())
                yield {k: r[k] for k in fields}
        stream_las_fields(args.cloud, work / "tiled.laz", chunks(), fields=fields, class_map=seg.class_map,
                          chunk_points=tiles.chunk_points)
        out["output_s"] = time.perf_counter() - t2
        if args.keep_result:
            res = np.concatenate(parts)
            np.savez(work / "tiled_result.npz", **{k: res[k] for k in fields})
    out["total_s"] = time.perf_counter() - t0
    out["driver_cpu_s"] = time.process_time() - c0
    print("RESULT " + json.dumps(out), flush=True)


def tree_rss(pid: int) -> int:
    import psutil

    try:
        p = psutil.Process(pid)
        procs = [p] + p.children(recursive=True)
    except psutil.NoSuchProcess:
        return 0
    total = 0
    for q in procs:
        try:
            total += q.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total


def run_child(argv: list[str]) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen([sys.executable, __file__, "--child", *argv], stdout=subprocess.PIPE, text=True, env=env)
    peak = [0]

    def sample():
        while proc.poll() is None:
            peak[0] = max(peak[0], tree_rss(proc.pid))
            time.sleep(0.2)
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    t0 = time.perf_counter()
    stdout, _ = proc.communicate()
    wall = time.perf_counter() - t0
    sampler.join()
    if proc.returncode != 0:
        raise SystemExit(f"run failed ({proc.returncode}): {' '.join(argv)}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    line = next(s for s in stdout.splitlines() if s.startswith("RESULT "))
    res = json.loads(line[7:])
    res.update(wall_s=wall, peak_rss_gb=peak[0] / 2**30,
               cpu_s=(after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=float, default=50e6)
    ap.add_argument("--views", type=int, default=100)
    ap.add_argument("--megapixels", type=float, default=24.0)
    ap.add_argument("--tile-size", type=float, default=50.0, help="metres")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--workers", default="1,2", help="worker counts to run, e.g. 1,2")
    ap.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=None,
                    help="also run the in-memory path (default: when --points <= 5M)")
    ap.add_argument("--work", default=None, help="folder for the LAZ and tiles (default: a temporary one)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="tiled", help=argparse.SUPPRESS)
    ap.add_argument("--cloud", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--tiles", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--keep-result", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.points = int(args.points)
    if args.child:
        args.workers = int(args.workers)
        child(args)
        return
    from crossdomain.synthetic.survey import write_survey

    baseline = args.points <= 5_000_000 if args.baseline is None else args.baseline
    with tempfile.TemporaryDirectory(dir=args.work) as tmp:
        work = Path(tmp)
        cloud = work / "survey.laz"
        t = time.perf_counter()
        write_survey(cloud, points=args.points)
        print(f"survey: {args.points:,} points ({cloud.stat().st_size / 2**20:.0f} MiB LAZ, written in "
              f"{time.perf_counter() - t:.1f} s), {args.views} views of {args.megapixels:g} MP; tiles of "
              f"{args.tile_size:g} m; {load()}")
        common = ["--cloud", str(cloud), "--points", str(args.points), "--views", str(args.views),
                  "--megapixels", str(args.megapixels), "--tile-size", str(args.tile_size),
                  "--batch-size", str(args.batch_size), "--tiles", str(work / "tiles")]
        runs = {}
        for w in [int(x) for x in args.workers.split(",")]:
            (work / f"w{w}").mkdir()
            runs[w] = r = run_child(common + ["--workers", str(w), "--work", str(work / f"w{w}")]
                                    + (["--keep-result"] if baseline else []))
            print(f"tiled, {w} worker{'s' if w > 1 else ''}: total {r['wall_s']:.1f} s wall ({r['cpu_s']:.1f} s CPU of "
                  f"the process tree); tiling {r['tiling_s']:.1f} s, cluster start + warm-up {r['cluster_start_s']:.1f} s, "
                  f"views {r['views_s']:.1f} s "
                  f"({r['views_s'] / args.views:.2f} s per view), output {r['output_s']:.1f} s; {r['tiles']} tiles; "
                  f"peak RSS {r['peak_rss_gb']:.2f} GB")
        checks = {"peak memory < 8 GB (every run)": all(r["peak_rss_gb"] < 8 for r in runs.values())}
        if 1 in runs and 2 in runs:
            speed = runs[1]["views_s"] / runs[2]["views_s"]
            total = runs[1]["wall_s"] / runs[2]["wall_s"]
            print(f"scaling, 2 workers vs 1: views phase {speed:.2f}x (efficiency {speed / 2:.0%}), "
                  f"whole run {total:.2f}x (efficiency {total / 2:.0%})")
            checks["2 workers >= 1.7x one (views phase)"] = speed >= 1.7
        if baseline:
            (work / "m").mkdir()
            m = run_child(common + ["--workers", "1", "--work", str(work / "m"), "--mode", "memory"])
            w0 = min(runs)
            print(f"in-memory (read_cloud + transfer_labels, one process): total {m['wall_s']:.1f} s wall, views "
                  f"{m['views_s']:.1f} s; peak RSS {m['peak_rss_gb']:.2f} GB; tiled/in-memory ({w0} worker): time "
                  f"{runs[w0]['wall_s'] / m['wall_s']:.2f}x, peak {runs[w0]['peak_rss_gb'] / m['peak_rss_gb']:.2f}x")
            a, b = np.load(work / "m" / "memory_result.npz"), np.load(work / f"w{w0}" / "tiled_result.npz")
            checks["tiled labels, confidence, votes, views == in-memory"] = all(
                np.array_equal(a[k], b[k]) for k in ("labels", "confidence", "votes", "views"))
        for name, ok in checks.items():
            print(f"check {name}: {ok}")
        print(f"after: {load()}")


if __name__ == "__main__":
    main()

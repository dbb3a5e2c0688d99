"""Survey scale: out-of-core tiled label transfer on a LocalCluster of 1 and 2 workers.

Data: the synthetic survey of ``crossdomain.synthetic.survey`` (a LAZ written in chunks:
ground + piers over 1000 m x 400 m) and a strip of ``--views`` photos of ``--megapixels`` whose
masks are made per view inside the segmenter (nothing on disk). Per run (a fresh process, like
``crossdomain transfer --tile-size``): stream the LAZ into tiles, vote per view over the
frustum-culled tiles on a ``dask.distributed`` LocalCluster of W one-thread worker processes
(started and warmed up on a tiny survey first, so that "views" is the steady state), write the
labelled LAZ chunk by chunk. Each worker runs its kernels on its share of the cores it may use
(``crossdomain.parallel.workers``: cores // workers, as the CLI does).

Runs (each in a fresh process tree; CPU affinity set with ``sched_setaffinity``):

- ``1 worker, 1 core``: the scaling baseline (the process tree on CPU 0 only).
- ``2 workers, 2 cores``: the claim "a second worker on a second core".
- ``1 worker, 2 cores``: one worker with its fair share of both cores (2 kernel threads).
- ceiling: the same view tasks without Dask, one process alone on CPU 0, then two processes at
  once on CPU 0 and CPU 1: what two cores of this machine give for this work at best (the
  coverage rule streams ~65 bytes a pixel several times: memory bandwidth is shared).

Reported: wall and CPU seconds per phase (the tiles of the first run are reused by the later
ones, as a rerun of the command with the same ``--checkpoint`` folder does), seconds per view,
the workers' busy time in the views phase (Dask's task stream: view, merge and resolve tasks),
peak RSS of the whole process tree (driver + nanny + workers, sampled every 0.2 s) and the
scaling efficiency.

Peer: the in-memory run (``read_cloud`` + ``transfer_labels``, one process on CPU 0) on the same
files with ``--baseline`` (default: when ``--points`` <= 5M): its time, its peak and a check that
every label, confidence, vote and view count equals the tiled run's.

Targets (issue 17): peak memory under 8 GB whatever the cloud size; 2 workers at least 1.7x one.

    python benchmarks/scale.py --points 50000000 --views 100 --megapixels 24   # the issue's size
    python benchmarks/scale.py --points 5000000 --views 8 --megapixels 24
    python benchmarks/scale.py --points 2000000 --views 8 --megapixels 24 --runs 1x1,2x2   # while developing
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
    from crossdomain._threads import available_cores, set_kernel_threads
    from crossdomain.io.las_stream import stream_las_fields
    from crossdomain.parallel.tiled import result_chunks, transfer_tiled
    from crossdomain.parallel.tiles import tile_las
    from crossdomain.synthetic.survey import ProceduralSegmentations, survey_views
    from crossdomain.transfer.labels import transfer_labels

    set_kernel_threads(available_cores())   # the driver's (and the in-memory run's) kernels on the cores it has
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

        from distributed import Client

        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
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
            out["kernel_threads"] = sorted(client.run(_kernel_threads).values())
            from distributed import get_task_stream

            print(f"[{args.workers} worker(s) on {args.cores} core(s)] views:", file=sys.stderr, flush=True)
            cpu0 = sum(client.run(time.process_time).values())
            with get_task_stream(client=client) as stream:
                reports = transfer_tiled(tiles, views, seg, None, work=work / "run",
                                         scheduler=cluster.scheduler_address, batch_size=args.batch_size, progress=True)
            t2 = time.perf_counter()
            out["views_worker_cpu_s"] = sum(client.run(time.process_time).values()) - cpu0
            busy: dict = {}
            for task in stream.data:
                kind = str(task["key"][0] if isinstance(task["key"], tuple) else task["key"]).split("-")[0]
                for ss in task["startstops"]:
                    if ss["action"] == "compute":
                        busy[kind] = busy.get(kind, 0.0) + ss["stop"] - ss["start"]
            out["busy_s"] = busy
        out["views_s"] = t2 - t1b
        out["seen"] = int(sum(r.seen for r in reports))
        fields = {"labels": "i4", "confidence": "f4", "votes": "f4", "views": "i4"}
        parts = []

        def chunks():
            for r in result_chunks(tiles, work / "run"):
                if args.keep_result:
                    parts.append(r.copy())
                yield {k: r[k] for k in fields}
        print(f"[{args.workers} worker(s) on {args.cores} core(s)] writing the output", file=sys.stderr, flush=True)
        stream_las_fields(args.cloud, work / "tiled.laz", chunks(), fields=fields, class_map=seg.class_map,
                          chunk_points=tiles.chunk_points)
        out["output_s"] = time.perf_counter() - t2
        if args.keep_result:
            res = np.concatenate(parts)
            np.savez(work / "tiled_result.npz", **{k: res[k] for k in fields})
    out["total_s"] = time.perf_counter() - t0
    out["driver_cpu_s"] = time.process_time() - c0
    print("RESULT " + json.dumps(out), flush=True)


def _kernel_threads() -> int:
    from crossdomain._threads import kernel_threads

    return kernel_threads()


def ceiling_child(args) -> None:
    """The view tasks of views ``--first ...`` one after another in this process (no Dask), one
    kernel thread; prints their wall and CPU seconds."""
    import shutil

    from crossdomain._threads import set_kernel_threads
    from crossdomain.parallel.tiled import _view_task
    from crossdomain.parallel.tiles import tile_las
    from crossdomain.synthetic.survey import ProceduralSegmentations, survey_views
    from crossdomain.transfer.labels import TransferConfig

    set_kernel_threads(1)
    views = survey_views(args.views, megapixels=args.megapixels)
    seg = ProceduralSegmentations(views)
    tiles = tile_las(args.cloud, args.tiles, tile_size_m=args.tile_size)   # the benchmark's, reused
    work = Path(args.work)
    picks = [(args.first + 2 * i) % args.views for i in range(args.ceiling_views)]
    # the compiled kernels loaded once before timing
    _view_task(tiles, picks[0], views[picks[0]], seg, None, TransferConfig(), str(work / "warm"))
    shutil.rmtree(work / "warm")
    t, c = time.perf_counter(), time.process_time()
    for k in picks:
        _view_task(tiles, k, views[k], seg, None, TransferConfig(), str(work))
    print("RESULT " + json.dumps({"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c}), flush=True)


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


def start_child(argv: list[str], cpus: set[int]) -> subprocess.Popen:
    """This script with ``--child argv`` in a process (and its children) bound to ``cpus``."""
    return subprocess.Popen([sys.executable, __file__, "--child", "--cores", str(len(cpus)), *argv],
                            stdout=subprocess.PIPE, text=True, preexec_fn=lambda: os.sched_setaffinity(0, cpus))


def child_result(proc: subprocess.Popen, stdout: str, argv: list[str]) -> dict:
    if proc.returncode != 0:
        raise SystemExit(f"run failed ({proc.returncode}): {' '.join(argv)}")
    line = next(s for s in stdout.splitlines() if s.startswith("RESULT "))
    return json.loads(line[7:])


def run_child(argv: list[str], cpus: set[int]) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = start_child(argv, cpus)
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
    res = child_result(proc, stdout, argv)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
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
    ap.add_argument("--runs", default="1x1,2x2,1x2",
                    help="WORKERSxCORES runs, e.g. 1x1,2x2,1x2 (1 worker on 1 core, 2 on 2, 1 on 2)")
    ap.add_argument("--ceiling-views", type=int, default=2,
                    help="view tasks per process in the no-Dask ceiling measurement (0: skip it)")
    ap.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=None,
                    help="also run the in-memory path (default: when --points <= 5M)")
    ap.add_argument("--work", default=None, help="folder for the LAZ and tiles (default: a temporary one)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="tiled", help=argparse.SUPPRESS)
    ap.add_argument("--cloud", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--tiles", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--workers", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--cores", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--first", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--keep-result", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.points = int(args.points)
    if args.child:
        ceiling_child(args) if args.mode == "ceiling" else child(args)
        return
    from crossdomain.synthetic.survey import write_survey

    cpus = sorted(os.sched_getaffinity(0))
    runs_asked = [tuple(int(v) for v in r.split("x")) for r in args.runs.split(",")]
    if any(c > len(cpus) for _, c in runs_asked):
        raise SystemExit(f"--runs: this process may use {len(cpus)} CPU(s) ({cpus})")
    baseline = args.points <= 5_000_000 if args.baseline is None else args.baseline
    with tempfile.TemporaryDirectory(dir=args.work) as tmp:
        work = Path(tmp)
        cloud = work / "survey.laz"
        t = time.perf_counter()
        print(f"writing the survey ({args.points:,} points) ...", flush=True)
        write_survey(cloud, points=args.points)
        print(f"survey: {args.points:,} points ({cloud.stat().st_size / 2**20:.0f} MiB LAZ, written in "
              f"{time.perf_counter() - t:.1f} s), {args.views} views of {args.megapixels:g} MP; tiles of "
              f"{args.tile_size:g} m; {load()}", flush=True)
        common = ["--cloud", str(cloud), "--points", str(args.points), "--views", str(args.views),
                  "--megapixels", str(args.megapixels), "--tile-size", str(args.tile_size),
                  "--batch-size", str(args.batch_size), "--tiles", str(work / "tiles")]
        runs = {}
        for w, c in runs_asked:
            name = f"{w}x{c}"
            (work / name).mkdir()
            keep = baseline and (w, c) == runs_asked[0]
            runs[name] = r = run_child(common + ["--workers", str(w), "--work", str(work / name)]
                                       + (["--keep-result"] if keep else []), set(cpus[:c]))
            busy = r["busy_s"]
            print(f"tiled, {w} worker{'s' if w > 1 else ''} on {c} core{'s' if c > 1 else ''} (kernel threads per "
                  f"worker {r['kernel_threads']}): total {r['wall_s']:.1f} s wall ({r['cpu_s']:.1f} s CPU of the "
                  f"process tree); tiling {r['tiling_s']:.1f} s, cluster start + warm-up {r['cluster_start_s']:.1f} s, "
                  f"views {r['views_s']:.1f} s ({r['views_s'] / args.views:.2f} s per view, "
                  f"{r['views_worker_cpu_s'] / args.views:.2f} CPU s of the workers per view; workers busy "
                  f"{sum(busy.values()) / (w * r['views_s']):.0%}: "
                  + ", ".join(f"{k} {v:.1f} s" for k, v in sorted(busy.items()))
                  + f"), output {r['output_s']:.1f} s; {r['tiles']} tiles; peak RSS {r['peak_rss_gb']:.2f} GB "
                  f"({load()})", flush=True)
        checks = {"peak memory < 8 GB (every run)": all(r["peak_rss_gb"] < 8 for r in runs.values())}
        if "1x1" in runs and "2x2" in runs:
            speed = runs["1x1"]["views_s"] / runs["2x2"]["views_s"]
            total = runs["1x1"]["wall_s"] / runs["2x2"]["wall_s"]
            print(f"scaling, 2 workers on 2 cores vs 1 worker on 1 core: views phase {speed:.2f}x (efficiency "
                  f"{speed / 2:.0%}), whole run {total:.2f}x (efficiency {total / 2:.0%})")
            checks["2 workers >= 1.7x one (views phase)"] = speed >= 1.7
        if "1x2" in runs and "2x2" in runs:
            print(f"2 workers vs 1 worker with 2 kernel threads, both on 2 cores: views phase "
                  f"{runs['1x2']['views_s'] / runs['2x2']['views_s']:.2f}x")
        if args.ceiling_views > 0 and len(cpus) >= 2:
            argv = common + ["--mode", "ceiling", "--ceiling-views", str(args.ceiling_views)]
            (work / "c0").mkdir(), (work / "c1").mkdir(), (work / "c2").mkdir()
            p = start_child(argv + ["--work", str(work / "c0")], {cpus[0]})
            alone = child_result(p, p.communicate()[0], argv)
            pair = [start_child(argv + ["--work", str(work / f"c{i + 1}"), "--first", str(i)], {cpus[i]})
                    for i in range(2)]
            both = [child_result(q, q.communicate()[0], argv) for q in pair]
            ceiling = 2 * alone["wall_s"] / max(b["wall_s"] for b in both)
            print(f"ceiling (no Dask, {args.ceiling_views} view tasks a process, one kernel thread): alone "
                  f"{alone['wall_s']:.2f} s wall / {alone['cpu_s']:.2f} s CPU; two at once on two cores "
                  + " and ".join(f"{b['wall_s']:.2f} s wall / {b['cpu_s']:.2f} s CPU" for b in both)
                  + f": two cores give at most {ceiling:.2f}x one for this work ({load()})")
            if "1x1" in runs and "2x2" in runs:
                print(f"scaling against that ceiling: {speed / ceiling:.0%}")
        if baseline:
            (work / "m").mkdir()
            m = run_child(common + ["--workers", "1", "--work", str(work / "m"), "--mode", "memory"], {cpus[0]})
            w0 = "x".join(map(str, runs_asked[0]))
            print(f"in-memory (read_cloud + transfer_labels, one process on 1 core): total {m['wall_s']:.1f} s wall, "
                  f"views {m['views_s']:.1f} s; peak RSS {m['peak_rss_gb']:.2f} GB; tiled ({w0}) / in-memory: time "
                  f"{runs[w0]['wall_s'] / m['wall_s']:.2f}x, peak {runs[w0]['peak_rss_gb'] / m['peak_rss_gb']:.2f}x")
            a, b = np.load(work / "m" / "memory_result.npz"), np.load(work / w0 / "tiled_result.npz")
            checks["tiled labels, confidence, votes, views == in-memory"] = all(
                np.array_equal(a[k], b[k]) for k in ("labels", "confidence", "votes", "views"))
        for name, ok in checks.items():
            print(f"check {name}: {ok}")
        print(f"after: {load()}")


if __name__ == "__main__":
    main()

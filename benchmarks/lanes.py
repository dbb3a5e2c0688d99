"""Benchmark: the lane pipeline on 430k and 10M road points, each step next to its peers.

Data: the synthetic road of :mod:`crossdomain.synthetic.road` (8 markings, clutter, density
falling with range, points in random order) at the paper's 430,000 points and at 10M (many
voxels: 912k of about 11 points at 0.1 m); and, for the voxel grid alone, at 10M points:

- clustered (the issue's sense: few occupied voxels, many points in each, where Open3D's
  ``voxel_down_sample`` is fast): 10M points uniform in a 3 m cube, 27,000 voxels of about 370
  points;
- worst case: 10M points uniform in a 36.2 m cube, 9.0M voxels of about 1 point.

Per data set, in a fresh process:

- voxels 0.1 m: ours ``voxel_max_intensity`` (centroid + max intensity per voxel) against the
  NumPy formulation (pack + ``np.unique`` + ``np.maximum.at`` + ``np.bincount``,
  ``crossdomain.testing.voxels``), which it must equal bit for bit, and Open3D's
  ``voxel_down_sample`` (centroid + mean colour: the issue's comparison; its grid starts half a
  voxel below the cloud's minimum, so its voxel count differs a little);
- radius outlier removal (0.3 m, 3 neighbours) on the voxels: ours (grid radius counts of
  ``crossdomain.refine``) against ``remove_radius_outlier``; the kept sets must be equal;
- RANSAC plane, 0.1 m band, at most 1000 hypotheses, probability 0.999 (the adaptive stop):
  ours ``ransac_plane`` against ``segment_plane`` with the same settings on the same (first 1M
  or all) points; the normals must agree within 0.5 degrees and ours (LO-RANSAC) hold at least
  as many inliers (its plane may sit a few cm higher: the road and sidewalk edge points both in
  the band);
- DBSCAN of the candidates' lateral offsets: ours (exact 1-D, sorted) against scikit-learn's;
- the whole ``detect_lanes`` (no peer does it): wall and CPU time, stage times, lanes found.

Each timing is the best of ``--repeats`` after a warm-up (numba compiles on first call; the
peers' slow runs once): wall time and, separately, the CPU time of the process (all threads;
on a shared machine wall time includes waiting for a core, CPU time does not). Peak memory is
the rise of the process's peak RSS during the step (``/proc/self/clear_refs`` resets it), so
it counts the step's temporaries and outputs. The load of the machine is printed before and
after, since other jobs slow every number down.

    python benchmarks/lanes.py [--repeats 3] [--sizes 430000 10000000]

Targets (issue 14, 2 cores): voxel max-intensity <= 0.3 s on 10M clustered points and
<= 1.5 s on the worst case; RANSAC <= 0.3 s per 1M points; the whole pipeline on 430k under 1 s.
Issue 27: the road surface and contrast steps cost at most 1.3x of the pipeline before them on
430k points: ``--baseline-src DIR`` (a checkout of that code) runs it in its own process right
after ours, on the same points, and checks the ratio of wall times.
The 10M road is printed next to Open3D too (it has no target of its own).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np
from _machine import load  # benchmarks/_machine.py (this folder is on sys.path when run as a script)


def _rss_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def measure(fn, repeats: int):
    """(best wall s, best CPU s, peak RSS rise MB of the first timed run, result)."""
    fn()
    best_wall, best_cpu, peak, out = np.inf, np.inf, 0.0, None
    for k in range(repeats):
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")  # reset the peak RSS to the current RSS
        except OSError:
            pass
        before = _rss_kb("VmRSS")
        t0, c0 = time.perf_counter(), time.process_time()
        r = fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if k == 0:
            peak = (_rss_kb("VmHWM") - before) / 1024
        if wall < best_wall:
            best_wall, out = wall, r
        best_cpu = min(best_cpu, cpu)
        del r
    return best_wall, best_cpu, peak, out


def road(n: int):
    from crossdomain.synthetic.road import RoadConfig, make_road

    # 8 markings 3.5 m apart on a road + sidewalks ~30 m wide; density tuned so that ~n points come out
    length = 60.0 if n <= 1_000_000 else 200.0
    density = n / (length * 30.0) * (1.15 if length < 100 else 2.05)  # range fall-off thins the far ends
    return make_road(RoadConfig(n_markings=8, length_m=length, density_per_m2=density, seed=1)).cloud


#: Side of the cube of uniform points, metres: 3 m holds 27,000 voxels of 0.1 m, 36.2 m 9.0M.
CUBES = {"clustered": 3.0, "worst": 36.2}
TITLES = {"road": "road", "clustered": "clustered (uniform in a 3 m cube: few voxels, many points each)",
          "worst": "worst case (uniform in a 36.2 m cube: about one point per voxel)"}


def baseline_child(npz: str, repeats: int) -> dict:
    """``detect_lanes`` of the code on ``sys.path`` (the baseline checkout) on the saved cloud."""
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.pipelines.lanes import LaneConfig, detect_lanes

    data = np.load(npz)
    cloud = PointCloud(data["xyz"], {"intensity": data["intensity"]})
    wall, cpu, peak, result = measure(lambda: detect_lanes(cloud, config=LaneConfig()), repeats)
    return {"ours": (wall, cpu, peak), "lanes": len(result.lanes), "timings": result.timings,
            "summary": result.summary()}


def child(n: int, repeats: int, case: str, baseline_npz: str | None = None) -> dict:
    import open3d as o3d

    from crossdomain.pipelines.lanes import LaneConfig, detect_lanes, stages
    from crossdomain.pipelines.lanes.stages import _ransac_plane, radius_outlier_inliers, voxel_max_intensity
    from crossdomain.testing.voxels import voxel_max_reference

    out: dict = {"n": n, "case": case}
    if case in CUBES:
        rng = np.random.default_rng(0)
        xyz = rng.uniform(0, CUBES[case], (n, 3))
        inten = rng.random(n).astype(np.float32)
    else:
        cloud = road(n)
        xyz, inten = cloud.xyz, cloud.fields["intensity"]
        out["n"] = len(cloud)
    steps: dict = {}
    out["steps"] = steps

    # --- voxels
    paths = []  # which way the grid went: the per-thread tables (few voxels) or the buckets
    few = stages._few_voxels
    stages._few_voxels = lambda *a: paths.append(few(*a)) or paths[-1]
    wall, cpu, peak, grid = measure(lambda: voxel_max_intensity(xyz, inten, voxel_size_m=0.1), repeats)
    stages._few_voxels = few
    path = "per-thread tables" if paths and paths[-1] is not None else "buckets"
    ours = (wall, cpu, peak)
    wall, cpu, peak, ref = measure(lambda: voxel_max_reference(xyz, inten, 0.1), 1)
    same = all(np.array_equal(a, b) for a, b in
               zip((grid.centroids, grid.max_intensity, grid.counts, grid.voxel_of_point), ref))
    del ref
    numpy_ = (wall, cpu, peak)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pc.colors = o3d.utility.Vector3dVector(np.repeat(inten[:, None].astype(np.float64), 3, axis=1))
    wall, cpu, peak, down = measure(lambda: pc.voxel_down_sample(0.1), 1 if case == "worst" else repeats)
    steps["voxels 0.1 m"] = {
        "ours": ours, "peers": {"NumPy": numpy_, "Open3D": (wall, cpu, peak)},
        "note": f"{len(grid):,} voxels (Open3D {len(down.points):,}), {len(xyz) / len(grid):,.1f} points per voxel; "
                f"ours by the {path}",
        "checks": {"equals the NumPy reference bit for bit": same}}
    del pc, down
    if case in CUBES:
        return out

    # --- radius outlier removal on the voxels
    vox = grid.centroids
    wall, cpu, peak, kept = measure(lambda: radius_outlier_inliers(vox, radius_m=0.3, min_neighbors=3), repeats)
    ours = (wall, cpu, peak)
    vpc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vox))
    wall, cpu, peak, (_, o3d_kept) = measure(lambda: vpc.remove_radius_outlier(nb_points=3, radius=0.3), 1)
    want = np.zeros(len(vox), bool)
    want[np.asarray(o3d_kept)] = True
    steps["radius outliers"] = {
        "ours": ours, "peers": {"Open3D": (wall, cpu, peak)},
        "note": f"{len(vox):,} voxels, {int(kept.sum()):,} kept",
        "checks": {"same kept set as Open3D": bool((kept == want).all())}}
    del vpc

    # --- RANSAC plane
    m = min(len(xyz), 1_000_000)
    sub = xyz[:m] - xyz[:m].mean(axis=0)
    wall, cpu, peak, (plane, inl, taken) = measure(
        lambda: _ransac_plane(sub, distance_m=0.1, iterations=1000, max_tilt_deg=15.0, probability=0.999,
                              rng=np.random.default_rng(0)), repeats)
    ours = (wall, cpu, peak)
    spc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sub))
    wall, cpu, peak, (model, o3d_inl) = measure(
        lambda: spc.segment_plane(distance_threshold=0.1, ransac_n=3, num_iterations=1000, probability=0.999), 1)
    model = np.asarray(model) / np.linalg.norm(model[:3])
    model = model if model[2] >= 0 else -model
    angle = float(np.degrees(np.arccos(min(1.0, float(model[:3] @ plane[:3])))))
    steps["RANSAC plane"] = {
        "ours": ours, "peers": {"Open3D": (wall, cpu, peak)}, "points": m,
        "note": f"{m:,} points, ours {taken} hypotheses, {int(inl.sum()):,} inliers (Open3D {len(o3d_inl):,}); "
                f"normals {angle:.3f} deg apart, offsets {plane[3]:.4f} / {model[3]:.4f} m",
        "checks": {"normal within 0.5 deg of Open3D's": angle <= 0.5,
                   "at least as many inliers as Open3D's (LO-RANSAC)": int(inl.sum()) >= len(o3d_inl)}}
    del spc

    # --- whole pipeline
    if baseline_npz:
        np.savez(baseline_npz, xyz=xyz, intensity=inten)  # the same cloud for the baseline's process
    wall, cpu, peak, result = measure(lambda: detect_lanes(cloud, config=LaneConfig()), repeats)
    steps["detect_lanes"] = {
        "ours": (wall, cpu, peak), "peers": {},
        "note": f"{result.summary()}; stages (s) " + ", ".join(f"{k} {v:.3f}" for k, v in result.timings.items()),
        "checks": {"8 lanes": len(result.lanes) == 8}}

    # --- 1-D DBSCAN of the lateral offsets
    from sklearn.cluster import DBSCAN

    from crossdomain.pipelines.lanes.fit import cluster_offsets, road_coordinates
    cand = result.road & (result.voxel_intensity > result.voxel_threshold)
    _, offsets = road_coordinates(result.voxels[cand, :2], result.heading_rad, result.center_local)
    wall, cpu, peak, labels = measure(lambda: cluster_offsets(offsets, eps_m=0.2, min_points=10), repeats)
    ours = (wall, cpu, peak)
    wall, cpu, peak, ref = measure(lambda: DBSCAN(eps=0.2, min_samples=10).fit_predict(offsets.reshape(-1, 1)),
                                   repeats)
    steps["1-D DBSCAN"] = {
        "ours": ours, "peers": {"scikit-learn": (wall, cpu, peak)}, "note": f"{int(cand.sum()):,} offsets",
        "checks": {"same noise and cluster count as scikit-learn":
                   bool(((labels == -1) == (ref == -1)).all() and labels.max() == ref.max())}}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[430_000, 10_000_000])
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--case", default="road", choices=list(TITLES), help=argparse.SUPPRESS)
    ap.add_argument("--baseline-src", default=None, metavar="DIR",
                    help="a checkout of the code to compare detect_lanes with on the 430k road (e.g. `git archive "
                         "ed5b9d8 crossdomain | tar -x -C DIR`, the pipeline before issue 27), run in its own process "
                         "right after ours on the same points")
    ap.add_argument("--npz", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--baseline-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.baseline_child:
        print(json.dumps(baseline_child(args.npz, args.repeats)))
        return
    if args.child is not None:
        print(json.dumps(child(args.child, args.repeats, args.case, args.npz)))
        return
    print(load())
    print("times: best wall s / best CPU s (all threads); peak: rise of peak RSS, MB; ratio: peer wall / ours wall")
    big = [n for n in args.sizes if n >= 5_000_000]
    runs = [(n, "road") for n in args.sizes] + [(n, case) for case in CUBES for n in big]
    results = []
    checks_ok = True
    import os
    import tempfile

    for n, case in runs:
        npz = os.path.join(tempfile.mkdtemp(), "road.npz") if args.baseline_src and case == "road" and n < 5e6 else None
        cmd = [sys.executable, __file__, "--child", str(n), "--repeats", str(args.repeats), "--case", case]
        proc = subprocess.run(cmd + (["--npz", npz] if npz else []), check=True, capture_output=True, text=True)
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        if npz:
            env = {**os.environ, "PYTHONPATH": os.path.abspath(args.baseline_src)}
            base = subprocess.run([sys.executable, __file__, "--baseline-child", "--npz", npz, "--repeats",
                                   str(args.repeats)], check=True, capture_output=True, text=True, env=env)
            b = json.loads(base.stdout.strip().splitlines()[-1])
            s = r["steps"]["detect_lanes"]
            s["peers"]["baseline"] = b["ours"]
            s["note"] += (f"\n  {'':16s} baseline: {b['summary']}; stages (s) "
                          + ", ".join(f"{k} {v:.3f}" for k, v in b["timings"].items()))
            s["checks"]["at most 1.3x the baseline's wall time"] = s["ours"][0] <= 1.3 * b["ours"][0]
            os.remove(npz)
        results.append(r)
        print(f"\n{r['n']:,} points, {TITLES[case]}")
        for name, s in r["steps"].items():
            w, c, p = s["ours"]
            line = f"  {name:16s} ours {w:7.3f} / {c:7.3f} s {p:6.0f} MB"
            for peer, (pw, pc, pp) in s["peers"].items():
                line += f" | {peer} {pw:7.3f} / {pc:7.3f} s {pp:6.0f} MB, ratio {pw / w:5.1f}x"
            print(line)
            print(f"  {'':16s} {s['note']}")
            for label, ok in s["checks"].items():
                print(f"  {'':16s} check: {label}: {ok}")
                checks_ok &= bool(ok)
    print("\n" + load())
    print("\ntargets (issue 14; wall time of this run, CPU time in brackets):")
    for r in results:
        big = r["n"] >= 5_000_000
        s = r["steps"]
        w, c, _ = s["voxels 0.1 m"]["ours"]
        o3d_wall = s["voxels 0.1 m"]["peers"]["Open3D"][0]
        versus = f"Open3D {o3d_wall:.3f} s, {o3d_wall / w:.1f}x"
        if big and r["case"] == "clustered":
            print(f"  voxels, 10M clustered    <= 0.3 s: {w:.3f} s ({c:.3f}) met: {w <= 0.3} ({versus})")
        elif big and r["case"] == "worst":
            print(f"  voxels, 10M worst case   <= 1.5 s: {w:.3f} s ({c:.3f}) met: {w <= 1.5} ({versus})")
        elif big:
            print(f"  voxels, 10M road     (no target) : {w:.3f} s ({c:.3f}) ({versus})")
        if "RANSAC plane" in s:
            rw, rc, _ = s["RANSAC plane"]["ours"]
            k = 1e6 / s["RANSAC plane"]["points"]
            print(f"  RANSAC per 1M points     <= 0.3 s: {rw * k:.3f} s ({rc * k:.3f}) met: {rw * k <= 0.3} "
                  f"({r['n']:,}-point run)")
        if not big and "detect_lanes" in s:
            pw, pc, _ = s["detect_lanes"]["ours"]
            print(f"  detect_lanes, 430k       <  1 s  : {pw:.3f} s ({pc:.3f}) met: {pw < 1.0}")
    print(f"\nall checks hold: {checks_ok}")


if __name__ == "__main__":
    main()

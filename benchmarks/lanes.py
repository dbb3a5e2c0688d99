"""Benchmark: the lane pipeline on 430k and 10M road points, each step next to Open3D.

Data: the synthetic road of :mod:`crossdomain.synthetic.road` (8 markings, clutter, density
falling with range, points in random order) at the paper's 430,000 points and at 10M; plus, for
the voxel grid's worst case, 10M points uniform in a 36.2 m cube (9.0M occupied 0.1 m voxels).

Per size, in a fresh process (so the peak memory is that size's):

- voxels: ours ``voxel_max_intensity`` (centroid + max intensity per voxel) against Open3D's
  ``voxel_down_sample`` (centroid + mean colour), 0.1 m;
- radius outlier removal on the voxels: ours (grid radius counts of ``crossdomain.refine``)
  against ``remove_radius_outlier`` with the same radius and count; the kept sets must agree;
- RANSAC plane, 1000 hypotheses, 0.1 m: ours ``ransac_plane`` (scored on 20,000 random points,
  refit on all inliers) against ``segment_plane`` on the same 1M (or all) points; the normals must
  agree within 0.5 degrees and ours keep at least 90 % of Open3D's inliers (fewer is expected
  where a road and a sidewalk 15 cm up both fit one 0.1 m band: the most-inliers plane sits
  between them, the least-squares refit on the road);
- DBSCAN of the candidates' lateral offsets: ours (exact 1-D, sorted) against scikit-learn's;
- the whole ``detect_lanes``: wall time, stage times, lanes found, peak RSS of the process.

Each timing is the best of ``--repeats`` after a warm-up (numba compiles on first call). The
load of the 2 shared cores is printed, since other jobs slow every number down.

    python benchmarks/lanes.py [--repeats 3] [--sizes 430000 10000000]

Targets (issue 14, 2 cores): voxel max-intensity <= 0.3 s on the clustered 10M and <= 1.5 s on
the worst case; RANSAC <= 0.3 s per 1M points; the whole pipeline on 430k under 1 s.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np
from _machine import load  # benchmarks/_machine.py (this folder is on sys.path when run as a script)


def best_of(fn, repeats: int):
    fn()
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = fn()
        dt = time.perf_counter() - t0
        if dt < best:
            best, out = dt, r
    return best, out


def road(n: int):
    from crossdomain.synthetic.road import RoadConfig, make_road

    # 8 markings 3.5 m apart on a road + sidewalks ~30 m wide; density tuned so that ~n points come out
    length = 60.0 if n <= 1_000_000 else 200.0
    density = n / (length * 30.0) * (1.15 if length < 100 else 2.05)  # range fall-off thins the far ends
    return make_road(RoadConfig(n_markings=8, length_m=length, density_per_m2=density, seed=1)).cloud


def child(n: int, repeats: int, worst: bool) -> dict:
    import open3d as o3d

    from crossdomain.pipelines.lanes import LaneConfig, detect_lanes
    from crossdomain.pipelines.lanes.stages import radius_outlier_inliers, ransac_plane, voxel_max_intensity

    out: dict = {"n": n, "worst": worst}
    if worst:
        rng = np.random.default_rng(0)
        xyz = rng.uniform(0, 36.2, (n, 3))
        inten = rng.random(n).astype(np.float32)
    else:
        cloud = road(n)
        xyz, inten = cloud.xyz, cloud.fields["intensity"]
        out["n"] = len(cloud)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pc.colors = o3d.utility.Vector3dVector(np.repeat(inten[:, None].astype(np.float64), 3, axis=1))
    t, grid = best_of(lambda: voxel_max_intensity(xyz, inten, voxel_size_m=0.1), repeats)
    t_o3d, down = best_of(lambda: pc.voxel_down_sample(0.1), 1 if worst else repeats)
    out["voxels"] = {"ours_s": t, "open3d_s": t_o3d, "voxels": len(grid), "open3d_voxels": len(down.points)}
    if worst:
        return out
    vox = grid.centroids
    t, ours = best_of(lambda: radius_outlier_inliers(vox, radius_m=0.3, min_neighbors=3), repeats)
    vpc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vox))
    t_o3d, (_, kept) = best_of(lambda: vpc.remove_radius_outlier(nb_points=3, radius=0.3), 1)
    want = np.zeros(len(vox), bool)
    want[np.asarray(kept)] = True
    out["outliers"] = {"ours_s": t, "open3d_s": t_o3d, "points": len(vox), "same": bool((ours == want).all())}
    m = min(len(xyz), 1_000_000)
    sub = xyz[:m] - xyz[:m].mean(axis=0)
    t, (plane, inl) = best_of(lambda: ransac_plane(sub, distance_m=0.1, iterations=1000), repeats)
    spc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sub))
    t_o3d, (model, o3d_inl) = best_of(lambda: spc.segment_plane(distance_threshold=0.1, ransac_n=3,
                                                                num_iterations=1000), 1)
    n_o3d = np.asarray(model[:3]) / np.linalg.norm(model[:3])
    angle = float(np.degrees(np.arccos(min(1.0, abs(float(n_o3d @ plane[:3]))))))
    out["ransac"] = {"ours_s": t, "open3d_s": t_o3d, "points": m, "angle_deg": angle, "inliers": int(inl.sum()),
                     "open3d_inliers": len(o3d_inl)}
    t, result = best_of(lambda: detect_lanes(cloud, config=LaneConfig()), repeats)
    out["pipeline"] = {"s": t, "lanes": len(result.lanes), "summary": result.summary(),
                       "stages_s": {k: round(v, 4) for k, v in result.timings.items()}}
    from sklearn.cluster import DBSCAN

    from crossdomain.pipelines.lanes.fit import cluster_offsets, road_coordinates
    cand = result.road & (result.voxel_intensity > result.threshold)
    _, offsets = road_coordinates(result.voxels[cand, :2], result.heading_rad, result.center_local)
    t, ours = best_of(lambda: cluster_offsets(offsets, eps_m=0.2, min_points=10), repeats)
    t_sk, ref = best_of(lambda: DBSCAN(eps=0.2, min_samples=10).fit_predict(offsets.reshape(-1, 1)), repeats)
    out["dbscan"] = {"ours_s": t, "sklearn_s": t_sk, "points": int(cand.sum()),
                     "same_noise": bool(((ours == -1) == (ref == -1)).all()),
                     "clusters": int(ours.max() + 1), "sklearn_clusters": int(ref.max() + 1)}
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[430_000, 10_000_000])
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--worst", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(args.child, args.repeats, args.worst)))
        return
    print(load())
    runs = [(n, False) for n in args.sizes] + ([(10_000_000, True)] if 10_000_000 in args.sizes else [])
    results = []
    for n, worst in runs:
        cmd = [sys.executable, __file__, "--child", str(n), "--repeats", str(args.repeats)] + (["--worst"] if worst else [])
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
        results.append(r)
        v = r["voxels"]
        name = "worst case (uniform cube)" if worst else "road"
        print(f"\n{r['n']:,} points, {name}")
        print(f"  voxels 0.1 m      ours {v['ours_s']:.3f} s   Open3D {v['open3d_s']:.3f} s   "
              f"ratio {v['open3d_s'] / v['ours_s']:.1f}x   ({v['voxels']:,} voxels, Open3D {v['open3d_voxels']:,})")
        if worst:
            continue
        o, s, p = r["outliers"], r["ransac"], r["pipeline"]
        print(f"  radius outliers   ours {o['ours_s']:.3f} s   Open3D {o['open3d_s']:.3f} s   "
              f"ratio {o['open3d_s'] / o['ours_s']:.1f}x   ({o['points']:,} voxels, same kept set: {o['same']})")
        print(f"  RANSAC 1000 it.   ours {s['ours_s']:.3f} s   Open3D {s['open3d_s']:.3f} s   "
              f"ratio {s['open3d_s'] / s['ours_s']:.1f}x   ({s['points']:,} points; normals {s['angle_deg']:.3f} deg apart, "
              f"inliers {s['inliers']:,} / {s['open3d_inliers']:,})")
        d = r["dbscan"]
        print(f"  1-D DBSCAN        ours {d['ours_s']:.4f} s   scikit-learn {d['sklearn_s']:.4f} s   "
              f"ratio {d['sklearn_s'] / d['ours_s']:.0f}x   ({d['points']:,} offsets; {d['clusters']} / "
              f"{d['sklearn_clusters']} clusters, same noise: {d['same_noise']})")
        assert d["same_noise"] and d["clusters"] == d["sklearn_clusters"]
        print(f"  detect_lanes      {p['s']:.3f} s   {p['summary']}   stages {p['stages_s']}")
        print(f"  peak RSS          {r['peak_rss_mb']:.0f} MB")
        assert o["same"], "radius outlier removal disagrees with Open3D"
        assert s["angle_deg"] < 0.5 and s["inliers"] >= 0.9 * s["open3d_inliers"]
    print("\n" + load())
    print("\ntargets (issue 14; met or not on this run):")
    by = {(r["n"] >= 5_000_000, r["worst"]): r for r in results}
    if (True, False) in by:
        print(f"  voxels, 10M road        <= 0.3 s : {by[(True, False)]['voxels']['ours_s']:.3f} s")
    if (True, True) in by:
        print(f"  voxels, 10M worst case  <= 1.5 s : {by[(True, True)]['voxels']['ours_s']:.3f} s")
    for r in results:
        if not r["worst"]:
            s = r["ransac"]
            print(f"  RANSAC per 1M points    <= 0.3 s : {s['ours_s'] * 1e6 / s['points']:.3f} s ({r['n']:,}-point run)")
    if (False, False) in by:
        print(f"  detect_lanes, 430k      <  1 s   : {by[(False, False)]['pipeline']['s']:.3f} s")


if __name__ == "__main__":
    main()

"""Benchmark: depth-camera clustering of a 1M-point RGB-D frame, ours against Open3D's pipeline.

Data: one frame of the synthetic room (:mod:`crossdomain.synthetic.room`) at 1280 x 800 pixels
(1,024,000 points, every pixel valid) with Kinect-like depth noise and 0.2 % flying pixels.

- ours: :func:`crossdomain.pipelines.depthcam.cluster_cloud` with its defaults (organised
  outlier removal, 3 cm voxels, seeds, growth with the depth cut, merge, CRF, labels back to
  every point), best of ``--repeats`` runs after a warm-up (compilation), with its stage times;
  and the same with ``neighbors="knn"`` (the cloud treated as unorganised).
- Open3D: ``remove_statistical_outlier(9, 2.0)`` + ``voxel_down_sample_and_trace(0.03)`` +
  ``cluster_dbscan(eps=0.075, min_points=4)`` on the voxels, labels traced back to the points:
  the usual unsupervised clustering chain of the library, on the same points. Also stage by
  stage: outlier removal and voxel grid alone.

- the baseline: 1 m cubes (:func:`~crossdomain.pipelines.depthcam.cube_clusters`), no algorithm.

All are scored like the paper (majority true class per cluster: OA, MCA, mIoU) and at the object
level against the room's instances (ARI, completeness, clusters, clusters per object): majority
vote rewards over-segmentation, so the method must beat the cube baseline on ARI and
completeness too (checked and printed). The machine's load (load average, /proc/pressure/cpu)
is printed before and after, since the 2 cores may be shared. docs/rgbd.md quotes this
script's output.

    python benchmarks/depthcam.py [--repeats 5] [--width 1280 --height 800]

Target (issue 8): under 1.85 s for 1M points on 2 cores (the paper: about 1.85 s on an i7-8700K
with an RTX 2080 Ti).
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from crossdomain.pipelines.depthcam.cluster import (DepthCamConfig, cluster_cloud, cube_clusters, evaluate_clusters,
                                            organized_statistical_inliers)
from crossdomain.synthetic.room import ROOM_CLASSES, RoomConfig, make_room_scene
from _machine import load  # benchmarks/_machine.py (this folder is on sys.path when run as a script)

TARGET_S = 1.85


def best_of(fn, repeats: int):
    """(best wall s, its CPU s, the result of the best run) after one warm-up call."""
    fn()
    best = (np.inf, np.inf, None)
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best[0]:
            best = (wall, cpu, out)
    return best


def open3d_pipeline(xyz: np.ndarray, voxel_m: float):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    kept_pcd, kept = pcd.remove_statistical_outlier(nb_neighbors=9, std_ratio=2.0)
    kept = np.asarray(kept)
    lo, hi = kept_pcd.get_min_bound(), kept_pcd.get_max_bound()
    down, _, traced = kept_pcd.voxel_down_sample_and_trace(voxel_m, lo, hi)
    voxel_labels = np.asarray(down.cluster_dbscan(eps=2.5 * voxel_m, min_points=4))
    labels = np.full(len(xyz), -1, np.int64)
    for v, members in enumerate(traced):
        labels[kept[np.asarray(members)]] = voxel_labels[v]
    return labels


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=800)
    args = parser.parse_args()

    import open3d as o3d

    focal = 1000.0 * args.width / 1280
    scene = make_room_scene(RoomConfig(image_width=args.width, image_height=args.height, focal_px=focal,
                                       depth_noise_scale=1.0, flying_pixel_fraction=0.002))
    cloud = scene.views[0].cloud()
    truth, instances = cloud.fields["labels"], cloud.fields["instance"]
    config = DepthCamConfig()
    print(f"{os.cpu_count()} CPUs, numba {numba.get_num_threads()} threads ({numba.threading_layer()}), "
          f"open3d {o3d.__version__}")
    print(f"{len(cloud):,} points ({args.width}x{args.height} frame of the synthetic room), voxel "
          f"{config.voxel_size_m} m")
    print(f"before: {load()}")

    wall, cpu, res = best_of(lambda: cluster_cloud(cloud, config=config), args.repeats)
    wall_knn, cpu_knn, res_knn = best_of(lambda: cluster_cloud(cloud, config=DepthCamConfig(neighbors="knn")),
                                         max(1, args.repeats // 2))
    wall_o3d, cpu_o3d, labels_o3d = best_of(lambda: open3d_pipeline(cloud.xyz, config.voxel_size_m),
                                            max(1, args.repeats // 2))

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.xyz))
    rows, cols = cloud.fields["row"], cloud.fields["col"]
    t_sor, _, _ = best_of(lambda: organized_statistical_inliers(cloud.xyz, rows, cols, k=config.sor_k,
                                                                window_px=config.sor_window_px), args.repeats)
    t_sor_o3d, _, _ = best_of(lambda: pcd.remove_statistical_outlier(nb_neighbors=config.sor_k, std_ratio=2.0),
                              max(1, args.repeats // 2))
    from crossdomain.pipelines.depthcam.cluster import voxelize
    t_vox, _, _ = best_of(lambda: voxelize(cloud.xyz, config.voxel_size_m), args.repeats)
    t_vox_o3d, _, _ = best_of(lambda: pcd.voxel_down_sample(config.voxel_size_m), args.repeats)
    print(f"after:  {load()}")

    names = scene.instance_names

    def score(clusters):
        s = evaluate_clusters(clusters, truth, num_classes=len(ROOM_CLASSES), instances=instances)
        pieces = ", ".join(f"{names[o]} {n}" for o, n in s["clusters_per_object"].items())
        return (f"OA {s['oa']:.3f}  MCA {s['mca']:.3f}  mIoU {s['miou']:.3f}  |  ARI {s['ari']:.3f}  "
                f"completeness {s['completeness']:.3f}  clusters {s['n_clusters']}  "
                f"unlabelled {(np.asarray(clusters) < 0).mean():.4f}\n      clusters per object (>= 5 %): {pieces}")

    print("\nwhole pipeline (best wall time, its CPU time)")
    print(f"  ours (organised)    {wall:6.3f} s  cpu {cpu:6.3f} s   {score(res.clusters)}")
    print("    stages: " + ", ".join(f"{k} {v:.3f}" for k, v in res.timings.items() if k != "total"))
    print(f"  ours (kNN graph)    {wall_knn:6.3f} s  cpu {cpu_knn:6.3f} s   {score(res_knn.clusters)}")
    print(f"  open3d SOR+voxel+DBSCAN {wall_o3d:6.3f} s  cpu {cpu_o3d:6.3f} s   {score(labels_o3d)}")
    print(f"  ratio open3d / ours: {wall_o3d / wall:.2f}x")
    cubes = cube_clusters(cloud.xyz, size_m=1.0)
    print(f"  baseline: 1 m cubes             {score(cubes)}")
    print("\nwhat carries the result (ours, one run each, one setting changed)")
    for label, change in (("no colour cut (color_threshold=inf)", {"color_threshold": np.inf}),
                          ("no depth cut (depth_threshold_m=inf)", {"depth_threshold_m": np.inf}),
                          ("seeds every 1 m (seed_spacing_m=1)", {"seed_spacing_m": 1.0})):
        print(f"  {label:<38} {score(cluster_cloud(cloud, config=DepthCamConfig(**change)).clusters)}")
    ours_s = evaluate_clusters(res.clusters, truth, num_classes=len(ROOM_CLASSES), instances=instances)
    cube_s = evaluate_clusters(cubes, truth, num_classes=len(ROOM_CLASSES), instances=instances)
    beats = all(ours_s[k] > cube_s[k] for k in ("ari", "completeness", "miou"))
    print(f"\ncheck: ours beats 1 m cubes on ARI, completeness and mIoU: {'yes' if beats else 'NO'} "
          f"(ARI {ours_s['ari']:.3f} vs {cube_s['ari']:.3f}, completeness {ours_s['completeness']:.3f} vs "
          f"{cube_s['completeness']:.3f})")
    print("\nstages alone")
    print(f"  outlier removal: ours {t_sor:.3f} s, open3d {t_sor_o3d:.3f} s ({t_sor_o3d / t_sor:.1f}x)")
    print(f"  voxel grid:      ours {t_vox:.3f} s, open3d {t_vox_o3d:.3f} s ({t_vox_o3d / t_vox:.1f}x)")
    verdict = "met" if wall < TARGET_S else "NOT met"
    print(f"\ntarget < {TARGET_S} s for {len(cloud) / 1e6:.2f}M points: {wall:.3f} s, {verdict}")


if __name__ == "__main__":
    main()

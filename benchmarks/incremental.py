"""Benchmark: incremental instance segmentation over 200 VLP-16 scans, ours against recomputing;
and the map's quality from noisy classes (0, 5, 20 % random flips), the robust rule against the
paper's.

Data: the synthetic corridor (:mod:`crossdomain.synthetic.corridor`), a VLP-16-like sensor
(16 beams, 0.2 degree azimuth) moved ``--step`` metres per scan, so that each scan brings about
6k new points after the 15 m crop and the 0.1 m voxel hash (the paper: 5,742 points per scan).

- ours: :meth:`InstanceMap.add_scan` per scan (crop, voxel hash, neighbours, normals,
  join / open / merge); wall and CPU time of each scan, points touched, the map's size.
- peer, the non-incremental way: at scans 1, 50, 100, ... the whole map so far is segmented
  again from scratch with the field's libraries: Open3D ``estimate_normals`` (radius search,
  the same 0.5 m), SciPy ``cKDTree.query_pairs`` and ``csgraph.connected_components`` over the
  pairs of one class whose normals agree (the same rule). Its cost grows with the map; ours
  must not.

Our per-scan time is printed for scans 2-21 and the last 20; the checks are that the instance
step stays under 0.1 s per scan and does not grow (last window / first window < 1.5). The step
runs on one thread (numba's parallel kernels are set to one thread for it), so its CPU time is
what it takes on a free core; the checks use it, and the wall time is printed beside it with the
machine's load, since the 2 cores are shared.

At 6 m between scans the ground and ceiling come out in strips: their VLP-16 rings cross the
4 m wide corridor as parallel arcs, and arcs of consecutive scans lie farther apart than the
0.5 m neighbour distance, so nothing links them (ARI suffers, NMI less). At the 0.5 m steps of a
robot's pace they join (tests/crossdomain/pipelines/test_incremental.py, docs/incremental.md).

Noise: the synthetic street (:mod:`crossdomain.synthetic.street`, seed 3: not the seed 0 on
which ``min_instance_points`` and the smoothing share were set) and the corridor (20 scans,
seed 4), their classes flipped at random for 0, 5 and 20 % of the points, each scan again;
NMI, instances per true object and the share of points in instances under 5 points
(:func:`crossdomain.pipelines.incremental.instance_scores`), for the default (robust) rule and
the paper's (``join_rule="paper"``).

    python benchmarks/incremental.py [--scans 200] [--step 6] [--skip-noise] [--skip-timing]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from crossdomain.metrics import clustering_scores
from crossdomain.pipelines.incremental import IncrementalConfig, InstanceMap, instance_scores
from crossdomain.synthetic.corridor import corridor_sequence
from crossdomain.synthetic.street import flip_labels, street_sequence
from _machine import load  # benchmarks/_machine.py (this folder is on sys.path when run as a script)

TARGET_S = 0.1


def recompute(points: np.ndarray, labels: np.ndarray, config: IncrementalConfig) -> tuple[float, int]:
    """The whole map segmented from scratch (Open3D normals + SciPy pairs and components)."""
    import open3d as o3d
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(config.radius_m))
    normals = np.asarray(pcd.normals)
    pairs = cKDTree(points).query_pairs(config.radius_m, output_type="ndarray")
    same = labels[pairs[:, 0]] == labels[pairs[:, 1]]
    cos = np.abs((normals[pairs[:, 0]] * normals[pairs[:, 1]]).sum(axis=1))
    keep = same & (cos >= np.cos(np.radians(config.normal_angle_deg)))
    g = coo_matrix((np.ones(int(keep.sum())), (pairs[keep, 0], pairs[keep, 1])), shape=(len(points),) * 2)
    n, _ = connected_components(g, directed=False)
    return time.perf_counter() - t0, n


def noise_table() -> None:
    """NMI / instances per object / small share at 0, 5, 20 % flips, both rules, two scenes."""
    scenes = {"street (seed 3)": (street_sequence(seed=3), (0, 1, 2)),
              "corridor (seed 4)": (corridor_sequence(n_scans=20, seed=4), tuple(range(8)))}
    print("scene              rule     flips   NMI    ARI  homog. compl. instances objects per-object small-share "
          "unassigned")
    for name, (seq, classes) in scenes.items():
        for rule in ("robust", "paper"):
            for share in (0.0, 0.05, 0.2):
                m = InstanceMap(IncrementalConfig(join_rule=rule))
                truth = []
                for k in range(len(seq)):
                    labels = flip_labels(seq.labels[k], share, classes=classes, seed=100 + k) if share else seq.labels[k]
                    r = m.add_scan(seq.points_in_scan[k], labels, seq.world_from_scan[k])
                    truth.append(seq.instance[k][r.new_rows])
                s = instance_scores(m.instance_ids, np.concatenate(truth), m.classes)
                print(f"{name:18s} {rule:7s} {share:5.0%}  {s['nmi']:.3f} {s['ari']:.3f}  {s['homogeneity']:.3f}  "
                      f"{s['completeness']:.3f} {s['instances']:9d} {s['objects']:7d} {s['instances_per_object']:10.2f} "
                      f"{s['small_share']:11.3f} {s['unassigned_share']:10.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=200)
    parser.add_argument("--step", type=float, default=6.0, help="metres between scans")
    parser.add_argument("--skip-noise", action="store_true", help="no noise table")
    parser.add_argument("--skip-timing", action="store_true", help="no timing run")
    args = parser.parse_args()
    print(load())
    if not args.skip_noise:
        noise_table()
    if args.skip_timing:
        return
    t0 = time.perf_counter()
    seq = corridor_sequence(n_scans=args.scans, step_m=args.step, max_range_m=30.0)
    print(f"corridor: {args.scans} scans, {np.mean([len(p) for p in seq.points_in_scan]):,.0f} returns per scan "
          f"(made in {time.perf_counter() - t0:.1f} s)")
    config = IncrementalConfig()  # the robust rule (the default)
    print(f"rule: {config.join_rule}, min_instance_points {config.min_instance_points}")
    m = InstanceMap(config)
    m.add_scan(seq.points_in_scan[0][:100], seq.labels[0][:100], seq.world_from_scan[0])  # compile
    m = InstanceMap(config)
    wall, cpu, new, touched, size, peer, truth = [], [], [], [], [], [], []
    checkpoints = {1, 50, 100, 150, args.scans}
    for k in range(args.scans):
        c0 = time.process_time()
        r = m.add_scan(seq.points_in_scan[k], seq.labels[k], seq.world_from_scan[k])
        truth.append(seq.instance[k][r.new_rows])
        cpu.append(time.process_time() - c0)
        wall.append(r.seconds)
        new.append(r.points_new)
        touched.append(r.points_touched)
        size.append(len(m))
        if k + 1 in checkpoints:
            s, _ = recompute(m.points_in_world, m.labels, config)
            peer.append((k + 1, s))
    scores = clustering_scores(m.instance_ids, np.concatenate(truth))
    print(f"new points per scan: mean {np.mean(new[1:]):,.0f} (scan 1: {new[0]:,}); map after {args.scans} scans: "
          f"{size[-1]:,} points, {len(m.instances()['id'])} instances; against the ground truth NMI "
          f"{scores['nmi']:.3f} AMI {scores['ami']:.3f} ARI {scores['ari']:.3f} V {scores['v_measure']:.3f}")
    w = 20
    first, last = np.median(wall[1:1 + w]), np.median(wall[-w:])
    print(f"ours, median wall per scan: scans 2-{w + 1} {first * 1e3:.1f} ms, last {w} {last * 1e3:.1f} ms "
          f"(CPU {np.median(cpu[1:1 + w]) * 1e3:.1f} / {np.median(cpu[-w:]) * 1e3:.1f} ms); points touched "
          f"{np.median(touched[1:1 + w]):,.0f} / {np.median(touched[-w:]):,.0f}")
    for k, s in peer:
        ours = wall[k - 1]
        print(f"scan {k:4d}: map {size[k - 1]:>9,} points  ours {ours * 1e3:7.1f} ms  recompute {s * 1e3:9.1f} ms  "
              f"ratio {s / ours:7.1f}x")
    print(load())
    cpu_first, cpu_last = np.median(cpu[1:1 + w]), np.median(cpu[-w:])
    ok_time = max(cpu_first, cpu_last) < TARGET_S
    ok_growth = cpu_last / cpu_first < 1.5
    print(f"check: instance step under {TARGET_S} s per scan (CPU, one thread): {'PASS' if ok_time else 'FAIL'} "
          f"({max(cpu_first, cpu_last) * 1e3:.1f} ms; wall {max(first, last) * 1e3:.1f} ms on this machine now)")
    print(f"check: no growth from scan 1 to {args.scans} (last / first < 1.5): {'PASS' if ok_growth else 'FAIL'} "
          f"(CPU {cpu_last / cpu_first:.2f}, wall {last / first:.2f}; points touched "
          f"{np.median(touched[-w:]) / np.median(touched[1:1 + w]):.2f})")


if __name__ == "__main__":
    main()

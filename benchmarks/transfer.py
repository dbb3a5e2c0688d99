"""Label transfer per view: ours against the straightforward NumPy version, same data, one process.

Scene: N points on the faces of a 40 m x 40 m x 10 m box ("buildings" of a survey), V views of
1920x1080 looking at it from outside, a random label image per view. Segmentation is excluded.
Per view, ours = project_points + z-buffer (splat radius 1) + visibility + label lookup + vote
accumulation; NumPy = project every point with matrix products, z-buffer by ``np.minimum.at``
on packed depths, the same visibility test, ``np.add.at`` votes. Then the automatic rule (the
coverage rule of ``crossdomain.geometry.coverage``, what ``crossdomain transfer`` runs without
``--radius-px``) on the same views, without and with the faces' normals (then also the fixed
radius 1 with normals): its cost per view against the fixed radius 1 of the same run, and
against issue 12's baseline, the fixed radius 1 before the rule (``--baseline-s``, 0.64 s on
the idle 2-core machine). Target: at most 1.3x.

    python benchmarks/transfer.py --points 10000000 --views 20
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from crossdomain.core import PinholeCamera
from crossdomain.geometry.poses import look_at
from crossdomain.transfer import VoteTable, view_votes


def scene(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points and their (N, 3) float32 outward normals (analytic, of the faces)."""
    rng = np.random.default_rng(seed)
    face = rng.integers(0, 5, n)
    u, v = rng.random(n), rng.random(n)
    pts = np.empty((n, 3))
    # four walls and a roof of a 40 x 40 x 10 m block, UTM-sized offset
    pts[:, 0] = np.where(face == 0, 0.0, np.where(face == 1, 40.0, u * 40))
    pts[:, 1] = np.where(face == 2, 0.0, np.where(face == 3, 40.0, np.where(face < 2, u * 40, v * 40)))
    pts[:, 2] = np.where(face == 4, 10.0, v * 10)
    normals = np.zeros((n, 3), np.float32)
    normals[np.arange(n), np.array([0, 0, 1, 1, 2])[face]] = np.array([-1, 1, -1, 1, 1], np.float32)[face]
    return pts + np.array([350_000.0, 5_600_000.0, 100.0]), normals


def numpy_view(camera, cam_from_world, points, labels_img, votes, abs_tol=0.02, rel_tol=0.005):
    # the kernels' documented arithmetic: the camera centre subtracted first in float64 (survey
    # coordinates), then the rotation row by row; R X + t instead differs in the last bits and
    # flips a rare pixel or depth tie
    d = points - cam_from_world.center
    rot = cam_from_world.rotation
    x = rot[0, 0] * d[:, 0] + rot[0, 1] * d[:, 1] + rot[0, 2] * d[:, 2]
    y = rot[1, 0] * d[:, 0] + rot[1, 1] * d[:, 1] + rot[1, 2] * d[:, 2]
    zc = rot[2, 0] * d[:, 0] + rot[2, 1] * d[:, 1] + rot[2, 2] * d[:, 2]
    # depths as float32, the z-buffer's documented precision (ZBuffer.depth), compared in float64
    z = zc.astype(np.float32).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * (x / zc) + camera.cx
        v = camera.fy * (y / zc) + camera.cy
    c = np.floor(u + 0.5)
    r = np.floor(v + 0.5)
    ok = (z > 0) & (c >= 0) & (c < camera.width) & (r >= 0) & (r < camera.height)
    idx = np.flatnonzero(ok)
    pix = r[ok].astype(np.int64) * camera.width + c[ok].astype(np.int64)
    depth = np.full(camera.width * camera.height, np.inf)
    for dr in (-1, 0, 1):  # 3x3 splat, as ours with radius 1
        for dc in (-1, 0, 1):
            rr, cc = r[ok] + dr, c[ok] + dc
            inside = (rr >= 0) & (rr < camera.height) & (cc >= 0) & (cc < camera.width)
            np.minimum.at(depth, (rr[inside] * camera.width + cc[inside]).astype(np.int64), z[ok][inside])
    zp = z[ok]
    seen = zp <= depth[pix] + abs_tol + rel_tol * zp
    lab = labels_img.ravel()[pix[seen]]
    np.add.at(votes, (idx[seen], lab), 1.0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--numpy-views", type=int, default=3, help="views for the (slow) NumPy baseline")
    ap.add_argument("--baseline-s", type=float, default=0.64,
                    help="issue 12's baseline: the fixed radius 1 per view before the coverage rule (0.64 s on the idle "
                         "2-core machine; measure it on yours to compare there)")
    args = ap.parse_args()
    pts, normals = scene(args.points)
    cam = PinholeCamera(width=1920, height=1080, fx=1500.0, fy=1500.0, cx=959.5, cy=539.5)
    centre = pts.mean(axis=0)
    rng = np.random.default_rng(1)
    poses = []
    for i in range(args.views):
        a = 2 * np.pi * i / args.views
        eye = centre + np.array([60 * np.cos(a), 60 * np.sin(a), rng.uniform(-3, 8)])
        poses.append(look_at(eye, centre + rng.normal(0, 3, 3)))
    labels = [rng.integers(0, 5, (1080, 1920)).astype(np.int32) for _ in range(args.views)]
    input_mb = pts.nbytes / 2**20
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    table = VoteTable(len(pts), 5)
    view_votes(cam, poses[0], pts[:1000], labels[0], radius_px=1)  # compile
    t, c = time.perf_counter(), time.process_time()
    seen = 0
    for pose, lab in zip(poses, labels):
        vv = view_votes(cam, pose, pts, lab, radius_px=1)
        table.add(vv.point_index, vv.labels)
        seen += vv.point_index.size
    ours = (time.perf_counter() - t) / args.views
    ours_cpu = (time.process_time() - c) / args.views
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    def timed(**kw):
        """(wall s, CPU s) per view of ``view_votes`` with ``kw`` over all views, and the last view's report."""
        view_votes(cam, poses[0], pts[:1000], labels[0],
                   **{k: (v[:1000] if k == "normals" else v) for k, v in kw.items()})  # compile
        votes = VoteTable(len(pts), 5)
        t, c = time.perf_counter(), time.process_time()
        for pose, lab in zip(poses, labels):
            vv = view_votes(cam, pose, pts, lab, **kw)
            votes.add(vv.point_index, vv.labels)
        return (time.perf_counter() - t) / args.views, (time.process_time() - c) / args.views, vv.visibility

    auto, auto_cpu, last = timed()
    # with normals: the slope allowance, and for the rule the tangent-plane and crease tests
    fixed_n, fixed_n_cpu, _ = timed(radius_px=1, normals=normals)
    auto_n, auto_n_cpu, _ = timed(normals=normals)

    votes = np.zeros((len(pts), 5))
    t = time.perf_counter()
    for pose, lab in list(zip(poses, labels))[:args.numpy_views]:
        numpy_view(cam, pose, pts, lab, votes)
    numpy_s = (time.perf_counter() - t) / args.numpy_views
    print(f"{args.points:,} points, {args.views} views of 1920x1080, {seen / args.views:,.0f} points seen per view")
    print(f"ours, fixed radius 1: {ours:.3f} s wall, {ours_cpu:.3f} s CPU per view ({args.points / ours / 1e6:.1f} M points/s; "
          f"0.64 s on the idle 2-core machine, the baseline of issue 12)")
    print(f"ours, coverage rule (automatic): {auto:.3f} s wall, {auto_cpu:.3f} s CPU per view, {auto / ours:.2f}x "
          f"the fixed radius 1 (CPU: {auto_cpu / ours_cpu:.2f}x); "
          f"last view: {last.describe()}")
    print(f"ours, fixed radius 1 with normals: {fixed_n:.3f} s wall, {fixed_n_cpu:.3f} s CPU per view")
    print(f"ours, coverage rule with normals: {auto_n:.3f} s wall, {auto_n_cpu:.3f} s CPU per view, {auto_n / ours:.2f}x "
          f"the fixed radius 1, {auto_n / fixed_n:.2f}x the fixed radius 1 with normals")
    print(f"check: coverage rule <= 1.3x the fixed radius 1 per view: {auto / ours <= 1.3}")
    # issue 12's target is against the radius-1 cost before the rule (--baseline-s); the kernel
    # work that made the rule cheaper made the fixed radius faster too, so the ratios above are
    # against a faster baseline than the issue's
    print(f"check: coverage rule with normals <= 1.3x issue 12's baseline of {args.baseline_s} s per view: "
          f"{auto_n <= 1.3 * args.baseline_s} ({auto_n / args.baseline_s:.2f}x; without normals "
          f"{auto / args.baseline_s:.2f}x)")
    print(f"numpy: {numpy_s:.3f} s per view (first {args.numpy_views} views)")
    print(f"ratio numpy / ours: {numpy_s / ours:.1f}x")
    # both count the same votes on the views they share
    first = VoteTable(len(pts), 5)
    for pose, lab in list(zip(poses, labels))[:args.numpy_views]:
        vv = view_votes(cam, pose, pts, lab, radius_px=1)
        first.add(vv.point_index, vv.labels)
    print(f"check: same votes as NumPy on those views: {np.array_equal(first.votes, votes)}")
    print(f"input {input_mb:.0f} MiB; peak RSS before {rss0:.0f} MiB, after ours {rss1:.0f} MiB "
          f"(+{rss1 - rss0:.0f} MiB for votes + per-view buffers)")


if __name__ == "__main__":
    main()

"""Benchmark: read_cloud / write_cloud against the library each format wraps, on the same cloud.

Our readers and writers are thin layers over laspy, plyfile, Open3D, pye57 and NumPy; this shows
what the layer costs (field mapping, validation, atomic rename) and what doubles in E57 cost
against pye57's single-precision writer. Same process, one warm-up, best of ``--repeats``.

    python benchmarks/io.py [--points 1000000] [--repeats 3]

Prints seconds per call and the ratio ours / peer (1.0 = no overhead). Reads time both readers
on the peer's file; writes time each writer on its own output, and ours writes more where the
peer loses data (an exact-intensity extra dimension in LAS, float64 coordinates in E57).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from crossdomain.core import PointCloud
from crossdomain.io import read_cloud, write_cloud


def best(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def make_cloud(n: int) -> PointCloud:
    rng = np.random.default_rng(0)
    xyz = np.round(rng.uniform(0, 500, (n, 3)), 3) + [350_000.0, 5_600_000.0, 100.0]
    return PointCloud(xyz, {"intensity": rng.random(n).astype(np.float32),
                            "colors": rng.integers(0, 256, (n, 3)).astype(np.uint8),
                            "labels": rng.integers(0, 8, n).astype(np.int32)})


def peers(cloud: PointCloud, d: Path) -> dict[str, tuple]:
    import laspy
    import open3d as o3d
    import plyfile
    import pye57

    xyz, f = cloud.xyz, cloud.fields

    def laspy_write(path):
        header = laspy.LasHeader(point_format=7, version="1.4")
        header.offsets, header.scales = np.floor(xyz.min(axis=0)), [0.001] * 3
        header.add_extra_dims([laspy.ExtraBytesParams("label", np.int32)])
        las = laspy.LasData(header)
        las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        las.intensity = np.round(f["intensity"] * 65535).astype(np.uint16)
        las.red, las.green, las.blue = (f["colors"][:, k].astype(np.uint16) * 257 for k in range(3))
        las.label = f["labels"]
        las.write(str(path))

    def laspy_read(path):
        las = laspy.read(str(path))
        return np.column_stack([las.x, las.y, las.z]), np.asarray(las.intensity), np.asarray(las.label)

    def ply_write(path):
        table = np.empty(len(xyz), [("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "u1"), ("green", "u1"),
                                    ("blue", "u1"), ("scalar_intensity", "f4"), ("scalar_label", "i4")])
        for k, c in enumerate("xyz"):
            table[c] = xyz[:, k]
        for k, c in enumerate(("red", "green", "blue")):
            table[c] = f["colors"][:, k]
        table["scalar_intensity"], table["scalar_label"] = f["intensity"], f["labels"]
        plyfile.PlyData([plyfile.PlyElement.describe(table, "vertex")]).write(str(path))

    def o3d_write(path):
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(xyz))
        pc.point.intensity = o3d.core.Tensor(f["intensity"][:, None])
        pc.point.colors = o3d.core.Tensor(f["colors"])
        pc.point.label = o3d.core.Tensor(f["labels"][:, None])
        o3d.t.io.write_point_cloud(str(path), pc)

    def e57_write(path):
        e57 = pye57.E57(str(path), mode="w")
        e57.write_scan_raw({"cartesianX": xyz[:, 0], "cartesianY": xyz[:, 1], "cartesianZ": xyz[:, 2],
                            "intensity": f["intensity"], "colorRed": f["colors"][:, 0],
                            "colorGreen": f["colors"][:, 1], "colorBlue": f["colors"][:, 2]})
        e57.close()

    def e57_read(path):
        return pye57.E57(str(path)).read_scan(0, intensity=True, colors=True, ignore_missing_fields=True)

    def text_write(path):
        table = np.column_stack([xyz, f["colors"], f["intensity"], f["labels"]])
        np.savetxt(path, table, fmt=["%.17g"] * 3 + ["%d"] * 3 + ["%.9g", "%d"], header="x y z r g b intensity label",
                   comments="")

    return {
        ".laz": ("laspy", laspy_write, laspy_read),
        ".las": ("laspy", laspy_write, laspy_read),
        ".ply": ("plyfile", ply_write, lambda p: np.array(plyfile.PlyData.read(str(p))["vertex"].data)),
        ".pcd": ("open3d.t.io", o3d_write, lambda p: o3d.t.io.read_point_cloud(str(p))),
        ".e57": ("pye57 (float32 xyz)", e57_write, e57_read),
        ".xyz": ("numpy savetxt/loadtxt", text_write, lambda p: np.loadtxt(p, skiprows=1)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cloud = make_cloud(args.points)
    e57_cloud = PointCloud(cloud.xyz, {k: cloud.fields[k] for k in ("intensity", "colors")})  # E57 has no labels
    d = Path(tempfile.mkdtemp())
    print(f"{args.points:,} points (xyz at UTM size, intensity, colors, labels); seconds, best of {args.repeats}")
    print(f"{'format':6} {'peer':22} {'write ours':>10} {'peer':>8} {'ratio':>6}   {'read ours':>9} {'peer':>8} {'ratio':>6}")
    for ext, (name, peer_write, peer_read) in peers(cloud, d).items():
        ours_path, peer_path = d / f"ours{ext}", d / f"peer{ext}"
        source = e57_cloud if ext == ".e57" else cloud
        w_ours = best(lambda: write_cloud(source, ours_path), args.repeats)
        w_peer = best(lambda: peer_write(peer_path), args.repeats)
        r_ours = best(lambda: read_cloud(peer_path), args.repeats)  # the same file for both readers
        r_peer = best(lambda: peer_read(peer_path), args.repeats)
        print(f"{ext:6} {name:22} {w_ours:10.3f} {w_peer:8.3f} {w_ours / w_peer:6.2f}   "
              f"{r_ours:9.3f} {r_peer:8.3f} {r_ours / r_peer:6.2f}")
    e57_error = np.abs(read_cloud(d / "peer.e57").xyz - cloud.xyz).max()
    print(f"E57 coordinate error: pye57's writer {e57_error * 1000:.1f} mm, ours "
          f"{np.abs(read_cloud(d / 'ours.e57').xyz - cloud.xyz).max() * 1000:.1f} mm")


if __name__ == "__main__":
    main()

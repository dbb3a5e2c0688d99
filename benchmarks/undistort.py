"""Why PinholeCamera.undistort is not cv2.undistortPoints: accuracy near the edge of the field, and speed.

Run: ``python benchmarks/undistort.py``. Prints, for a realistic wide-angle distortion and for a
strong barrel one, the worst error in pixels of cv2.undistortPoints (default 5 iterations, and run
with an EPS criterion to 20 / 100 / 1000 iterations) and of ours, on a full 640x480 pixel grid and
on points close to the edge of the valid field, plus the time per full grid.

``crossdomain.core`` is NumPy-only, so cv2 is not available there in any case.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from crossdomain.core.camera import PinholeCamera

CASES = {
    "wide (k1 k2 p1 p2 k3)": PinholeCamera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5,
                                           distortion=(-0.28, 0.07, 0.0008, -0.0005, -0.008)),
    "strong barrel": PinholeCamera(width=640, height=480, fx=300.0, fy=300.0, cx=319.5, cy=239.5,
                                   distortion=(-0.45, 0.2, 0.0, 0.0, -0.04)),
}


def timed(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


def main() -> None:
    for name, cam in CASES.items():
        rng = np.random.default_rng(0)
        # ground truth: undistorted normalised points, distorted by the forward model
        grid_v, grid_u = np.mgrid[:cam.height, :cam.width]
        truth_grid = cam.unproject(np.column_stack([grid_u.ravel(), grid_v.ravel()]).astype(float),
                                   np.ones(grid_u.size))[:, :2]
        ok = np.isfinite(truth_grid).all(axis=1)
        truth_grid = truth_grid[ok]
        r = cam.valid_radius * rng.uniform(0.9, 0.999, 2000)
        a = rng.uniform(0, 2 * np.pi, 2000)
        truth_edge = np.column_stack([r * np.cos(a), r * np.sin(a)])
        print(f"{name}: valid radius {cam.valid_radius:.4f}")
        for label, truth in (("640x480 grid", truth_grid), ("edge of field", truth_edge)):
            uv = cam.project(np.column_stack([truth, np.ones(len(truth))]))
            dist = np.array(cam.distortion)
            row = [f"  {label:14s} worst error px:"]
            for it in (None, 20, 100, 1000):
                kw = {} if it is None else {"criteria": (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, it, 1e-12)}
                got, t_cv = timed(lambda: cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, dist, **kw).reshape(-1, 2))
                row.append(f"cv2[{it or 5}] {np.abs(got - truth).max() * cam.fx:.2e} ({t_cv * 1e3:.0f} ms)")
            ours, t_ours = timed(lambda: cam.undistort(np.column_stack([(uv[:, 0] - cam.cx) / cam.fx,
                                                                        (uv[:, 1] - cam.cy) / cam.fy])))
            row.append(f"ours {np.abs(ours - truth).max() * cam.fx:.2e} ({t_ours * 1e3:.0f} ms, "
                       f"{t_ours / t_cv:.1f}x the time of cv2[1000])")
            print(" | ".join(row))


if __name__ == "__main__":
    main()

"""One camera's pose from 2D-3D correspondences: RANSAC PnP, then least-squares refinement.

Correspondences are picked point pairs (a pixel in the photo and the same point in the cloud) or
matches the caller computes. Pixels follow OpenCV (top-left pixel centre at (0, 0)); points are
world coordinates in metres. A correspondence CSV has a header with the columns ``u,v,x,y,z``
(extra columns, such as a point label, are ignored)::

    u,v,x,y,z
    812.4,533.0,512344.180,5403215.020,101.950

Survey coordinates are large (UTM northings ~5e6 m); the solver works relative to the points'
centroid, so the pose keeps millimetres there.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_array, as_points, positive, positive_int

#: Columns a correspondence CSV must have.
CORRESPONDENCE_COLUMNS = ("u", "v", "x", "y", "z")

#: Fewest correspondences :func:`refine_pose` accepts.
MIN_CORRESPONDENCES = 6


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """The result of :func:`refine_pose`.

    Attributes
    ----------
    cam_from_world : the refined pose.
    inliers : (N,) bool, correspondences within the threshold of the refined pose.
    residuals_px : (N,) float64 reprojection error of every correspondence under the refined pose
        (NaN for points behind the camera).
    rms_before_px : RMS reprojection error over the inliers before refinement: of the initial pose
        when one was given, else of the RANSAC pose.
    rms_after_px : RMS reprojection error over the inliers of the refined pose.

    Examples
    --------
    >>> est = PoseEstimate(Rigid3.identity(), np.array([True, True, False]), np.array([0.5, 1.0, 9.0]),
    ...                    rms_before_px=3.2, rms_after_px=0.79)
    >>> est.n_inliers, est.residuals_px[est.inliers].tolist()
    (2, [0.5, 1.0])
    """

    cam_from_world: Rigid3
    inliers: np.ndarray
    residuals_px: np.ndarray
    rms_before_px: float
    rms_after_px: float

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def reprojection_errors(camera: PinholeCamera, cam_from_world: Rigid3, points_in_world: Any,
                        pixels: Any) -> np.ndarray:
    """(N,) float64 distance in pixels between projected points and observed pixels.

    NaN for points on or behind the camera plane.

    Examples
    --------
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    >>> reprojection_errors(cam, Rigid3.identity(), [[0.0, 0.0, 2.0], [0.0, 0.0, -1.0]],
    ...                     [[34.5, 27.5], [0.0, 0.0]]).tolist()
    [5.0, nan]
    """
    points = as_points(points_in_world, name="points_in_world")
    uv = as_array(pixels, name="pixels", shape=(points.shape[0], 2))
    projected = camera.project(cam_from_world.apply(points))
    return np.linalg.norm(projected - uv, axis=1)


def _rms(errors: np.ndarray) -> float:
    e = errors[np.isfinite(errors)]
    return float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")


def refine_pose(points_in_world: Any, pixels: Any, camera: PinholeCamera, *,
                cam_from_world_init: Rigid3 | None = None, threshold_px: float = 4.0,
                confidence: float = 0.999, max_iterations: int = 2000, seed: int = 0) -> PoseEstimate:
    """Estimate ``cam_from_world`` from correspondences with RANSAC PnP and refine it (Levenberg-Marquardt).

    ``cv2.solvePnPRansac`` (EPnP minimal sets) finds the pose and its inliers; ``cv2.solvePnPRefineLM``
    minimises the inliers' reprojection error; inliers are re-selected under the refined pose and
    refined once more when they changed.

    Parameters
    ----------
    points_in_world : (N, 3) float64 world points in metres, N >= :data:`MIN_CORRESPONDENCES`.
    pixels : (N, 2) float64 observed pixels (u, v) of those points (distorted, as in the photo).
    camera : the photo's camera (its distortion is used).
    cam_from_world_init : a pose to compare against (``rms_before_px``), e.g. from a rig.
    threshold_px : RANSAC inlier threshold in pixels.
    confidence : RANSAC confidence.
    max_iterations : RANSAC iterations at most.
    seed : seed of OpenCV's random generator, for repeatable results.

    Returns
    -------
    PoseEstimate

    Raises
    ------
    ValidationError
        Too few correspondences, or no pose with at least :data:`MIN_CORRESPONDENCES` inliers.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> cam = PinholeCamera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5)
    >>> truth = Rigid3.from_rotvec([0.1, -0.2, 0.05], [0.3, -0.1, 4.0])
    >>> points = rng.uniform(-1, 1, (30, 3))
    >>> pixels = cam.project(truth.apply(points))
    >>> pixels[:5] += 60.0                                  # five wrong picks
    >>> est = refine_pose(points, pixels, cam)
    >>> est.n_inliers, est.cam_from_world.allclose(truth, atol=1e-6), est.rms_after_px < 1e-6
    (25, True, True)
    """
    import cv2
    points = as_points(points_in_world, name="points_in_world")
    uv = as_array(pixels, name="pixels", shape=(points.shape[0], 2))
    if not isinstance(camera, PinholeCamera):
        raise ValidationError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
    if points.shape[0] < MIN_CORRESPONDENCES:
        raise ValidationError(f"points_in_world: expected at least {MIN_CORRESPONDENCES} correspondences, "
                              f"got {points.shape[0]}")
    threshold_px = positive(threshold_px, name="threshold_px")
    confidence = float(confidence)
    if not 0.0 < confidence < 1.0:
        raise ValidationError(f"confidence: expected a value in (0, 1), got {confidence}")
    max_iterations = positive_int(max_iterations, name="max_iterations")
    if cam_from_world_init is not None and not isinstance(cam_from_world_init, Rigid3):
        raise ValidationError(f"cam_from_world_init: expected a Rigid3, got {type(cam_from_world_init).__name__}")

    # solve in a frame centred on the points: cam_from_world = cam_from_local @ local_from_world
    origin = points.mean(axis=0)
    local = points - origin
    world_from_local = Rigid3(np.eye(3), origin)
    k, dist = camera.K, camera.distortion_array
    cv2.setRNGSeed(int(seed))
    ok, rvec, tvec, idx = cv2.solvePnPRansac(local, uv, k, dist, iterationsCount=max_iterations,
                                             reprojectionError=threshold_px, confidence=confidence,
                                             flags=cv2.SOLVEPNP_EPNP)
    if not ok or idx is None or len(idx) < MIN_CORRESPONDENCES:
        found = 0 if idx is None else len(idx)
        raise ValidationError(f"correspondences: RANSAC PnP found no pose with {MIN_CORRESPONDENCES} or more "
                              f"inliers within {threshold_px} px (best: {found} of {points.shape[0]})")
    inliers = np.zeros(points.shape[0], dtype=bool)
    inliers[np.ravel(idx)] = True
    ransac_pose = Rigid3.from_rotvec(np.ravel(rvec), np.ravel(tvec)) @ world_from_local.inverse()
    for _ in range(2):
        rvec, tvec = cv2.solvePnPRefineLM(local[inliers], uv[inliers], k, dist, rvec, tvec)
        pose = Rigid3.from_rotvec(np.ravel(rvec), np.ravel(tvec)) @ world_from_local.inverse()
        residuals = reprojection_errors(camera, pose, points, uv)
        with np.errstate(invalid="ignore"):
            refreshed = residuals <= threshold_px
        if np.array_equal(refreshed, inliers) or refreshed.sum() < MIN_CORRESPONDENCES:
            break
        inliers = refreshed
    before = cam_from_world_init if cam_from_world_init is not None else ransac_pose
    rms_before = _rms(reprojection_errors(camera, before, points[inliers], uv[inliers]))
    return PoseEstimate(cam_from_world=pose, inliers=inliers, residuals_px=residuals, rms_before_px=rms_before,
                        rms_after_px=_rms(residuals[inliers]))


def read_correspondences(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Picked point pairs from a CSV with columns :data:`CORRESPONDENCE_COLUMNS`.

    Returns
    -------
    points_in_world : (N, 3) float64, metres.
    pixels : (N, 2) float64, OpenCV pixel convention.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "pairs.csv"
    >>> _ = path.write_text("label,u,v,x,y,z\\npier,812.5,533.0,10.0,20.0,1.5\\n")
    >>> points, pixels = read_correspondences(path)
    >>> points.tolist(), pixels.tolist()
    ([[10.0, 20.0, 1.5]], [[812.5, 533.0]])
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"correspondence file {p} does not exist")
    with p.open(newline="", encoding="utf-8") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise FileFormatError(f"{p}: empty; expected a header {','.join(CORRESPONDENCE_COLUMNS)} and one row per pair")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CORRESPONDENCE_COLUMNS if c not in header]
    if missing:
        raise FileFormatError(f"{p}: missing column(s) {', '.join(missing)}; the header is {','.join(header)}")
    col = [header.index(c) for c in CORRESPONDENCE_COLUMNS]
    values = np.empty((len(rows) - 1, 5))
    for i, row in enumerate(rows[1:]):
        for j, c in enumerate(col):
            try:
                values[i, j] = float(row[c])
            except (ValueError, IndexError):
                cell = row[c] if c < len(row) else "(missing)"
                raise FileFormatError(f"{p}: row {i + 1}: column {CORRESPONDENCE_COLUMNS[j]} is {cell!r}, "
                                      "expected a number") from None
    if not values.shape[0]:
        raise FileFormatError(f"{p}: a header but no point pairs")
    if not np.isfinite(values).all():
        raise FileFormatError(f"{p}: NaN or inf in row {int(np.flatnonzero(~np.isfinite(values).all(1))[0]) + 1}")
    return values[:, 2:5].copy(), values[:, 0:2].copy()

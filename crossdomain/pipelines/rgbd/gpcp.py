"""Gradual point cloud processing (GPCP): label an RGB-D cloud through a virtual 2D image.

After Tran, "An Implementation of Gradual Point Cloud Processing": the frame's pixels become
points (``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``, ``z = d``), the points are projected
into a virtual camera (``x_p = K [R | t] x``: the real camera, or any viewpoint, optionally
perturbed by a small random rotation ``Rz Ry Rx`` and translation to simulate sensor inaccuracy),
the virtual image is segmented by a 2D model (DeepLabV3 in the paper) and each point takes the
label at its own pixel through the z-buffer's index map (an O(1) lookup per point).

Where this differs from the paper's snippet:

- a point outside the virtual image, or hidden behind a nearer point at its pixel, gets -1 (no
  evidence) instead of the label of whatever pixel it falls on (the snippet's bounds check
  assigns 0 and then overwrites it anyway);
- holes: a pixel that a point reaches shows its nearest point (never a splat of a
  neighbour), empty pixels are filled from a splatted z-buffer of ``radius_px`` and small
  remaining holes are inpainted (OpenCV Telea), so seen from the sensor itself the virtual image
  *is* the photo at every valid-depth pixel and GPCP returns the segmenter's labels exactly;
- occlusion: with ``occlusion_radius_px`` > 0, a point counts as hidden when a splat of a nearer
  surface covers its pixel (for viewpoints away from the sensor, where the background would show
  through the gaps of a foreground surface); 0 (default) tests against each pixel's own nearest
  point, which is right for the sensor's viewpoint, where every pixel holds exactly one point;
- pixel coordinates are rounded to the nearest pixel; the paper's snippet truncates them
  (``astype(int)``), which shifts every projection by up to a pixel towards the top-left (and
  rounds negative coordinates towards 0, into the image); a review measured 3.3 % of a frame's
  points moved to a neighbouring pixel that way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.io.rgbd import RGBDFrame
from crossdomain.io.config import ConfigFile


@dataclass(frozen=True)
class GPCPConfig(ConfigFile):
    """Virtual view and lookup settings (serialisable to YAML/JSON, echoed into outputs).

    Attributes
    ----------
    radius_px : splat half-width that fills empty pixels of the virtual image (the paper's
        "holes"); pixels a point reaches keep that point. 0 = no filling.
    occlusion_radius_px : splat half-width of the z-buffer that decides which points are hidden
        (module docstring); 0 = each pixel's own nearest point.
    inpaint_max_hole_px : holes (4-connected components of empty pixels after filling) of at most
        this many pixels are inpainted (OpenCV Telea) before segmentation; 0 = off.
    rotation_noise_deg : standard deviation of the three random rotation angles (Rz Ry Rx chain
        of the paper); 0 = exact.
    translation_noise_m : standard deviation of the random translation on each axis; 0 = exact.
    seed : random seed of the perturbation.
    abs_tol_m, rel_tol : depth tolerance of the visibility test (``d <= zbuffer + abs_tol_m +
        rel_tol * d``).

    Examples
    --------
    >>> GPCPConfig(rotation_noise_deg=2.0, seed=1).radius_px
    1
    >>> GPCPConfig(radius_px=-1)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: radius_px: expected an integer >= 0, got -1
    """

    radius_px: int = 1
    occlusion_radius_px: int = 0
    inpaint_max_hole_px: int = 16
    rotation_noise_deg: float = 0.0
    translation_noise_m: float = 0.0
    seed: int = 0
    abs_tol_m: float = 0.02
    rel_tol: float = 0.01

    def __post_init__(self) -> None:
        for name in ("radius_px", "occlusion_radius_px", "inpaint_max_hole_px", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValidationError(f"{name}: expected an integer >= 0, got {v!r}")
        for name in ("rotation_noise_deg", "translation_noise_m", "abs_tol_m", "rel_tol"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.number)) or not np.isfinite(v) or v < 0:
                raise ValidationError(f"{name}: expected a finite value >= 0, got {v!r}")


@dataclass(eq=False)
class VirtualImage:
    """A rendered virtual view.

    Attributes
    ----------
    image : (H, W, 3) uint8 RGB.
    index : (H, W) int64 point shown at each pixel (its own nearest point, else the splat that
        filled it); -1 where inpainted or empty.
    holes : (H, W) bool, pixels that show nothing (``background`` colour).
    inpainted : (H, W) bool, pixels filled by inpainting.

    Examples
    --------
    A 4x3 view of 11 points, one pixel short; without splats that pixel is inpainted:

    >>> rows, cols = np.divmod(np.arange(11), 4)
    >>> cam = PinholeCamera(width=4, height=3, fx=4.0, fy=4.0, cx=1.5, cy=1.0)
    >>> points = cam.unproject(np.c_[cols, rows].astype(float), np.ones(11))
    >>> v = render_virtual_image(cam, Rigid3.identity(), points, np.full((11, 3), 200, np.uint8), radius_px=0)
    >>> v.index.tolist(), int(v.holes.sum()), np.argwhere(v.inpainted).tolist(), v.image.shape
    ([[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, -1]], 0, [[2, 3]], (3, 4, 3))
    """

    image: np.ndarray
    index: np.ndarray
    holes: np.ndarray
    inpainted: np.ndarray


@dataclass(eq=False)
class GPCPResult:
    """Per-point labels and what produced them.

    Attributes
    ----------
    labels : (N,) int32, the segmenter's label at the point's pixel; -1 outside the virtual
        image, hidden, or where the segmenter made no decision.
    confidence : (N,) float32 segmenter confidence at that pixel, 0 where ``labels`` is -1.
    virtual : the VirtualImage that was segmented.
    virtual_labels : (H, W) int32 the segmenter's labels on it, -1 on holes.
    virtual_from_cam : Rigid3 pose of the virtual camera in the frame's camera coordinates.

    Examples
    --------
    >>> from crossdomain.segmenters.callable import CallableSegmenter
    >>> red = CallableSegmenter(lambda im: (im[..., 0] > 127).astype(np.int32), class_map=ClassMap(("bg", "red")))
    >>> cam = PinholeCamera(width=4, height=3, fx=4.0, fy=4.0, cx=1.5, cy=1.0)
    >>> color = np.zeros((3, 4, 3), np.uint8); color[:, :2, 0] = 255     # red left half
    >>> res = gpcp_label_cloud(RGBDFrame(color, np.ones((3, 4), np.float32), cam).to_cloud(), cam, red)
    >>> res.virtual_labels.tolist(), res.hole_fraction, res.virtual_from_cam.allclose(Rigid3.identity())
    ([[1, 1, 0, 0], [1, 1, 0, 0], [1, 1, 0, 0]], 0.0, True)
    """

    labels: np.ndarray
    confidence: np.ndarray
    virtual: VirtualImage
    virtual_labels: np.ndarray
    virtual_from_cam: Rigid3

    @property
    def hole_fraction(self) -> float:
        """Share of virtual-image pixels that stayed empty."""
        return float(self.virtual.holes.mean()) if self.virtual.holes.size else 0.0


def perturbation(config: GPCPConfig) -> Rigid3:
    """The random pose error of the config: ``Rz(a) Ry(b) Rx(c)`` with angles drawn from
    N(0, ``rotation_noise_deg``) and a translation from N(0, ``translation_noise_m``) per axis
    (seeded); the identity when both are 0.

    Examples
    --------
    >>> perturbation(GPCPConfig()).allclose(Rigid3.identity())
    True
    >>> p = perturbation(GPCPConfig(rotation_noise_deg=1.0, seed=3))
    >>> bool(0 < np.degrees(np.linalg.norm(p.rotvec())) < 5)
    True
    """
    rng = np.random.default_rng(config.seed)
    angles = np.deg2rad(rng.normal(0.0, config.rotation_noise_deg, 3)) if config.rotation_noise_deg else np.zeros(3)
    t = rng.normal(0.0, config.translation_noise_m, 3) if config.translation_noise_m else np.zeros(3)
    return Rigid3.from_euler_zyx(angles[0], angles[1], angles[2], translation=t)


def render_virtual_image(camera: PinholeCamera, virtual_from_cam: Rigid3, points_in_cam: np.ndarray,
                         colors: np.ndarray, *, radius_px: int = 1, occlusion_radius_px: int = 0,
                         inpaint_max_hole_px: int = 16, background: tuple[int, int, int] = (0, 0, 0)) -> VirtualImage:
    """Virtual image of coloured points: own nearest point per pixel, splat-filled and inpainted holes.

    Parameters
    ----------
    camera : the virtual camera's intrinsics.
    virtual_from_cam : Rigid3, the points' frame -> virtual camera.
    points_in_cam : (N, 3) float64 metres.
    colors : (N, 3) uint8 RGB.
    radius_px : splat half-width that fills empty pixels (0 = none).
    occlusion_radius_px : splat half-width of the z-buffer whose nearest point a pixel shows.
    inpaint_max_hole_px : remaining holes of at most this many pixels (4-connected) are inpainted.
    background : RGB of the holes left.

    Returns
    -------
    VirtualImage

    Examples
    --------
    >>> cam = PinholeCamera(width=3, height=1, fx=1.0, fy=1.0, cx=1.0, cy=0.0)
    >>> v = render_virtual_image(cam, Rigid3.identity(), np.array([[0.0, 0.0, 1.0]]), np.array([[9, 9, 9]], np.uint8),
    ...                          inpaint_max_hole_px=0)
    >>> v.index.tolist(), v.image[0, :, 0].tolist()
    ([[0, 0, 0]], [9, 9, 9])
    """
    import cv2

    from crossdomain.geometry import zbuffer

    colors = np.asarray(colors)
    if colors.ndim != 2 or colors.shape[1] != 3 or colors.shape[0] != np.shape(points_in_cam)[0]:
        raise ValidationError(f"colors: expected shape ({np.shape(points_in_cam)[0]}, 3), got {colors.shape}")
    index = zbuffer(camera, virtual_from_cam, points_in_cam, radius_px=occlusion_radius_px).index
    if radius_px > occlusion_radius_px:
        empty = index < 0
        if empty.any():
            index[empty] = zbuffer(camera, virtual_from_cam, points_in_cam, radius_px=radius_px).index[empty]
    hit = index >= 0
    image = np.empty((camera.height, camera.width, 3), np.uint8)
    image[:] = background
    image[hit] = colors[index[hit]]
    holes = ~hit
    inpainted = np.zeros_like(holes)
    if inpaint_max_hole_px > 0 and holes.any() and hit.any():
        n, comp, stats, _ = cv2.connectedComponentsWithStats(holes.astype(np.uint8), connectivity=4)
        small = np.zeros(n, bool)
        small[1:] = stats[1:, cv2.CC_STAT_AREA] <= inpaint_max_hole_px
        inpainted = small[comp] & holes
        if inpainted.any():
            image = cv2.inpaint(image, inpainted.astype(np.uint8), 3, cv2.INPAINT_TELEA)
            holes = holes & ~inpainted
    return VirtualImage(image=image, index=index, holes=holes, inpainted=inpainted)


def gpcp_label_cloud(cloud: PointCloud, camera: PinholeCamera, segmenter: Any, *, config: GPCPConfig = GPCPConfig(),
                     virtual_from_cam: Rigid3 | None = None) -> GPCPResult:
    """Label a cloud with ``colors`` through one (perturbed) virtual view.

    Parameters
    ----------
    cloud : points in the frame's camera coordinates (``RGBDFrame.to_cloud()``) with ``colors``.
    camera : the virtual camera's intrinsics (the real camera for the paper's setting).
    segmenter : anything with ``class_map`` and ``segment(image_rgb) -> Segmentation``.
    config : GPCPConfig.
    virtual_from_cam : viewpoint of the virtual camera (identity: the sensor's own); the
        config's random perturbation is applied on top of it.

    Returns
    -------
    GPCPResult

    Raises
    ------
    ValidationError
        A cloud without ``colors``, a segmenter label outside its class map.

    Examples
    --------
    Seen from the sensor itself, every point gets the segmenter's label at its own pixel:

    >>> cam = PinholeCamera(width=4, height=3, fx=4.0, fy=4.0, cx=1.5, cy=1.0)
    >>> color = np.zeros((3, 4, 3), np.uint8); color[:, :2, 0] = 255     # red left half
    >>> depth = np.ones((3, 4), np.float32); depth[2, 3] = 0              # one pixel without depth
    >>> cloud = RGBDFrame(color, depth, cam).to_cloud()
    >>> from crossdomain.segmenters.callable import segmenter_from_object
    >>> red = segmenter_from_object(lambda im: (im[..., 0] > 127).astype(np.int32),
    ...                             class_map=ClassMap(("background", "red")))
    >>> res = gpcp_label_cloud(cloud, cam, red)
    >>> res.labels.tolist()
    [1, 1, 0, 0, 1, 1, 0, 0, 1, 1, 0]
    >>> res.confidence.tolist() == [1.0] * 11
    True
    """
    from crossdomain.transfer.visibility import view_votes

    if not isinstance(cloud, PointCloud):
        raise ValidationError(f"cloud: expected a PointCloud, got {type(cloud).__name__}")
    if "colors" not in cloud.fields:
        raise ValidationError("cloud: needs a 'colors' field to render the virtual image")
    if not isinstance(camera, PinholeCamera):
        raise ValidationError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
    base = Rigid3.identity() if virtual_from_cam is None else virtual_from_cam
    if not isinstance(base, Rigid3):
        raise ValidationError(f"virtual_from_cam: expected a Rigid3, got {type(base).__name__}")
    pose = perturbation(config) @ base
    virtual = render_virtual_image(camera, pose, cloud.xyz, cloud.fields["colors"], radius_px=config.radius_px,
                                   occlusion_radius_px=config.occlusion_radius_px,
                                   inpaint_max_hole_px=config.inpaint_max_hole_px)
    seg = segmenter.segment(virtual.image)
    label_image = seg.label_image()
    n_classes = len(segmenter.class_map)
    if label_image.size and (label_image.max() >= n_classes or label_image.min() < -1):
        raise ValidationError(f"segmenter: labels {label_image.min()}..{label_image.max()} outside -1..{n_classes - 1}")
    label_image = np.where(virtual.holes, -1, label_image).astype(np.int32)
    votes = view_votes(camera, pose, cloud.xyz, label_image, seg.confidence_image(),
                       radius_px=config.occlusion_radius_px, abs_tol_m=config.abs_tol_m, rel_tol=config.rel_tol)
    labels = np.full(len(cloud), -1, np.int32)
    labels[votes.point_index] = votes.labels
    confidence = np.zeros(len(cloud), np.float32)
    confidence[votes.point_index] = np.where(votes.labels >= 0, votes.weights, 0.0)
    return GPCPResult(labels=labels, confidence=confidence, virtual=virtual, virtual_labels=label_image,
                      virtual_from_cam=pose)


@dataclass(eq=False)
class FrameLabels:
    """GPCP on one RGB-D frame.

    Attributes
    ----------
    cloud : the frame's valid pixels as points (camera frame) with ``colors``, ``row``,
        ``col``, ``labels`` and ``confidence``.
    result : the GPCPResult.
    report : see :func:`label_frame`.
    real_labels : (H, W) int32 the segmenter's labels on the real photo (None without report).

    Examples
    --------
    >>> from crossdomain.segmenters.callable import CallableSegmenter
    >>> color = np.zeros((3, 4, 3), np.uint8); color[:, :2, 0] = 255     # red left half
    >>> camera = PinholeCamera(width=4, height=3, fx=4.0, fy=4.0, cx=1.5, cy=1.0)
    >>> frame = RGBDFrame(color, np.ones((3, 4), np.float32), camera)
    >>> red = CallableSegmenter(lambda im: (im[..., 0] > 127).astype(np.int32), class_map=ClassMap(("bg", "red")))
    >>> out = label_frame(frame, red)
    >>> sorted(out.cloud.fields), out.cloud.fields["labels"][:4].tolist(), out.real_labels[0].tolist()
    (['col', 'colors', 'confidence', 'labels', 'row'], [1, 1, 0, 0], [1, 1, 0, 0])
    """

    cloud: PointCloud
    result: GPCPResult
    report: dict
    real_labels: np.ndarray | None = None


def label_frame(frame: RGBDFrame, segmenter: Any, *, config: GPCPConfig = GPCPConfig(),
                virtual_from_cam: Rigid3 | None = None, agreement: bool = True) -> FrameLabels:
    """GPCP on one RGB-D frame, with the report of how much the virtual view degrades the 2D result.

    Parameters
    ----------
    frame : a registered RGBDFrame (colour pixel (r, c) sees depth pixel (r, c)).
    segmenter : anything with ``class_map`` and ``segment(image_rgb)``.
    config : GPCPConfig.
    virtual_from_cam : viewpoint of the virtual camera (see :func:`gpcp_label_cloud`).
    agreement : also segment the real photo and compare (runs the segmenter twice).

    Returns
    -------
    FrameLabels whose ``report`` holds ``points``, ``labelled`` (share of points with a label),
    ``hole_fraction`` and ``inpainted_fraction`` of the virtual image, ``rotation_deg`` and
    ``translation_m`` of the virtual camera against the real one, and with ``agreement``:
    ``agreement`` (share of the points labelled by both whose virtual-view label equals the
    real photo's label at the point's pixel; NaN when none is), ``compared`` (that count) and
    ``agreement_all`` (the same matches over every point the real photo labels, so points the
    virtual view loses, outside its image or hidden, count as disagreeing).

    Raises
    ------
    ValidationError
        A frame whose colours are not registered to its depth (raw NYU).

    Examples
    --------
    A virtual camera turned by a random rotation (2 degrees standard deviation per angle):

    >>> cam = PinholeCamera(width=4, height=3, fx=4.0, fy=4.0, cx=1.5, cy=1.0)
    >>> depth = np.ones((3, 4), np.float32); depth[2, 3] = 0              # one pixel without depth
    >>> color = np.zeros((3, 4, 3), np.uint8); color[:, :2, 0] = 255     # red left half
    >>> from crossdomain.segmenters.callable import CallableSegmenter
    >>> red = CallableSegmenter(lambda im: (im[..., 0] > 127).astype(np.int32),
    ...                         class_map=ClassMap(("background", "red")))
    >>> out = label_frame(RGBDFrame(color, depth, cam), red, config=GPCPConfig(rotation_noise_deg=2.0, seed=1))
    >>> r = out.report
    >>> r["points"], r["labelled"], round(r["rotation_deg"], 2), r["agreement"], r["compared"]
    (11, 1.0, 1.9, 1.0, 11)
    """
    if not isinstance(frame, RGBDFrame):
        raise ValidationError(f"frame: expected an RGBDFrame, got {type(frame).__name__}")
    if not frame.registered:
        raise ValidationError("frame: colour and depth are not registered (raw NYU); GPCP needs a colour per point")
    cloud = frame.to_cloud()
    res = gpcp_label_cloud(cloud, frame.camera, segmenter, config=config, virtual_from_cam=virtual_from_cam)
    n = len(cloud)
    report: dict = {
        "points": n,
        "labelled": float((res.labels >= 0).mean()) if n else 0.0,
        "hole_fraction": res.hole_fraction,
        "inpainted_fraction": float(res.virtual.inpainted.mean()),
        "rotation_deg": float(np.degrees(np.linalg.norm(res.virtual_from_cam.rotvec()))),
        "translation_m": float(np.linalg.norm(res.virtual_from_cam.translation)),
    }
    real = None
    if agreement:
        real = segmenter.segment(frame.color).label_image().astype(np.int32)
        real_at_points = real[cloud.fields["row"], cloud.fields["col"]]
        both = (res.labels >= 0) & (real_at_points >= 0)
        same = res.labels[both] == real_at_points[both]
        report["compared"] = int(both.sum())
        report["agreement"] = float(same.mean()) if both.any() else float("nan")
        has_real = int((real_at_points >= 0).sum())
        report["agreement_all"] = float(same.sum() / has_real) if has_real else float("nan")
    cloud.set_field("labels", res.labels)
    cloud.set_field("confidence", res.confidence)
    return FrameLabels(cloud=cloud, result=res, report=report, real_labels=real)

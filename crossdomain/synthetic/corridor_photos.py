"""Photos of the synthetic corridor (:mod:`crossdomain.synthetic.corridor`), with ground-truth masks.

The disaster-site robot carries cameras next to its lidar. Here a pinhole camera stands at a
scan's pose (its height, on the path) and looks along headings relative to the path; one ray per
pixel is cast against the corridor's boxes (so image, mask and lidar agree exactly), the hit
face is shaded (Lambert, one light down the corridor plus ambient) over a per-class albedo with
a texture and pixel noise. Rays that leave the scene are black and masked -1.

The views are :class:`~crossdomain.synthetic.bridge.SyntheticView` objects, so label transfer,
the segmenters and the demo's tooling take them as they take the bridge's.
"""

from __future__ import annotations

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.rigid import Rigid3
from crossdomain.synthetic.bridge import SyntheticView
from crossdomain.synthetic.corridor import Box, ScanSequence

#: Base albedo (RGB, 0..1) of the eight corridor classes, in :data:`CORRIDOR_CLASSES` order.
CORRIDOR_ALBEDO = np.array([
    [0.45, 0.33, 0.22],  # clutter: rubble
    [0.38, 0.37, 0.35],  # ground: concrete floor
    [0.80, 0.78, 0.70],  # wall: plaster
    [0.55, 0.56, 0.60],  # beam: concrete
    [0.30, 0.35, 0.45],  # girder: steel
    [0.66, 0.66, 0.64],  # slab: ceiling
    [0.62, 0.52, 0.42],  # column: brick-faced
    [0.42, 0.22, 0.12],  # door: wood
])


def cast_boxes(eye: np.ndarray, rays: np.ndarray, boxes: list[Box]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest box hit of rays from ``eye``: distance parameter t (R,) (inf: none), label (R,)
    (-1: none) and the hit face's outward normal (R, 3).

    Examples
    --------
    >>> t, lab, n = cast_boxes(np.zeros(3), np.array([[1.0, 0, 0], [-1.0, 0, 0]]), [Box((2, -1, -1), (3, 1, 1), 5, 1)])
    >>> t.tolist(), lab.tolist(), n[0].tolist()
    ([2.0, inf], [5, -1], [-1.0, 0.0, 0.0])
    """
    R = len(rays)
    with np.errstate(divide="ignore"):
        inv = 1.0 / np.where(rays == 0, 1e-300, rays)
    t = np.full(R, np.inf)
    label = np.full(R, -1, np.int32)
    normal = np.zeros((R, 3))
    rows = np.arange(R)
    for b in boxes:
        t1, t2 = (np.asarray(b.lo) - eye) * inv, (np.asarray(b.hi) - eye) * inv
        near, far = np.minimum(t1, t2), np.maximum(t1, t2)
        axis = np.argmax(near, axis=1)
        t_in = near[rows, axis]
        hit = (t_in <= far.min(axis=1)) & (t_in > 0) & (t_in < t)
        if not hit.any():
            continue
        t[hit], label[hit] = t_in[hit], b.label
        normal[hit] = 0.0
        normal[hit, axis[hit]] = -np.sign(rays[hit, axis[hit]])
    return t, label, normal


def corridor_photos(sequence: ScanSequence, *, scan_indices: list[int] | None = None,
                    headings_deg: tuple[float, ...] = (0.0, 70.0, 180.0, -70.0), camera: PinholeCamera | None = None,
                    color_noise: float = 6.0, seed: int = 0) -> list[SyntheticView]:
    """Render photos from scan poses of a corridor sequence.

    Parameters
    ----------
    sequence : a :func:`~crossdomain.synthetic.corridor.corridor_sequence` (its boxes and poses).
    scan_indices : the scans whose poses carry the camera (all when None).
    headings_deg : viewing directions relative to the scan's heading, about z (level camera).
    camera : the pinhole camera (320 x 240, 200 px focal length when None).
    color_noise : standard deviation of the pixel noise, 0..255 units.
    seed : texture and noise.

    Returns
    -------
    list of SyntheticView, named ``scanNNN_hDDD``; ``scan_index`` is the scan's index.

    Examples
    --------
    >>> from crossdomain.synthetic.corridor import corridor_sequence
    >>> seq = corridor_sequence(n_scans=1, azimuth_step_deg=10.0)
    >>> cam = PinholeCamera(width=16, height=12, fx=10.0, fy=10.0, cx=7.5, cy=5.5)
    >>> v = corridor_photos(seq, camera=cam, headings_deg=(0.0,))[0]
    >>> v.name, v.image.shape, sorted(set(v.mask.ravel().tolist())) [:3]
    ('scan000_h000', (12, 16, 3), [-1, 0, 1])
    """
    camera = camera or PinholeCamera(width=320, height=240, fx=200.0, fy=200.0, cx=159.5, cy=119.5)
    rng = np.random.default_rng(seed)
    h, w = camera.height, camera.width
    rows, cols = np.mgrid[0:h, 0:w]
    pixels = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(np.float64)
    rays_cam = camera.unproject(pixels, np.ones(h * w))
    # camera axes (x right, y down, z forward) -> a level body frame looking along +x with z up
    body_from_cam = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    light = np.array([0.6, 0.3, 0.75])
    light /= np.linalg.norm(light)
    views = []
    for i in range(len(sequence)) if scan_indices is None else scan_indices:
        pose = sequence.world_from_scan[i]
        eye = pose.translation
        scan_yaw = float(np.arctan2(pose.rotation[1, 0], pose.rotation[0, 0]))
        for hd in headings_deg:
            yaw = scan_yaw + np.radians(hd)
            c, s = np.cos(yaw), np.sin(yaw)
            world_from_body = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            rot = world_from_body @ body_from_cam  # world_from_cam rotation
            t, label, normal = cast_boxes(eye, rays_cam @ rot.T, sequence.boxes)
            hit = np.isfinite(t)
            points = eye + np.where(hit, t, 0.0)[:, None] * (rays_cam @ rot.T)
            grain = rng.normal(0.0, 1.0, h * w)
            pattern = 0.05 * np.sin(3.0 * points[:, 0]) * np.cos(2.0 * points[:, 1] + points[:, 2])
            albedo = CORRIDOR_ALBEDO[np.clip(label, 0, None)] * (1.0 + 0.08 * grain + pattern)[:, None]
            shade = 0.5 + 0.5 * np.abs(normal @ light)
            rgb = albedo * shade[:, None] * 255.0 + rng.normal(0.0, color_noise, (h * w, 3))
            rgb[~hit] = 0.0
            image = np.clip(np.rint(rgb), 0, 255).astype(np.uint8).reshape(h, w, 3)
            mask = np.where(hit, label, -1).astype(np.int32).reshape(h, w)
            cam_from_world = Rigid3(rot.T, -rot.T @ eye)
            views.append(SyntheticView(f"scan{i:03d}_h{int(hd) % 360:03d}", camera, cam_from_world, image, mask, i))
    return views

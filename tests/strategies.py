"""Hypothesis strategies for random camera scenes: cameras, poses, points.

``scenes()`` draws a small camera (pinhole with or without OpenCV distortion, or orthographic),
a ``cam_from_world`` pose and points around its view: most in front and inside the image, some
behind the camera, some outside the field of view, some far off-axis (where a distortion
polynomial folds back), with exact duplicates so that depth ties occur. Points are generated in
the camera frame and moved to the world frame by the inverse pose.

    from tests.strategies import scenes

    @given(scenes())
    def test_something(scene):
        zbuffer(scene.camera, scene.cam_from_world, scene.points_in_world)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from crossdomain.core.camera import OrthographicCamera, PinholeCamera
from crossdomain.core.rigid import Rigid3


@dataclass(frozen=True)
class Scene:
    """One random view: camera, pose and (N, 3) float64 world points."""

    camera: PinholeCamera | OrthographicCamera
    cam_from_world: Rigid3
    points_in_world: np.ndarray


@st.composite
def distortions(draw) -> tuple[float, ...] | None:
    """None, or 4, 5 or 8 OpenCV coefficients of a plausible (possibly strong) lens."""
    kind = draw(st.sampled_from(["none", "k1k2p1p2", "k1k2p1p2k3", "rational"]))
    if kind == "none":
        return None
    k = draw(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.2, 0.2), st.floats(-0.01, 0.01), st.floats(-0.01, 0.01),
                       st.floats(-0.1, 0.1), st.floats(-0.2, 0.2), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)))
    return {"k1k2p1p2": k[:4], "k1k2p1p2k3": k[:5], "rational": k}[kind]


@st.composite
def cameras(draw, *, max_size: int = 24, distortion: bool = True, orthographic: bool = True):
    """A PinholeCamera (principal point anywhere near the image, optional distortion) or an
    OrthographicCamera, at most ``max_size`` pixels on a side."""
    width = draw(st.integers(1, max_size))
    height = draw(st.integers(1, max_size))
    cx = draw(st.floats(-1.0, width + 0.0))
    cy = draw(st.floats(-1.0, height + 0.0))
    if orthographic and draw(st.integers(0, 4)) == 0:
        return OrthographicCamera(width=width, height=height, m_per_px=draw(st.floats(0.05, 1.0)), cx=cx, cy=cy)
    fx = draw(st.floats(0.5, 3.0)) * max(width, height)
    fy = fx * draw(st.floats(0.8, 1.25))
    return PinholeCamera(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy,
                         distortion=draw(distortions()) if distortion else None)


@st.composite
def poses(draw, *, max_translation_m: float = 10.0) -> Rigid3:
    """A ``cam_from_world`` with a uniformly random rotation (unit quaternion)."""
    q = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0)] * 4)))
    if np.linalg.norm(q) < 1e-3:
        q = np.array([1.0, 0.0, 0.0, 0.0])
    t = draw(st.tuples(*[st.floats(-max_translation_m, max_translation_m)] * 3))
    return Rigid3.from_quaternion(q / np.linalg.norm(q), translation=t)


def points_in_camera(camera, rng: np.random.Generator, n: int, *, duplicates: int = 0) -> np.ndarray:
    """(n + duplicates, 3) camera-frame points: 70 % through the image at depths 0.5..10 m,
    10 % behind the camera, 10 % outside the field of view, 10 % far off-axis; then
    ``duplicates`` exact copies of random earlier rows."""
    u = rng.uniform(-1.5, camera.width + 0.5, n)
    v = rng.uniform(-1.5, camera.height + 0.5, n)
    z = rng.uniform(0.5, 10.0, n)
    kind = rng.choice(4, size=n, p=[0.7, 0.1, 0.1, 0.1])
    if isinstance(camera, OrthographicCamera):
        x, y = (u - camera.cx) * camera.m_per_px, (v - camera.cy) * camera.m_per_px
        x[kind >= 2] *= rng.uniform(2, 50, (kind >= 2).sum())
    else:
        x, y = (u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z
        x[kind == 2] *= rng.uniform(2, 4, (kind == 2).sum())
        far = kind == 3
        x[far], y[far] = rng.normal(0, 30, far.sum()) * z[far], rng.normal(0, 30, far.sum()) * z[far]
    z[kind == 1] *= -rng.uniform(0.0, 1.0, (kind == 1).sum())
    p = np.stack([x, y, z], axis=1)
    if duplicates and n:
        p = np.concatenate([p, p[rng.integers(0, n, duplicates)]])
    return p


@st.composite
def scenes(draw, *, max_points: int = 120, max_size: int = 24, distortion: bool = True,
           orthographic: bool = True) -> Scene:
    """A random :class:`Scene` (see the module docstring); N may be 0."""
    camera = draw(cameras(max_size=max_size, distortion=distortion, orthographic=orthographic))
    cam_from_world = draw(poses())
    n = draw(st.integers(0, max_points))
    duplicates = draw(st.integers(0, n // 4))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    points_in_cam = points_in_camera(camera, rng, n, duplicates=duplicates)
    return Scene(camera, cam_from_world, cam_from_world.inverse().apply(points_in_cam))

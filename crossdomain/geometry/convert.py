"""Converters between crossdomain's cameras and poses and those of COLMAP, Open3D, OpenGL / NeRF,
projection matrices (KITTI) and Redwood ``.log`` trajectories.

Ours: OpenCV camera frame (x right, y down, z forward), the centre of the top-left pixel at
(0, 0), poses as ``cam_from_world`` :class:`~crossdomain.core.rigid.Rigid3`. The differences, each
handled at its boundary here:

- COLMAP puts the centre of the top-left pixel at (0.5, 0.5): ``cx_ours = cx_colmap - 0.5``.
  Its ``Rigid3d`` is ``cam_from_world`` as ours; pycolmap's ``Rotation3d.quat`` is (x, y, z, w),
  COLMAP's ``images.txt`` (and :meth:`Rigid3.from_quaternion`) is (w, x, y, z).
- Open3D's ``PinholeCameraIntrinsic`` uses our pixel convention (no shift) and has no distortion;
  its 4x4 "extrinsic" is ``cam_from_world``.
- OpenGL / NeRF camera axes are x right, y up, z backward, and ``transforms.json`` stores
  camera-to-world (``world_from_glcam``).
- A 3x4 projection matrix ``P = K [R | t]`` (KITTI's ``P2``) has a camera and a pose inside.
- Redwood / Open3D ``.log`` trajectories hold one camera-to-world 4x4 per frame.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_array, positive_int

__all__ = [
    "COLMAP_MODELS", "COLMAP_PIXEL_OFFSET", "LogFrame", "camera_from_colmap", "camera_from_colmap_params",
    "camera_from_open3d", "camera_from_projection", "camera_to_colmap", "camera_to_colmap_params",
    "camera_to_open3d", "format_trajectory_log", "from_opengl_pose", "parse_trajectory_log",
    "read_trajectory_log", "rigid_from_colmap", "rigid_from_open3d_extrinsic", "rigid_to_colmap",
    "rigid_to_open3d_extrinsic", "to_opengl_pose",
]

#: COLMAP pixel coordinates minus ours: COLMAP's top-left pixel centre is (0.5, 0.5), ours (0, 0).
COLMAP_PIXEL_OFFSET = 0.5

#: COLMAP camera models this module converts, with their parameter order (COLMAP's names).
COLMAP_MODELS: dict[str, tuple[str, ...]] = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "FULL_OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
}

# Distortion slots (OpenCV order k1 k2 p1 p2 k3 k4 k5 k6) each model can hold.
_MODEL_DISTORTION_SLOTS = {
    "SIMPLE_PINHOLE": (), "PINHOLE": (), "SIMPLE_RADIAL": (0,), "RADIAL": (0, 1),
    "OPENCV": (0, 1, 2, 3), "FULL_OPENCV": tuple(range(8)),
}


# COLMAP -------------------------------------------------------------------------------------
def _model_name(model: Any) -> str:
    name = getattr(model, "name", model)
    if not isinstance(name, str):
        raise ValidationError(f"model: expected a COLMAP model name such as 'OPENCV', got {model!r}")
    if name not in COLMAP_MODELS:
        raise UnsupportedFormatError(
            f"COLMAP camera model {name!r}: not supported; expected one of {sorted(COLMAP_MODELS)}")
    return name


def camera_from_colmap_params(model: Any, width: int, height: int, params: Any) -> PinholeCamera:
    """A COLMAP camera given as model name, size and parameter vector -> :class:`PinholeCamera`.

    Parameters
    ----------
    model : COLMAP model name (``"OPENCV"``) or a ``pycolmap.CameraModelId``; see
        :data:`COLMAP_MODELS` for the ones handled and their parameter order.
    width, height : image size in pixels.
    params : COLMAP's parameter vector, principal point in COLMAP's convention (top-left pixel
        centre at (0.5, 0.5)); moved to ours by subtracting :data:`COLMAP_PIXEL_OFFSET`.

    Raises
    ------
    UnsupportedFormatError
        A model not in :data:`COLMAP_MODELS` (the fisheye and thin-prism models, ...).
    ValidationError
        A parameter vector of the wrong length, or invalid values.

    Examples
    --------
    >>> cam = camera_from_colmap_params("SIMPLE_RADIAL", 640, 480, [500.0, 320.0, 240.0, -0.1])
    >>> cam.fx, cam.fy, cam.cx, cam.cy, cam.distortion
    (500.0, 500.0, 319.5, 239.5, (-0.1, 0.0, 0.0, 0.0))
    >>> camera_from_colmap_params("OPENCV_FISHEYE", 640, 480, [1, 1, 1, 1, 0, 0, 0, 0])
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: COLMAP camera model 'OPENCV_FISHEYE': not supported; expected one of ['FULL_OPENCV', 'OPENCV', 'PINHOLE', 'RADIAL', 'SIMPLE_PINHOLE', 'SIMPLE_RADIAL']
    """
    name = _model_name(model)
    names = COLMAP_MODELS[name]
    p = as_array(params, name="params", shape=(None,))
    if p.size != len(names):
        raise ValidationError(f"params: COLMAP model {name} expects {len(names)} parameters "
                              f"({', '.join(names)}), got {p.size}")
    if names[0] == "f":
        fx = fy = p[0]
        rest = p[3:]
        cx, cy = p[1], p[2]
    else:
        fx, fy, cx, cy = p[:4]
        rest = p[4:]
    distortion = np.zeros(8)
    distortion[list(_MODEL_DISTORTION_SLOTS[name])] = rest
    return PinholeCamera(width=width, height=height, fx=fx, fy=fy, cx=cx - COLMAP_PIXEL_OFFSET,
                         cy=cy - COLMAP_PIXEL_OFFSET,
                         distortion=distortion[:8] if distortion[4:].any() else distortion[:4])


def _smallest_model(camera: PinholeCamera) -> str:
    d = camera.distortion_array
    if not d.any():
        return "PINHOLE"
    if not d[4:].any():
        return "OPENCV"
    return "FULL_OPENCV"


def camera_to_colmap_params(camera: PinholeCamera, *, model: str | None = None) -> tuple[str, int, int, np.ndarray]:
    """:class:`PinholeCamera` -> (COLMAP model name, width, height, params (K,) float64).

    ``model=None`` picks PINHOLE without distortion, OPENCV for k1 k2 p1 p2, FULL_OPENCV when
    k3..k6 are used. A named model must hold the camera exactly (SIMPLE_* need fx == fy, and
    the distortion must fit the model's coefficients), else ``ValidationError``.

    Examples
    --------
    >>> cam = PinholeCamera(width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5)
    >>> name, w, h, params = camera_to_colmap_params(cam, model="SIMPLE_PINHOLE")
    >>> name, params.tolist()
    ('SIMPLE_PINHOLE', [500.0, 320.0, 240.0])
    """
    if not isinstance(camera, PinholeCamera):
        raise ValidationError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
    name = _smallest_model(camera) if model is None else _model_name(model)
    names = COLMAP_MODELS[name]
    d = np.zeros(8)
    d[:camera.distortion_array.size] = camera.distortion_array
    slots = list(_MODEL_DISTORTION_SLOTS[name])
    unused = np.ones(8, bool)
    unused[slots] = False
    if d[unused].any():
        raise ValidationError(
            f"model: COLMAP {name} cannot hold distortion {list(camera.distortion or ())} "
            f"(it has {', '.join(names[3 if names[0] == 'f' else 4:]) or 'no coefficients'})")
    cx, cy = camera.cx + COLMAP_PIXEL_OFFSET, camera.cy + COLMAP_PIXEL_OFFSET
    if names[0] == "f":
        if camera.fx != camera.fy:
            raise ValidationError(f"model: COLMAP {name} has one focal length, the camera has "
                                  f"fx={camera.fx} and fy={camera.fy}")
        head = [camera.fx, cx, cy]
    else:
        head = [camera.fx, camera.fy, cx, cy]
    return name, camera.width, camera.height, np.array(head + d[slots].tolist())


def camera_from_colmap(camera: Any) -> PinholeCamera:
    """A ``pycolmap.Camera`` -> :class:`PinholeCamera` (principal point moved by -0.5 px).

    Examples
    --------
    >>> import pycolmap
    >>> cc = pycolmap.Camera(model="PINHOLE", width=64, height=48, params=[50.0, 51.0, 32.0, 24.0])
    >>> camera_from_colmap(cc)
    PinholeCamera(width=64, height=48, fx=50.0, fy=51.0, cx=31.5, cy=23.5, distortion=None)
    """
    for attr in ("model", "width", "height", "params"):
        if not hasattr(camera, attr):
            raise ValidationError(f"camera: expected a pycolmap.Camera, got {type(camera).__name__} without .{attr}")
    return camera_from_colmap_params(camera.model, camera.width, camera.height, np.asarray(camera.params))


def camera_to_colmap(camera: PinholeCamera, *, model: str | None = None, camera_id: int = 1) -> Any:
    """:class:`PinholeCamera` -> ``pycolmap.Camera`` (principal point moved by +0.5 px).

    ``model`` as in :func:`camera_to_colmap_params`.

    Examples
    --------
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=51.0, cx=31.5, cy=23.5)
    >>> cc = camera_to_colmap(cam)
    >>> cc.model.name, cc.params.tolist(), cc.camera_id
    ('PINHOLE', [50.0, 51.0, 32.0, 24.0], 1)
    """
    import pycolmap

    name, width, height, params = camera_to_colmap_params(camera, model=model)
    return pycolmap.Camera(model=name, width=width, height=height, params=params,
                           camera_id=positive_int(camera_id, name="camera_id"))


def rigid_from_colmap(rigid3d: Any) -> Rigid3:
    """A ``pycolmap.Rigid3d`` (e.g. ``image.cam_from_world()``) -> :class:`Rigid3`, same frames.

    Read through the rotation matrix, so the quaternion order question does not arise; for the
    record, ``rigid3d.rotation.quat`` is (x, y, z, w) and ``Rigid3.from_quaternion`` takes
    ``np.roll(quat, 1)``.

    Examples
    --------
    >>> import pycolmap
    >>> rigid3d = pycolmap.Rigid3d(pycolmap.Rotation3d(np.eye(3)), np.array([1.0, 2.0, 3.0]))
    >>> rigid_from_colmap(rigid3d)
    Rigid3(rotvec=[0.0, 0.0, 0.0], translation=[1.0, 2.0, 3.0])
    """
    if not hasattr(rigid3d, "matrix"):
        raise ValidationError(f"rigid3d: expected a pycolmap.Rigid3d, got {type(rigid3d).__name__}")
    return Rigid3.from_matrix(np.asarray(rigid3d.matrix()), name="rigid3d")


def rigid_to_colmap(rigid: Rigid3) -> Any:
    """:class:`Rigid3` -> ``pycolmap.Rigid3d`` with the same frames (``cam_from_world`` stays so).

    Examples
    --------
    >>> rigid3d = rigid_to_colmap(Rigid3(np.eye(3), np.array([1.0, 2.0, 3.0])))
    >>> rigid3d.rotation.quat.tolist(), np.asarray(rigid3d.translation).tolist()   # quat is (x, y, z, w)
    ([0.0, 0.0, 0.0, 1.0], [1.0, 2.0, 3.0])
    """
    import pycolmap

    if not isinstance(rigid, Rigid3):
        raise ValidationError(f"rigid: expected a Rigid3, got {type(rigid).__name__}")
    return pycolmap.Rigid3d(pycolmap.Rotation3d(np.array(rigid.rotation)), np.array(rigid.translation))


# Open3D -------------------------------------------------------------------------------------
def camera_from_open3d(intrinsic: Any) -> PinholeCamera:
    """An ``open3d.camera.PinholeCameraIntrinsic`` -> :class:`PinholeCamera` (same pixel convention).

    Open3D's depth unprojection computes ``x = (u - cx) z / fx`` at integer pixel indices, so its
    principal point is already in our convention.

    Examples
    --------
    >>> import open3d as o3d
    >>> camera_from_open3d(o3d.camera.PinholeCameraIntrinsic(640, 480, 525.0, 525.0, 319.5, 239.5))
    PinholeCamera(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5, distortion=None)
    """
    for attr in ("width", "height", "intrinsic_matrix"):
        if not hasattr(intrinsic, attr):
            raise ValidationError(
                f"intrinsic: expected an open3d.camera.PinholeCameraIntrinsic, got {type(intrinsic).__name__}")
    return PinholeCamera.from_K(np.asarray(intrinsic.intrinsic_matrix), int(intrinsic.width), int(intrinsic.height))


def camera_to_open3d(camera: PinholeCamera) -> Any:
    """:class:`PinholeCamera` -> ``open3d.camera.PinholeCameraIntrinsic``.

    Raises ``ValidationError`` for a camera with distortion: Open3D's pinhole model has none
    (undistort the images first, e.g. with ``cv2.undistort``).

    Examples
    --------
    >>> intrinsic = camera_to_open3d(PinholeCamera(width=64, height=48, fx=50.0, fy=51.0, cx=31.5, cy=23.5))
    >>> intrinsic.width, intrinsic.height, intrinsic.get_principal_point()
    (64, 48, (31.5, 23.5))
    """
    import open3d as o3d

    if not isinstance(camera, PinholeCamera):
        raise ValidationError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
    if camera.distortion is not None:
        raise ValidationError(
            f"camera: Open3D's PinholeCameraIntrinsic has no distortion, the camera has {list(camera.distortion)}; "
            "undistort the images first")
    return o3d.camera.PinholeCameraIntrinsic(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)


def rigid_from_open3d_extrinsic(extrinsic: Any) -> Rigid3:
    """Open3D's 4x4 ``extrinsic`` (``PinholeCameraParameters.extrinsic``, the ``extrinsic``
    argument of ``create_from_depth_image``) -> ``cam_from_world``. It is the same matrix.

    Examples
    --------
    >>> extrinsic = np.eye(4); extrinsic[:3, 3] = [1.0, 2.0, 3.0]
    >>> rigid_from_open3d_extrinsic(extrinsic)
    Rigid3(rotvec=[0.0, 0.0, 0.0], translation=[1.0, 2.0, 3.0])
    """
    return Rigid3.from_matrix(extrinsic, name="extrinsic")


def rigid_to_open3d_extrinsic(cam_from_world: Rigid3) -> np.ndarray:
    """``cam_from_world`` -> Open3D's (4, 4) float64 ``extrinsic``.

    Examples
    --------
    >>> rigid_to_open3d_extrinsic(Rigid3(np.eye(3), np.array([1.0, 2.0, 3.0])))[:3, 3].tolist()
    [1.0, 2.0, 3.0]
    """
    if not isinstance(cam_from_world, Rigid3):
        raise ValidationError(f"cam_from_world: expected a Rigid3, got {type(cam_from_world).__name__}")
    return cam_from_world.matrix()


# OpenGL / NeRF ------------------------------------------------------------------------------
#: Axis flip between the OpenGL camera (x right, y up, z backward) and ours (y down, z forward).
_GL_FROM_CV = Rigid3(np.diag([1.0, -1.0, -1.0]), np.zeros(3))


def from_opengl_pose(world_from_glcam: Any) -> Rigid3:
    """An OpenGL / NeRF camera-to-world pose -> our ``cam_from_world``.

    Parameters
    ----------
    world_from_glcam : (4, 4) or (3, 4) matrix, or Rigid3: NeRF's ``transform_matrix``, Blender's
        ``matrix_world``; camera axes x right, y up, z backward (the camera looks along -z).

    Examples
    --------
    >>> glcam = np.eye(4); glcam[2, 3] = 5.0       # at z = 5, looking down -z at the origin
    >>> cam_from_world = from_opengl_pose(glcam)
    >>> cam_from_world.apply([[0.0, 1.0, 0.0]]).tolist()   # world up is image up (-y), 5 m ahead
    [[0.0, -1.0, 5.0]]
    """
    w = world_from_glcam if isinstance(world_from_glcam, Rigid3) else \
        Rigid3.from_matrix(world_from_glcam, name="world_from_glcam")
    return (w @ _GL_FROM_CV).inverse()


def to_opengl_pose(cam_from_world: Rigid3) -> np.ndarray:
    """Our ``cam_from_world`` -> (4, 4) float64 OpenGL / NeRF camera-to-world ``world_from_glcam``.

    Examples
    --------
    >>> cam_from_world = Rigid3(np.eye(3), np.array([0.0, 0.0, 5.0]))   # 5 m in front of the camera
    >>> world_from_glcam = to_opengl_pose(cam_from_world)
    >>> np.diag(world_from_glcam).tolist(), world_from_glcam[:3, 3].tolist()
    ([1.0, -1.0, -1.0, 1.0], [0.0, 0.0, -5.0])
    >>> np.allclose(from_opengl_pose(world_from_glcam).matrix(), cam_from_world.matrix())
    True
    """
    if not isinstance(cam_from_world, Rigid3):
        raise ValidationError(f"cam_from_world: expected a Rigid3, got {type(cam_from_world).__name__}")
    return (cam_from_world.inverse() @ _GL_FROM_CV.inverse()).matrix()


# projection matrices (KITTI) ----------------------------------------------------------------
def camera_from_projection(projection: Any, *, width: int, height: int,
                           name: str = "projection") -> tuple[PinholeCamera, Rigid3]:
    """A projection matrix ``P = K [R | t]`` -> (camera, ``cam_from_ref``).

    ``ref`` is the frame that ``P`` maps from. KITTI's ``P2`` maps the *rectified camera-0*
    frame into image 2 and has a non-zero 4th column: camera 2 sits beside camera 0 (the stereo
    baseline), and ``t = K^-1 P[:, 3]`` (about 6 cm along x for KITTI's left colour camera) is
    that offset. Dropping the 4th column and using ``K`` alone shifts image 2 by ~43 px.

    Parameters
    ----------
    projection : (3, 4), or (4, 4) with last row [0, 0, 0, 1] (mmdetection3d's ``cam2img``).
    width, height : image size in pixels.
    name : argument name for error messages.

    Returns
    -------
    camera : PinholeCamera with ``K`` normalised to ``K[2, 2] = 1`` and positive focal lengths.
    cam_from_ref : Rigid3 ``[R | t]``.

    Raises
    ------
    ValidationError
        Wrong shape, NaN, a rank-deficient ``P[:, :3]`` or a skewed ``K`` (skew > 1e-6 fx).

    Examples
    --------
    >>> P2 = [[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791],
    ...       [0.0, 0.0, 1.0, 0.002745884]]
    >>> cam, cam2_from_rect = camera_from_projection(P2, width=1242, height=375)
    >>> cam.fx, cam.cx, np.round(cam2_from_rect.translation, 6).tolist()
    (721.5377, 609.5593, [0.059849, -0.000358, 0.002746])
    """
    import scipy.linalg

    p = np.asarray(projection, dtype=np.float64)
    if p.shape == (4, 4):
        if not np.allclose(p[3], [0, 0, 0, 1], rtol=0, atol=1e-9):
            raise ValidationError(f"{name}: a 4x4 projection needs last row [0, 0, 0, 1], got {p[3].tolist()}")
        p = p[:3]
    if p.shape != (3, 4):
        raise ValidationError(f"{name}: expected shape (3, 4) or (4, 4), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValidationError(f"{name}: contains NaN or inf")
    m = p[:, :3]
    if abs(np.linalg.det(m)) < 1e-12 * max(np.abs(m).max(), 1e-300) ** 3:
        raise ValidationError(f"{name}: the left 3x3 block is singular, not K R")
    if np.linalg.det(m) < 0:
        p = -p  # P and -P project alike; pick the sign with a proper rotation
        m = p[:, :3]
    k, r = scipy.linalg.rq(m)
    signs = np.sign(np.diag(k))
    k, r = k * signs, signs[:, None] * r  # K S S R with S = diag(signs), S S = I
    t = np.linalg.solve(k, p[:, 3])  # P = K [R | t] before K is normalised
    k = k / k[2, 2]
    if abs(k[0, 1]) > 1e-6 * k[0, 0]:
        raise ValidationError(f"{name}: K has skew {k[0, 1]:g}, PinholeCamera has none")
    camera = PinholeCamera(width=width, height=height, fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2])
    return camera, Rigid3.from_matrix(np.column_stack([r, t]), name=name)


# Redwood / Open3D .log trajectories ---------------------------------------------------------
@dataclass(frozen=True)
class LogFrame:
    """One frame of a ``.log`` trajectory.

    Attributes
    ----------
    metadata : the three integers of the frame's header line (Redwood: ``id``, ``id``, frame
        count or fragment ids).
    world_from_cam : the frame's 4x4 matrix, camera-to-world, as Open3D's
        ``read_pinhole_camera_trajectory`` reads it (its ``extrinsic`` is the inverse).

    Examples
    --------
    >>> frame = LogFrame((0, 0, 1), Rigid3(np.eye(3), np.array([2.0, 0.0, 0.0])))
    >>> frame.metadata, frame.world_from_cam.translation.tolist()
    ((0, 0, 1), [2.0, 0.0, 0.0])
    """

    metadata: tuple[int, int, int]
    world_from_cam: Rigid3


def parse_trajectory_log(text: str, *, source: str = "<text>") -> list[LogFrame]:
    """Parse ``.log`` text: per frame one line of 3 integers, then 4 lines of a 4x4 matrix.

    Raises ``FileFormatError`` (naming ``source`` and the line) for a truncated file, a line that
    is not numbers, or a matrix that is not rigid (tolerance as :class:`Rigid3`).

    Examples
    --------
    >>> frames = parse_trajectory_log("0 0 1\\n1 0 0 2\\n0 1 0 0\\n0 0 1 0\\n0 0 0 1\\n")
    >>> frames[0].metadata, frames[0].world_from_cam.translation.tolist()
    ((0, 0, 1), [2.0, 0.0, 0.0])
    """
    lines = [(i + 1, ln.split()) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if not lines:
        raise FileFormatError(f"{source}: no frames (empty trajectory)")
    if len(lines) % 5:
        raise FileFormatError(f"{source}: {len(lines)} non-empty lines is not a whole number of "
                              "frames (5 lines each: a header of 3 integers and 4 matrix rows); truncated?")
    frames = []
    for f in range(len(lines) // 5):
        (n0, head), *rows = lines[5 * f:5 * f + 5]
        try:
            if len(head) != 3:
                raise ValueError
            metadata = tuple(int(v) for v in head)
        except ValueError:
            raise FileFormatError(f"{source}: line {n0}: expected a frame header of 3 integers, "
                                  f"got {' '.join(head)!r}") from None
        matrix = []
        for n, row in rows:
            try:
                if len(row) != 4:
                    raise ValueError
                matrix.append([float(v) for v in row])
            except ValueError:
                raise FileFormatError(f"{source}: line {n}: expected 4 numbers of a matrix row, "
                                      f"got {' '.join(row)!r}") from None
        try:
            pose = Rigid3.from_matrix(matrix, name=f"frame {f} (line {n0})")
        except ValidationError as exc:
            raise FileFormatError(f"{source}: {exc}") from None
        frames.append(LogFrame(metadata, pose))  # type: ignore[arg-type]
    return frames


def read_trajectory_log(path: str | os.PathLike) -> list[LogFrame]:
    """Read a Redwood / Open3D ``.log`` trajectory (camera-to-world 4x4 per frame).

    See :func:`parse_trajectory_log`; ``FileNotFoundError`` when the file is missing.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = Path(tmp) / "trajectory.log"
    ...     _ = path.write_text("0 0 1\\n1 0 0 2\\n0 1 0 0\\n0 0 1 0\\n0 0 0 1\\n")
    ...     frames = read_trajectory_log(path)
    >>> len(frames), frames[0].world_from_cam.translation.tolist()
    (1, [2.0, 0.0, 0.0])
    """
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise FileFormatError(f"{path}: not a text file") from None
    return parse_trajectory_log(text, source=str(path))


def format_trajectory_log(frames: Sequence[LogFrame]) -> str:
    """``.log`` text for ``frames`` (17 significant digits, so parsing gives the same poses).

    Write it with ``crossdomain.io.atomic.write_atomic``.

    Examples
    --------
    >>> frame = LogFrame((0, 0, 1), Rigid3(np.eye(3), np.array([2.0, 0.0, 0.0])))
    >>> print(format_trajectory_log([frame]), end="")
    0 0 1
    1 0 0 2
    0 1 0 0
    0 0 1 0
    0 0 0 1
    >>> parse_trajectory_log(format_trajectory_log([frame]))[0].world_from_cam.translation.tolist()
    [2.0, 0.0, 0.0]
    """
    out = []
    for i, frame in enumerate(frames):
        if not isinstance(frame, LogFrame):
            raise ValidationError(f"frames[{i}]: expected a LogFrame, got {type(frame).__name__}")
        out.append(" ".join(str(int(v)) for v in frame.metadata))
        out.extend(" ".join(f"{v:.17g}" for v in row) for row in frame.world_from_cam.matrix())
    return "\n".join(out) + "\n"

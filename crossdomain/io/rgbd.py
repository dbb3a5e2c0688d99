"""RGB-D frames: colour + depth images of the common datasets, converted to metres here only.

Raw sensor units never leave this module. ``depth`` is float32 metres with **0 where invalid**
(no return, out of range, undecodable), so ``depth > 0`` is the valid mask.

=========  ===========================================================================
format     depth file and conversion
=========  ===========================================================================
plain      16-bit PNG, ``depth_m = value / depth_units_per_m`` (default 1000: millimetres,
           as Redwood / Open3D test data); 0 = invalid
sunrgbd    16-bit PNG in millimetres with the bits rotated by 3:
           ``((d >> 3) | (d << 13)) & 0xFFFF`` then / 1000 (SUN RGB-D toolbox); 0 = invalid
tum        16-bit PNG, depth_m = value / 5000 (TUM RGB-D); 0 = invalid
nyu        raw Kinect v1 PGM (NYU Depth v2 raw dumps): 16-bit *little-endian* disparity despite
           the big-endian PGM container, ``depth_m = 351.3 / (1092.5 - d)`` (NYU toolbox);
           results outside (0, 10] m are invalid. Not registered to the colour image.
=========  ===========================================================================

Cameras: the one given, else a per-frame ``intrinsics.txt`` where the dataset has one (SUN RGB-D:
a 3x3 K in the frame folder), else the dataset's preset (see :data:`PRESET_CAMERAS`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io.atomic import write_atomic
from crossdomain.io.images import read_image, write_image

FORMATS = ("plain", "sunrgbd", "tum", "nyu")

#: Default cameras per dataset (colour = depth camera after registration, 640x480 unless noted).
#: tum: the TUM RGB-D "ROS default" intrinsics (fx = fy = 525, cx = 319.5, cy = 239.5) — the
#: per-sequence freiburg calibrations differ by a few pixels; pass ``camera=`` for those.
#: sunrgbd: Kinect v2 as used by SUN RGB-D (512x424 depth, fx = fy = 365.456, cx = 254.878,
#: cy = 205.395); SUN RGB-D frames carry their own intrinsics.txt, which takes precedence.
#: nyu: the NYU Depth v2 toolbox's *depth* camera (fx_d 582.62448, fy_d 582.69103, cx_d
#: 313.04476, cy_d 238.44390), since raw depth is in the depth camera's frame.
#: primesense: Open3D's ``PrimeSenseDefault`` (the same numbers as tum), for Redwood frames.
PRESET_CAMERAS: dict[str, PinholeCamera] = {
    "primesense": PinholeCamera(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5),
    "tum": PinholeCamera(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5),
    "sunrgbd": PinholeCamera(width=512, height=424, fx=365.456, fy=365.456, cx=254.878, cy=205.395),
    "nyu": PinholeCamera(width=640, height=480, fx=582.62448167737955, fy=582.69103270988637,
                         cx=313.04475870804731, cy=238.44389626620386),
}


@dataclass(eq=False)
class RGBDFrame:
    """One RGB-D frame.

    Attributes
    ----------
    color : (H, W, 3) uint8 RGB.
    depth : (H, W) float32 metres, 0 where invalid.
    camera : PinholeCamera of the depth image.
    registered : whether colour pixel (r, c) sees the same point as depth pixel (r, c); False for
        raw NYU dumps, whose colours are then only approximately aligned.

    Examples
    --------
    >>> cam = PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0)
    >>> frame = RGBDFrame(np.full((1, 2, 3), 9, np.uint8), np.array([[2.0, 0.0]], np.float32), cam)
    >>> cloud = frame.to_cloud()
    >>> frame.valid.tolist(), cloud.xyz.tolist(), cloud.fields["colors"].tolist()
    ([[True, False]], [[-1.0, 0.0, 2.0]], [[9, 9, 9]])
    """

    color: np.ndarray
    depth: np.ndarray
    camera: PinholeCamera
    registered: bool = True

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a depth."""
        return self.depth > 0

    def to_cloud(self) -> PointCloud:
        """Valid pixels as a cloud in the camera frame (``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``).

        Fields: ``colors`` (N, 3) uint8 RGB (omitted when the frame is not registered), ``row``
        and ``col`` (N,) int32 pixel coordinates, so labels can be written back to the image.
        """
        rows, cols = np.nonzero(self.valid)
        z = self.depth[rows, cols].astype(np.float64)
        pixels = np.stack([cols, rows], axis=1).astype(np.float64)
        xyz = self.camera.unproject(pixels, z)
        fields: dict[str, Any] = {"row": rows.astype(np.int32), "col": cols.astype(np.int32)}
        if self.registered:
            fields["colors"] = self.color[rows, cols]
        return PointCloud(xyz, fields)


def decode_sunrgbd_depth(raw: np.ndarray) -> np.ndarray:
    """SUN RGB-D depth PNG values -> (H, W) float32 metres (bits rotated by 3, millimetres).

    Examples
    --------
    >>> raw = np.array([[(1234 << 3) & 0xFFFF, 0]], dtype=np.uint16)
    >>> decode_sunrgbd_depth(raw).tolist()
    [[1.2339999675750732, 0.0]]
    """
    d = raw.astype(np.uint32)
    mm = ((d >> 3) | (d << 13)) & 0xFFFF
    return (mm / 1000.0).astype(np.float32)


def encode_sunrgbd_depth(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) metres -> SUN RGB-D PNG values (uint16): whole millimetres, bits rotated by 3.

    Inverse of :func:`decode_sunrgbd_depth` up to the millimetre rounding; 0 stays 0 (invalid),
    depths beyond 8.191 m (13 bits of millimetres) are an error.

    Examples
    --------
    >>> decode_sunrgbd_depth(encode_sunrgbd_depth(np.array([[1.234, 0.0]]))).tolist()
    [[1.2339999675750732, 0.0]]
    """
    mm = np.rint(_depth_array(depth_m) * 1000.0).astype(np.int64)
    if mm.size and mm.max() > 0x1FFF:
        raise ValidationError(f"depth_m: SUN RGB-D stores at most 8.191 m, got {mm.max() / 1000:.3f} m")
    mm = mm.astype(np.uint32)
    return (((mm << 3) | (mm >> 13)) & 0xFFFF).astype(np.uint16)


#: NYU Depth v2 toolbox constants: ``depth_m = NYU_DISPARITY_A / (NYU_DISPARITY_B - disparity)``.
NYU_DISPARITY_A = 351.3
NYU_DISPARITY_B = 1092.5
#: Kinect v1's raw value for "no return".
NYU_NO_RETURN = 2047


def decode_nyu_depth(disparity: np.ndarray) -> np.ndarray:
    """NYU Depth v2 raw Kinect disparity -> (H, W) float32 metres, 0 outside (0, 10] m.

    Examples
    --------
    >>> [round(float(v), 4) for v in decode_nyu_depth(np.array([[975, 2047]], np.uint16))[0]]
    [2.9898, 0.0]
    """
    d = disparity.astype(np.float64)
    with np.errstate(divide="ignore"):
        z = NYU_DISPARITY_A / (NYU_DISPARITY_B - d)
    z[~((z > 0) & (z <= 10.0))] = 0
    return z.astype(np.float32)


def encode_nyu_depth(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) metres -> NYU raw disparity (uint16, nearest integer); 0 (invalid) -> 2047.

    The disparity is an integer, so depth comes back quantised (about 2.5 cm at 3 m).

    Examples
    --------
    >>> raw = encode_nyu_depth(np.array([[3.0, 0.0]]))
    >>> raw.tolist(), round(float(decode_nyu_depth(raw)[0, 0]), 4)
    ([[975, 2047]], 2.9898)
    """
    z = _depth_array(depth_m)
    if z.size and z.max() > 10.0:
        raise ValidationError(f"depth_m: NYU raw depth holds at most 10 m, got {z.max():.3f} m")
    with np.errstate(divide="ignore"):
        d = np.where(z > 0, np.rint(NYU_DISPARITY_B - NYU_DISPARITY_A / np.where(z > 0, z, 1.0)), NYU_NO_RETURN)
    return np.clip(d, 0, NYU_NO_RETURN).astype(np.uint16)


def _depth_array(depth_m: Any) -> np.ndarray:
    z = np.asarray(depth_m, dtype=np.float64)
    if z.ndim != 2:
        raise ValidationError(f"depth_m: expected an (H, W) image, got shape {z.shape}")
    if not np.isfinite(z).all() or (z < 0).any():
        raise ValidationError("depth_m: expected finite depths >= 0 (0 = invalid)")
    return z


def _read_png16(path: Path) -> np.ndarray:
    import cv2

    data = np.fromfile(path, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise FileFormatError(f"{path}: not a readable depth image")
    if img.ndim != 2 or img.dtype != np.uint16:
        raise FileFormatError(f"{path}: expected a single-channel 16-bit depth PNG, got shape {img.shape} {img.dtype}")
    return img


def _read_pgm_little_endian(path: Path) -> np.ndarray:
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        if end == pos:
            raise FileFormatError(f"{path}: truncated PGM header")
        tokens.append(data[pos:end])
        pos = end
    if tokens[0] != b"P5":
        raise FileFormatError(f"{path}: expected a binary PGM (P5), got {tokens[0]!r}")
    w, h, maxval = (int(t) for t in tokens[1:])
    pos += 1
    if maxval < 256:
        raise FileFormatError(f"{path}: expected 16-bit PGM, maxval is {maxval}")
    need = w * h * 2
    if len(data) - pos < need:
        raise FileFormatError(f"{path}: truncated, {len(data) - pos:,} bytes of pixels, expected {need:,}")
    return np.frombuffer(data, dtype="<u2", count=w * h, offset=pos).reshape(h, w)


def _write_png16(path: Path, image: np.ndarray) -> Path:
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - OpenCV refuses only exotic cases
        raise FileFormatError(f"{path}: OpenCV could not encode the depth image")
    return write_atomic(path, lambda tmp: tmp.write_bytes(buf.tobytes()))


def _write_pgm_little_endian(path: Path, image: np.ndarray) -> Path:
    h, w = image.shape
    data = f"P5\n{w} {h}\n65535\n".encode() + image.astype("<u2").tobytes()
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))


def write_rgbd(frame: RGBDFrame, color_path: str | os.PathLike, depth_path: str | os.PathLike, *,
               format: str = "plain", depth_units_per_m: float | None = None) -> tuple[Path, Path]:
    """Write a frame as its dataset stores it (the inverse of :func:`read_rgbd`), atomically.

    Parameters
    ----------
    frame : the frame; its depth in metres is rounded to the format's unit.
    color_path : colour image (any extension of :func:`crossdomain.io.images.write_image`).
    depth_path : ``.png`` (16 bit) for plain / tum / sunrgbd, ``.pgm`` for nyu.
    format, depth_units_per_m : as :func:`read_rgbd`.

    Returns
    -------
    (color_path, depth_path) as written.

    Raises
    ------
    ValidationError
        Unknown format, depths the format cannot hold (beyond 65535 units, 8.191 m for
        SUN RGB-D, 10 m for NYU), a depth scale for a format that fixes its own.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> cam = PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0)
    >>> frame = RGBDFrame(np.zeros((1, 2, 3), np.uint8), np.array([[1.5, 0.0]], np.float32), cam)
    >>> _ = write_rgbd(frame, d / "c.png", d / "d.png", format="tum")
    >>> read_rgbd(d / "c.png", d / "d.png", format="tum", camera=cam).depth.tolist()
    [[1.5, 0.0]]
    """
    if format not in FORMATS:
        raise ValidationError(f"format {format!r}: expected one of {list(FORMATS)}")
    if depth_units_per_m is not None and format != "plain":
        raise ValidationError(f"depth_units_per_m: fixed by the {format} format, do not pass it")
    cpath, dpath = Path(color_path), Path(depth_path)
    depth = _depth_array(frame.depth)
    if format == "sunrgbd":
        raw = encode_sunrgbd_depth(depth)
    elif format == "nyu":
        raw = encode_nyu_depth(depth)
    else:
        units = 5000.0 if format == "tum" else (1000.0 if depth_units_per_m is None else float(depth_units_per_m))
        if not np.isfinite(units) or units <= 0:
            raise ValidationError(f"depth_units_per_m: expected a value > 0, got {depth_units_per_m}")
        scaled = np.rint(depth * units)
        if scaled.size and scaled.max() > 65535:
            raise ValidationError(f"depth_m: {depth.max():.3f} m is beyond the 16-bit range of {units:g} units per metre")
        raw = scaled.astype(np.uint16)
    write_image(cpath, frame.color)
    if format == "nyu":
        _write_pgm_little_endian(dpath, raw)
    else:
        _write_png16(dpath, raw)
    return cpath, dpath


def _sun_intrinsics(color_path: Path, size: tuple[int, int]) -> PinholeCamera | None:
    for folder in (color_path.parent, color_path.parent.parent):
        f = folder / "intrinsics.txt"
        if f.is_file():
            try:
                k = np.loadtxt(f).reshape(3, 3)
            except ValueError as exc:
                raise FileFormatError(f"{f}: expected a 3x3 intrinsic matrix ({exc})") from None
            return PinholeCamera.from_K(k, width=size[1], height=size[0])
    return None


def read_rgbd(color_path: str | os.PathLike, depth_path: str | os.PathLike, *, format: str = "plain",
              depth_units_per_m: float | None = None, camera: PinholeCamera | None = None) -> RGBDFrame:
    """Read a colour + depth pair into an :class:`RGBDFrame` (depth in metres, 0 = invalid).

    Parameters
    ----------
    color_path, depth_path : the two image files.
    format : one of ``plain``, ``sunrgbd``, ``tum``, ``nyu`` (see the module docstring).
    depth_units_per_m : ``plain`` only: depth values per metre (1000 for millimetres, the default).
    camera : intrinsics of the depth image; defaults as described in the module docstring.

    Raises
    ------
    ValidationError
        Unknown format, a depth scale given for a format that fixes its own, images whose sizes
        disagree with each other or with the camera, a ``plain`` frame without a camera.
    FileFormatError
        Unreadable or truncated files.

    Examples
    --------
    A ``plain`` frame: millimetres in a 16-bit PNG, the camera given:

    >>> import tempfile
    >>> import cv2
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = write_image(folder / "color.png", np.zeros((1, 2, 3), np.uint8))
    >>> _ = cv2.imwrite(str(folder / "depth.png"), np.array([[1500, 0]], np.uint16))
    >>> kinect = PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0)
    >>> read_rgbd(folder / "color.png", folder / "depth.png", camera=kinect).depth.tolist()
    [[1.5, 0.0]]
    >>> read_rgbd(folder / "color.png", folder / "depth.png")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: camera: the plain format has no default intrinsics; pass camera=PinholeCamera(...)
    """
    if format not in FORMATS:
        raise ValidationError(f"format {format!r}: expected one of {list(FORMATS)}")
    if depth_units_per_m is not None and format != "plain":
        raise ValidationError(f"depth_units_per_m: fixed by the {format} format, do not pass it")
    cpath, dpath = Path(color_path), Path(depth_path)
    for p in (cpath, dpath):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such file")
    color = read_image(cpath)
    registered = True
    if format == "nyu":
        depth = decode_nyu_depth(_read_pgm_little_endian(dpath))
        registered = False
    else:
        raw = _read_png16(dpath)
        if format == "sunrgbd":
            depth = decode_sunrgbd_depth(raw)
        elif format == "tum":
            depth = (raw / 5000.0).astype(np.float32)
        else:
            units = 1000.0 if depth_units_per_m is None else float(depth_units_per_m)
            if not np.isfinite(units) or units <= 0:
                raise ValidationError(f"depth_units_per_m: expected a value > 0, got {depth_units_per_m}")
            depth = (raw / units).astype(np.float32)
    if registered and color.shape[:2] != depth.shape:
        raise ValidationError(f"{cpath.name} and {dpath.name}: colour {color.shape[1]}x{color.shape[0]} and depth "
                              f"{depth.shape[1]}x{depth.shape[0]} differ in size")
    if camera is None:
        camera = _sun_intrinsics(cpath, depth.shape) if format == "sunrgbd" else None
        if camera is None:
            if format == "plain":
                raise ValidationError("camera: the plain format has no default intrinsics; pass camera=PinholeCamera(...)")
            camera = PRESET_CAMERAS[format]
            if (camera.width, camera.height) != (depth.shape[1], depth.shape[0]):
                raise ValidationError(
                    f"camera: {dpath.name} is {depth.shape[1]}x{depth.shape[0]} but the {format} preset camera is "
                    f"{camera.width}x{camera.height} (and no intrinsics.txt was found); pass camera=PinholeCamera(...)")
    camera.check_image(depth, name=f"depth image {dpath.name}")
    return RGBDFrame(color=color, depth=depth, camera=camera, registered=registered)

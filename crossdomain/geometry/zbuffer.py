"""The z-buffer: the nearest point per pixel of one view, in one compiled pass.

Conventions (the same in :mod:`~crossdomain.geometry.visibility`, ``render`` and ``frustum``):

- Pixels are OpenCV's: the centre of the top-left pixel is (0, 0), so a point projecting to
  (u, v) lands in ``row = floor(v + 0.5)``, ``col = floor(u + 0.5)``.
- Depth is the camera-frame z in metres, stored as float32. Points with z at or below
  :data:`NEAR_PLANE_M` (1 micrometre; behind or on the camera) are ignored, as are points whose
  pixel is outside the image.
- Distortion: beyond :attr:`PinholeCamera.valid_radius` (the normalised radius ``|(x, y)| / z``
  where OpenCV's model stops being one-to-one) the polynomial folds back and would put points
  far outside the field of view into the image. Those points are ignored (``camera.project``
  gives them NaN for the same reason).
- The nearest point wins; at equal float32 depth the smallest point index wins, so the result
  does not depend on the thread count and equals :func:`crossdomain.testing.oracles.zbuffer`.
- Splatting (``radius_px`` r > 0): each point covers the pixels whose offset (dr, dc) from its
  own pixel lies in the footprint (``"square"``: ``|dr|, |dc| <= r``, (2r + 1)^2 pixels;
  ``"disc"``: ``dr^2 + dc^2 <= r^2``), and every covered pixel takes the point's own depth (no
  per-pixel depth interpolation). A point just outside the image still covers the pixels of its
  footprint that are inside.
- Precision: the camera centre is subtracted from the float64 world coordinates before
  rotating, so UTM-size coordinates (5e6 m) keep their millimetres.

How: one numba pass (``_zkernels``) transforms, projects, distorts and scatter-mins a packed
uint64 key (float32 depth bits << 32 | point index) into one padded buffer per thread; the
buffers are merged afterwards. Splats are not drawn point by point: the footprint around every
point is the same as a min-filter of the one-pixel key raster with that footprint (min is
associative), done in the merging pass whatever the number of points.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from crossdomain.core.camera import OrthographicCamera, PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_points, positive_int
from crossdomain.core.zbuffer import NEAR_PLANE_M, ZBuffer

#: Largest accepted splat radius in pixels (the padded rasters grow with it).
MAX_RADIUS_PX = 64
#: Splat footprints.
FOOTPRINTS = ("square", "disc")
#: Point indices are packed into 32 bits.
MAX_POINTS = 2**32 - 1
#: Below this many points per padded pixel one thread buffer is used (merging a second costs
#: more than it saves).
_POINTS_PER_PIXEL_FOR_THREADS = 0.25
#: Below this many points + pixels the kernels run on the calling thread only: waking the
#: worker threads costs more than the work, and on a busy machine a worker may wait a whole
#: scheduler time slice (tens of ms) for a core.
_PARALLEL_MIN_WORK = 2**17

__all__ = ["FOOTPRINTS", "MAX_RADIUS_PX", "NEAR_PLANE_M", "zbuffer"]

# Key rasters kept between calls, per Python thread: a fresh 17 MB array per thread buffer pays
# its page faults on every call (milliseconds, as much as projecting 1M points).
_SCRATCH = threading.local()
#: Largest scratch array kept between calls, bytes; larger ones are allocated per call.
_SCRATCH_KEEP_BYTES = 256 * 2**20


def _scratch(slot: str, shape: tuple[int, ...]) -> np.ndarray:
    """A C-contiguous uint64 array of ``shape`` whose memory later calls in this thread reuse
    (contents undefined)."""
    size = int(np.prod(shape))
    flat = getattr(_SCRATCH, slot, None)
    if flat is None or flat.size < size:
        flat = np.empty(size, np.uint64)
        setattr(_SCRATCH, slot, flat if flat.nbytes <= _SCRATCH_KEEP_BYTES else None)
    return flat[:size].reshape(shape)


@contextmanager
def kernel_threads(work: int) -> Iterator[int]:
    """Run the numba kernels inside on one thread when ``work`` (points + pixels) is small;
    yields the thread count in effect.

    Examples
    --------
    >>> import numba
    >>> before = numba.get_num_threads()
    >>> with kernel_threads(100) as threads:
    ...     print(threads, numba.get_num_threads())
    1 1
    >>> numba.get_num_threads() == before
    True
    """
    import numba

    previous = numba.get_num_threads()
    if work >= _PARALLEL_MIN_WORK or previous == 1:
        yield previous
        return
    numba.set_num_threads(1)
    try:
        yield 1
    finally:
        numba.set_num_threads(previous)


# validation at the public boundary ----------------------------------------------------------
def check_camera(camera: Any, *, name: str = "camera") -> PinholeCamera | OrthographicCamera:
    """Return ``camera`` if it is a PinholeCamera or OrthographicCamera, else raise ValidationError.

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> check_camera(cam) is cam
    True
    >>> check_camera(cam.K)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: camera: expected a PinholeCamera or OrthographicCamera, got ndarray
    """
    if not isinstance(camera, (PinholeCamera, OrthographicCamera)):
        raise ValidationError(f"{name}: expected a PinholeCamera or OrthographicCamera, got {type(camera).__name__}")
    return camera


def check_pose(cam_from_world: Any, *, name: str = "cam_from_world") -> Rigid3:
    """Return ``cam_from_world`` if it is a Rigid3, else raise ValidationError.

    Examples
    --------
    >>> check_pose(Rigid3.identity())
    Rigid3(rotvec=[0.0, 0.0, 0.0], translation=[0.0, 0.0, 0.0])
    >>> check_pose(np.eye(4))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: cam_from_world: expected a Rigid3 (Rigid3.from_matrix(T) for a 4x4 matrix), got ndarray
    """
    if not isinstance(cam_from_world, Rigid3):
        raise ValidationError(
            f"{name}: expected a Rigid3 (Rigid3.from_matrix(T) for a 4x4 matrix), got {type(cam_from_world).__name__}")
    return cam_from_world


def points_array(points: Any, *, name: str = "points_in_world") -> np.ndarray:
    """(N, 3) C-contiguous float64 view or copy of ``points`` (a PointCloud gives its ``xyz``).

    Shape and dtype are checked here; NaN / inf are found by the kernels in the same pass that
    uses the points (a separate ``np.isfinite`` pass costs a tenth of the z-buffer) and reported
    by :func:`raise_nonfinite`.

    Examples
    --------
    >>> a = points_array([[0, 0, 1], [1, 2, float("nan")]])
    >>> a.shape, a.dtype, a.flags.c_contiguous    # NaN passes here: the kernels report it
    ((2, 3), dtype('float64'), True)
    >>> points_array(PointCloud(np.zeros((4, 3)))).shape
    (4, 3)
    """
    if isinstance(points, PointCloud):
        points = points.xyz
    a = as_points(points, name=name, finite=False)
    if a.shape[0] > MAX_POINTS:
        raise ValidationError(f"{name}: at most {MAX_POINTS:,} points per call, got {a.shape[0]:,}; tile the cloud")
    return a


def raise_nonfinite(points: np.ndarray, *, name: str = "points_in_world") -> None:
    """Raise the ValidationError for a kernel that met non-finite camera-frame coordinates.

    Examples
    --------
    >>> raise_nonfinite(np.array([[0.0, 0.0, 1.0], [np.inf, 0.0, 1.0]]))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: points_in_world: 1 of 2 points have NaN or inf coordinates (first at row 1)
    """
    finite = np.isfinite(points).all(axis=1)
    bad = np.flatnonzero(~finite)
    if bad.size:
        raise ValidationError(f"{name}: {bad.size:,} of {points.shape[0]:,} points have NaN or inf coordinates "
                              f"(first at row {bad[0]})")
    raise ValidationError(f"{name}: coordinates too large for float64 arithmetic (|x| ~ 1e308)")


def check_radius(radius_px: Any, footprint: Any) -> tuple[int, str]:
    """Return (``radius_px`` as an int in 0..:data:`MAX_RADIUS_PX`, ``footprint``), or raise ValidationError.

    Examples
    --------
    >>> check_radius(2.0, "disc")
    (2, 'disc')
    >>> check_radius(1, "circle")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: footprint: expected one of ('square', 'disc'), got 'circle'
    """
    radius = positive_int(radius_px, name="radius_px", allow_zero=True)
    if radius > MAX_RADIUS_PX:
        raise ValidationError(f"radius_px: expected at most {MAX_RADIUS_PX}, got {radius}")
    if footprint not in FOOTPRINTS:
        raise ValidationError(f"footprint: expected one of {FOOTPRINTS}, got {footprint!r}")
    return radius, footprint


# the z-buffer --------------------------------------------------------------------------------
def zbuffer(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, points_in_world: Any,
            *, radius_px: int = 0, footprint: str = "square") -> ZBuffer:
    """Nearest point per pixel of one view (conventions in the module docstring).

    Parameters
    ----------
    camera : PinholeCamera (OpenCV distortion allowed) or OrthographicCamera.
    cam_from_world : Rigid3, world -> camera frame.
    points_in_world : (N, 3) float64 world coordinates in metres, or a PointCloud.
    radius_px : splat radius r in pixels, 0 to :data:`MAX_RADIUS_PX`; 0 writes one pixel per point.
    footprint : ``"square"`` ((2r + 1)^2 pixels) or ``"disc"`` (``dr^2 + dc^2 <= r^2``).

    Returns
    -------
    ZBuffer
        ``depth`` (H, W) float32 camera-frame z in metres, +inf where empty; ``index`` (H, W)
        int64 row of the nearest point in ``points_in_world``, -1 where empty.

    Raises
    ------
    ValidationError
        A wrong camera or pose type, points not (N, 3) or with NaN / inf, a negative or too
        large ``radius_px``, an unknown ``footprint``.

    Examples
    --------
    >>> from crossdomain.core import PinholeCamera, Rigid3
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.0, cy=1.0)
    >>> zb = zbuffer(cam, Rigid3.identity(), np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]]))
    >>> int(zb.index[1, 1]), float(zb.depth[1, 1])
    (1, 1.0)
    >>> zbuffer(cam, Rigid3.identity(), np.array([[0.0, 0.0, 1.0]]), radius_px=1).index
    array([[ 0,  0,  0, -1],
           [ 0,  0,  0, -1],
           [ 0,  0,  0, -1]])
    """
    camera = check_camera(camera)
    cam_from_world = check_pose(cam_from_world)
    points = points_array(points_in_world)
    radius, footprint = check_radius(radius_px, footprint)
    depth, index = zbuffer_arrays(camera, cam_from_world, points, radius, footprint)
    return ZBuffer(depth=depth, index=index)


def zbuffer_arrays(camera: PinholeCamera | OrthographicCamera, cam_from_world: Rigid3, points: np.ndarray,
                   radius: int, footprint: str, *, name: str = "points_in_world") -> tuple[np.ndarray, np.ndarray]:
    """(depth, index) for validated arguments (``points`` from :func:`points_array`).

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.0, cy=1.0)
    >>> points = points_array([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]])
    >>> depth, index = zbuffer_arrays(cam, Rigid3.identity(), points, 0, "square")
    >>> depth.dtype, index.tolist()
    (dtype('float32'), [[-1, -1, -1, -1], [-1, 1, -1, -1], [-1, -1, -1, -1]])
    """
    from crossdomain.geometry import _zkernels as K

    width, height, pad = camera.width, camera.height, radius
    size = (width + 2 * pad) * (height + 2 * pad)
    with kernel_threads(points.shape[0] + size) as threads:
        parallel = points.shape[0] >= _POINTS_PER_PIXEL_FOR_THREADS * size
        keys = _scratch("keys", (threads, size + 1))[:threads if parallel else 1]  # + 1: slot of misses
        if K.scatter_keys(points, K.view_vector(camera, cam_from_world), width, height, pad, keys):
            raise_nonfinite(points, name=name)
        depth = np.empty((height, width), np.float32)
        index = np.empty((height, width), np.int64)
        if radius == 0:
            K.merge_unpack(keys, width, height, pad, depth.view(np.uint32), index)
        else:
            _splat(keys, size, width, height, pad, footprint, depth, index)
    return depth, index


def footprint_half_widths(radius: int, footprint: str) -> np.ndarray:
    """(2r + 1,) int64: half-width in columns of the footprint's row at offset dr = -r..r.

    Examples
    --------
    >>> footprint_half_widths(2, "disc").tolist(), footprint_half_widths(2, "square").tolist()
    ([0, 1, 2, 1, 0], [2, 2, 2, 2, 2])
    """
    dr = np.arange(-radius, radius + 1)
    if footprint == "square":
        return np.full(dr.size, radius, np.int64)
    w = np.floor(np.sqrt(radius * radius - dr * dr)).astype(np.int64)
    w += (w + 1) ** 2 + dr * dr <= radius * radius      # guard the float sqrt
    w -= w * w + dr * dr > radius * radius
    return w


#: Largest ring of horizontal-min rows (bytes per band) for the one-pass splat; wider discs
#: take the multi-pass path.
_SPLAT_RING_BYTES = 4 * 2**20


def _splat(keys: np.ndarray, size: int, width: int, height: int, pad: int, footprint: str,
           depth: np.ndarray, index: np.ndarray) -> None:
    """Min-filter of the merged one-pixel key raster with the footprint, into depth / index.

    Row dr of the footprint is a horizontal min of half-width w(dr), grown from w - 1 by one
    min of neighbours; output row r is the min over dr of those rows at r + dr.
    """
    import numba

    from crossdomain.geometry import _zkernels as K

    widths = footprint_half_widths(pad, footprint)
    used = np.unique(widths)
    wslot = np.full(pad + 1, -1, np.int64)
    wslot[used] = np.arange(used.size)
    if (2 * pad + 1) * used.size * (width + 2 * pad) * 8 <= _SPLAT_RING_BYTES:
        nbands = min(height, 4 * numba.get_num_threads())
        K.splat_unpack(keys, width, height, pad, widths, wslot, nbands, depth.view(np.uint32), index)
        return
    # multi-pass: one pass per half-width over the whole raster
    if keys.shape[0] > 1:
        K.merge_into_first(keys, size)
    current = keys[0]
    spare = keys[1] if keys.shape[0] > 1 else _scratch("spare", (size + 1,))
    offsets = np.arange(-pad, pad + 1)
    top = int(widths.max())
    acc = _scratch("acc", (size + 1,)) if used.size > 1 else current
    first = True
    for w in range(top + 1):
        if w > 0:
            K.widen_rows(current, spare, width, height, pad, w)
            current, spare = spare, current
        rows = offsets[widths == w]
        if rows.size == 0:
            continue
        if w == top:
            K.gather_unpack(current, acc, rows, width, height, pad, not first, depth.view(np.uint32), index)
        else:
            K.gather_rows(current, acc, rows, width, height, pad, first)
            first = False

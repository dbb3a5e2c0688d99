"""Named cameras of common depth sensors and datasets, each with its source.

Pixel coordinates follow OpenCV (top-left pixel centre at (0, 0)). Factory calibrations differ
from device to device by a few pixels; a preset is the right camera for the dataset it names and
a starting point for any other device of that kind.

The Azure Kinect's depth modes are not here: its intrinsics are a per-device factory calibration
(read with ``k4a_device_get_calibration``) and Microsoft publishes only resolutions and fields of
view per mode, not focal lengths or principal points to quote.
"""

from __future__ import annotations

from typing import Callable

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import ValidationError


def kinect_v2_depth() -> PinholeCamera:
    """Kinect v2 (Kinect for Xbox One) depth / IR camera, 512 x 424.

    ``fx = fy = 365.456``, ``cx = 254.878``, ``cy = 205.395`` — the intrinsics that issue 4 of
    this project gives for the Kinect v2 frames of SUN RGB-D, and the values the
    openkinect-processing library (``CameraParams``, "camera information based on the Kinect v2
    hardware") ships for the depth camera. That library also lists radial terms
    ``k1 = 0.0905474``, ``k2 = -0.26819``, ``k3 = 0.0950862``; they are left out here, as the
    depth maps these intrinsics are used with are treated as pinhole images.

    Examples
    --------
    >>> cam = kinect_v2_depth()
    >>> cam.size, cam.fx, cam.cx
    ((512, 424), 365.456, 254.878)
    """
    return PinholeCamera(width=512, height=424, fx=365.456, fy=365.456, cx=254.878, cy=205.395)


def nyu_depth_v2_rgb() -> PinholeCamera:
    """Kinect v1 colour camera of NYU Depth v2, 640 x 480, with its distortion.

    From ``camera_params.m`` of the NYU Depth v2 toolbox (Silberman et al., ECCV 2012),
    calibrated with RGBDemo (built on OpenCV's calibration, hence OpenCV's pixel convention):
    ``fx_rgb = 5.1885790117450188e+02``, ``fy_rgb = 5.1946961112127485e+02``,
    ``cx_rgb = 3.2558244941119034e+02``, ``cy_rgb = 2.5373616633400465e+02``,
    ``k1_rgb = 2.0796615318809061e-01``, ``k2_rgb = -5.8613825163911781e-01``,
    ``p1_rgb = 7.2231363135888329e-04``, ``p2_rgb = 1.0479627195765181e-03``,
    ``k3_rgb = 4.9856986684705107e-01``.

    Examples
    --------
    >>> cam = nyu_depth_v2_rgb()
    >>> cam.size, round(cam.fx, 6), round(cam.cy, 6), len(cam.distortion)
    ((640, 480), 518.857901, 253.736166, 5)
    """
    return PinholeCamera(width=640, height=480, fx=5.1885790117450188e+02, fy=5.1946961112127485e+02,
                         cx=3.2558244941119034e+02, cy=2.5373616633400465e+02,
                         distortion=(2.0796615318809061e-01, -5.8613825163911781e-01, 7.2231363135888329e-04,
                                     1.0479627195765181e-03, 4.9856986684705107e-01))


def nyu_depth_v2_depth() -> PinholeCamera:
    """Kinect v1 depth (IR) camera of NYU Depth v2, 640 x 480, with its distortion.

    From the same ``camera_params.m``: ``fx_d = 5.8262448167737955e+02``,
    ``fy_d = 5.8269103270988637e+02``, ``cx_d = 3.1304475870804731e+02``,
    ``cy_d = 2.3844389626620386e+02``, ``k1_d = -9.9897236553084481e-02``,
    ``k2_d = 3.9065324602765344e-01``, ``p1_d = 1.9290592870229277e-03``,
    ``p2_d = -1.9422022475975055e-03``, ``k3_d = -5.1031725053400578e-01``. The raw depth maps
    are in this camera's frame; the labelled ones are registered to :func:`nyu_depth_v2_rgb`.

    Examples
    --------
    >>> round(nyu_depth_v2_depth().fx, 6)
    582.624482
    """
    return PinholeCamera(width=640, height=480, fx=5.8262448167737955e+02, fy=5.8269103270988637e+02,
                         cx=3.1304475870804731e+02, cy=2.3844389626620386e+02,
                         distortion=(-9.9897236553084481e-02, 3.9065324602765344e-01, 1.9290592870229277e-03,
                                     -1.9422022475975055e-03, -5.1031725053400578e-01))


def primesense() -> PinholeCamera:
    """PrimeSense / Kinect v1 default, 640 x 480: ``fx = fy = 525``, ``cx = 319.5``, ``cy = 239.5``.

    Open3D's ``PinholeCameraIntrinsicParameters.PrimeSenseDefault`` and the
    ``camera_primesense.json`` of its RGB-D test data (Redwood frames); the values the TUM RGB-D
    benchmark documents as the ROS default for its Kinect.

    Examples
    --------
    >>> primesense().K.tolist()
    [[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]]
    """
    return PinholeCamera(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)


PRESETS: dict[str, Callable[[], PinholeCamera]] = {
    "kinect_v2_depth": kinect_v2_depth,
    "nyu_depth_v2_rgb": nyu_depth_v2_rgb,
    "nyu_depth_v2_depth": nyu_depth_v2_depth,
    "primesense": primesense,
}


def list_presets() -> list[str]:
    """Names :func:`get_preset` knows, sorted.

    Examples
    --------
    >>> list_presets()
    ['kinect_v2_depth', 'nyu_depth_v2_depth', 'nyu_depth_v2_rgb', 'primesense']
    """
    return sorted(PRESETS)


def get_preset(name: str) -> PinholeCamera:
    """The camera of preset ``name`` (see :func:`list_presets`).

    Examples
    --------
    >>> get_preset("primesense").fx
    525.0
    >>> get_preset("kinect")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: preset 'kinect': expected one of kinect_v2_depth, nyu_depth_v2_depth, nyu_depth_v2_rgb, primesense
    """
    if name not in PRESETS:
        raise ValidationError(f"preset {name!r}: expected one of {', '.join(list_presets())}")
    return PRESETS[name]()

"""Camera intrinsics from photos of a checkerboard or a ChArUco board (OpenCV).

Board sizes count **squares**, as one counts them on the printed board: a checkerboard of
``rows`` x ``cols`` squares has ``(rows - 1) x (cols - 1)`` inner corners, which is what OpenCV's
``patternSize`` wants. Board coordinates are metres, in the board's plane z = 0, x along the
columns and y along the rows. Pixel coordinates follow OpenCV (top-left pixel centre at (0, 0)).

Images whose pattern is not found (or that cannot be read, or whose size differs from that of
most images with a pattern) are skipped with a :class:`~calibration._common.CalibrationWarning` naming them; fewer
usable images than ``min_images`` is a :class:`~crossdomain.core.errors.ValidationError` that
names the images and why each was skipped.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence, Union

import numpy as np

from calibration._common import CalibrationWarning, listing, read_gray
from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.core.validation import as_array, positive, positive_int

#: Distortion models :func:`calibrate_points` fits, by their number of OpenCV coefficients:
#: 0 none, 4 ``k1 k2 p1 p2``, 5 ``k1 k2 p1 p2 k3``, 8 rational ``k1 k2 p1 p2 k3 k4 k5 k6``.
DISTORTION_TERMS = (0, 4, 5, 8)

#: Corners a ChArUco view needs (non-collinear) to count as a detection.
MIN_CHARUCO_CORNERS = 6


def _board_size(rows: Any, cols: Any) -> tuple[int, int]:
    rows, cols = positive_int(rows, name="rows"), positive_int(cols, name="cols")
    if rows < 3 or cols < 3:
        raise ValidationError(f"rows, cols: a board needs at least 3 x 3 squares, got {rows} x {cols}")
    return rows, cols


@dataclass(frozen=True)
class Checkerboard:
    """A checkerboard of ``rows`` x ``cols`` squares of side ``square_m`` metres.

    Examples
    --------
    >>> board = Checkerboard(rows=7, cols=9, square_m=0.025)
    >>> board.inner_corners, board.object_points().shape
    ((8, 6), (48, 3))
    >>> board.object_points()[[0, 1, 8]].tolist()
    [[0.0, 0.0, 0.0], [0.025, 0.0, 0.0], [0.0, 0.025, 0.0]]
    """

    rows: int
    cols: int
    square_m: float

    def __post_init__(self) -> None:
        rows, cols = _board_size(self.rows, self.cols)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "cols", cols)
        object.__setattr__(self, "square_m", positive(self.square_m, name="square_m"))

    @property
    def inner_corners(self) -> tuple[int, int]:
        """OpenCV's ``patternSize``: inner corners per row, per column."""
        return self.cols - 1, self.rows - 1

    def object_points(self) -> np.ndarray:
        """(M, 3) float64 inner corners in board metres, row by row (OpenCV's corner order)."""
        nx, ny = self.inner_corners
        j, i = np.mgrid[0:ny, 0:nx]
        return np.stack([i.ravel(), j.ravel(), np.zeros(nx * ny)], axis=1) * self.square_m

    def detect(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Corners in an (H, W) uint8 image: ``(object_points (M, 3), image_points (M, 2))`` or None."""
        import cv2
        found, corners = cv2.findChessboardCorners(
            gray, self.inner_corners, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:  # the sector-based detector finds boards the classic one misses (blur, glare)
            found, corners = cv2.findChessboardCornersSB(
                gray, self.inner_corners, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE)
        if not found:
            return None
        corners = corners.reshape(-1, 2).astype(np.float32)
        nx, ny = self.inner_corners
        grid = corners.reshape(ny, nx, 2)
        spacing = min(np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
                      np.linalg.norm(np.diff(grid, axis=1), axis=2).min())
        # on noisy images the gradient-based refinement is several times more accurate than
        # either detector's own estimate; its window must stay inside one square
        half = int(np.clip(0.4 * spacing, 2, 11))
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
        corners = cv2.cornerSubPix(gray, corners.reshape(-1, 1, 2), (half, half), (-1, -1), criteria)
        return self.object_points(), corners.reshape(-1, 2).astype(np.float64)

    def describe(self) -> dict:
        return {"pattern": "checkerboard", "rows": self.rows, "cols": self.cols, "square_m": self.square_m}

    def __str__(self) -> str:
        return f"checkerboard of {self.rows} x {self.cols} squares"


@dataclass(frozen=True)
class Charuco:
    """A ChArUco board: ``rows`` x ``cols`` squares of ``square_m``, ArUco markers of ``marker_m``.

    Parameters
    ----------
    rows, cols : squares along y and x.
    square_m, marker_m : square and marker sides in metres (``marker_m < square_m``).
    dictionary : name of an OpenCV predefined ArUco dictionary (``"DICT_5X5_100"``, ...).
    legacy : the pre-4.6 OpenCV layout for boards with an even number of rows (calib.io boards).

    Examples
    --------
    >>> board = Charuco(rows=5, cols=7, square_m=0.04, marker_m=0.03)
    >>> board.board().getChessboardSize()
    (7, 5)
    """

    rows: int
    cols: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"
    legacy: bool = False

    def __post_init__(self) -> None:
        import cv2
        rows, cols = _board_size(self.rows, self.cols)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "cols", cols)
        square = positive(self.square_m, name="square_m")
        marker = positive(self.marker_m, name="marker_m")
        if marker >= square:
            raise ValidationError(f"marker_m: expected less than square_m = {square}, got {marker}")
        object.__setattr__(self, "square_m", square)
        object.__setattr__(self, "marker_m", marker)
        names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        if self.dictionary not in names:
            raise ValidationError(f"dictionary: expected an OpenCV ArUco dictionary ({', '.join(names)}), "
                                  f"got {self.dictionary!r}")
        n_markers = (rows * cols) // 2
        available = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if n_markers > available:
            raise ValidationError(f"dictionary: {self.dictionary} has {available} markers, "
                                  f"a {rows} x {cols} board needs {n_markers}")

    def board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (also for printing: ``board().generateImage((w, h))``)."""
        import cv2
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, dictionary)
        board.setLegacyPattern(bool(self.legacy))
        return board

    def detect(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Corners in an (H, W) uint8 image: ``(object_points (M, 3), image_points (M, 2))`` or None.

        None when fewer than :data:`MIN_CHARUCO_CORNERS` corners are found or they are collinear.
        """
        import cv2
        board = self.board()
        corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
        if ids is None or len(ids) < MIN_CHARUCO_CORNERS or board.checkCharucoCornersCollinear(ids):
            return None
        obj, img = board.matchImagePoints(corners, ids)
        return obj.reshape(-1, 3).astype(np.float64), img.reshape(-1, 2).astype(np.float64)

    def describe(self) -> dict:
        return {"pattern": "charuco", "rows": self.rows, "cols": self.cols, "square_m": self.square_m,
                "marker_m": self.marker_m, "dictionary": self.dictionary, "legacy": self.legacy}

    def __str__(self) -> str:
        return f"ChArUco board of {self.rows} x {self.cols} squares ({self.dictionary})"


Pattern = Union[Checkerboard, Charuco]


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibrated camera and how well it fits.

    Attributes
    ----------
    camera : the calibrated PinholeCamera (OpenCV pixel convention).
    rms_px : root-mean-square reprojection error over every corner of every used image, pixels.
    per_image_rms_px : image name -> RMS reprojection error of its corners, pixels.
    cam_from_board : image name -> pose of the board in that image's camera frame.
    skipped : image name -> why it was not used.
    std : standard deviations of fx, fy, cx, cy (pixels) and the distortion terms, as OpenCV
        estimates them.
    pattern : the board's description (``Checkerboard.describe()``), {} for bare points.

    Examples
    --------
    >>> cam = PinholeCamera(width=320, height=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0)
    >>> result = CalibrationResult(cam, rms_px=0.21, per_image_rms_px={"a.png": 0.2, "b.png": 0.22},
    ...                            cam_from_board={"a.png": Rigid3.identity(), "b.png": Rigid3.identity()},
    ...                            skipped={"c.png": "not a readable image"})
    >>> meta = result.metadata()
    >>> meta["source"], meta["images_used"], meta["skipped"]
    ('calibration.intrinsics', 2, {'c.png': 'not a readable image'})
    """

    camera: PinholeCamera
    rms_px: float
    per_image_rms_px: Mapping[str, float]
    cam_from_board: Mapping[str, Rigid3]
    skipped: Mapping[str, str] = field(default_factory=dict)
    std: Mapping[str, float] = field(default_factory=dict)
    pattern: Mapping[str, Any] = field(default_factory=dict)

    def metadata(self) -> dict:
        """What :func:`crossdomain.io.cameras.write_camera` stores beside the camera."""
        return {"source": "calibration.intrinsics", **({"pattern": dict(self.pattern)} if self.pattern else {}),
                "rms_px": self.rms_px, "images_used": len(self.per_image_rms_px),
                "per_image_rms_px": dict(self.per_image_rms_px), "skipped": dict(self.skipped),
                "std": dict(self.std)}


def _flags(distortion_terms: int) -> int:
    import cv2
    if distortion_terms == 0:
        return (cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST)
    if distortion_terms == 4:
        return cv2.CALIB_FIX_K3
    if distortion_terms == 8:
        return cv2.CALIB_RATIONAL_MODEL
    return 0


def calibrate_points(object_points: Sequence[Any], image_points: Sequence[Any], image_size: tuple[int, int],
                     *, names: Sequence[str] | None = None, distortion_terms: int = 5) -> CalibrationResult:
    """Calibrate from corner correspondences (``cv2.calibrateCameraExtended``).

    Parameters
    ----------
    object_points : per view an (M_i, 3) array of board points in metres (z = 0 for a plane).
    image_points : per view the (M_i, 2) pixels (u, v) of those points.
    image_size : (width, height) of the images in pixels.
    names : per view a name for the result's per-image mappings; default ``"0"``, ``"1"``, ...
    distortion_terms : number of OpenCV distortion coefficients to fit, one of
        :data:`DISTORTION_TERMS`.

    Returns
    -------
    CalibrationResult

    Examples
    --------
    >>> import cv2
    >>> truth = PinholeCamera(width=320, height=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0)
    >>> board = Checkerboard(rows=7, cols=9, square_m=0.03).object_points()
    >>> poses = [Rigid3.from_rotvec([0.3 * np.cos(a), 0.3 * np.sin(a), 0.1], [-0.12, -0.09, 0.6])
    ...          for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    >>> pixels = [truth.project(p.apply(board)) for p in poses]
    >>> result = calibrate_points([board] * 6, pixels, (320, 240), distortion_terms=0)
    >>> round(result.camera.fx, 3), round(result.camera.cx, 3), result.rms_px < 1e-4
    (300.0, 160.0, True)
    """
    import cv2
    if distortion_terms not in DISTORTION_TERMS:
        raise ValidationError(f"distortion_terms: expected one of {DISTORTION_TERMS}, got {distortion_terms!r}")
    width, height = (positive_int(v, name="image_size") for v in image_size)
    if len(object_points) != len(image_points):
        raise ValidationError(f"object_points, image_points: {len(object_points)} and {len(image_points)} views")
    if len(object_points) == 0:
        raise ValidationError("object_points: expected at least one view, got 0")
    names = [str(i) for i in range(len(object_points))] if names is None else [str(n) for n in names]
    if len(names) != len(object_points):
        raise ValidationError(f"names: expected {len(object_points)}, got {len(names)}")
    obj, img = [], []
    for i, (o, p) in enumerate(zip(object_points, image_points)):
        o = as_array(o, name=f"object_points[{i}]", shape=(None, 3))
        p = as_array(p, name=f"image_points[{i}]", shape=(o.shape[0], 2))
        if o.shape[0] < 4:
            raise ValidationError(f"object_points[{i}]: expected at least 4 points per view, got {o.shape[0]}")
        obj.append(o.astype(np.float32))
        img.append(p.astype(np.float32).reshape(-1, 1, 2))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    _, k, dist, rvecs, tvecs, std_in, _, _ = cv2.calibrateCameraExtended(
        obj, img, (width, height), None, None, flags=_flags(distortion_terms), criteria=criteria)
    dist = np.asarray(dist, dtype=np.float64).ravel()
    camera = PinholeCamera.from_K(k, width, height, distortion=dist[:distortion_terms] if distortion_terms else None)
    per_image: dict[str, float] = {}
    poses: dict[str, Rigid3] = {}
    total, count = 0.0, 0
    for name, o, p, rvec, tvec in zip(names, obj, img, rvecs, tvecs):
        projected, _ = cv2.projectPoints(o.astype(np.float64), rvec, tvec, k, dist)
        sq = np.sum((projected.reshape(-1, 2) - p.reshape(-1, 2)) ** 2, axis=1)
        per_image[name] = float(np.sqrt(sq.mean()))
        poses[name] = Rigid3.from_rotvec(np.ravel(rvec), np.ravel(tvec))
        total, count = total + float(sq.sum()), count + sq.size
    std_in = np.ravel(std_in)
    std = dict(zip(("fx", "fy", "cx", "cy"), (float(v) for v in std_in[:4])))
    std.update(zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")[:distortion_terms],
                   (float(v) for v in std_in[4:4 + distortion_terms])))
    return CalibrationResult(camera=camera, rms_px=float(np.sqrt(total / count)), per_image_rms_px=per_image,
                             cam_from_board=poses, std=std)


def _image_paths(images: str | os.PathLike | Sequence[str | os.PathLike]) -> tuple[list[Path], str]:
    from crossdomain.io.images import IMAGE_EXTENSIONS, list_images
    if isinstance(images, (str, os.PathLike)):
        folder = Path(images)
        if folder.is_file():
            raise ValidationError(f"images: expected a folder of images, got the file {folder}")
        paths = list_images(folder)
        if not paths:
            raise ValidationError(f"images: no image files ({' '.join(IMAGE_EXTENSIONS)}) in {folder}")
        return paths, str(folder)
    paths = [Path(p) for p in images]
    if not paths:
        raise ValidationError("images: expected image paths, got none")
    return paths, f"{len(paths)} images"


def calibrate_images(images: str | os.PathLike | Sequence[str | os.PathLike], pattern: Pattern, *,
                     min_images: int = 3, distortion_terms: int = 5, progress: bool = True) -> CalibrationResult:
    """Calibrate a camera from photos of a checkerboard or ChArUco board.

    Parameters
    ----------
    images : a folder (its image files, sorted by name) or a sequence of image paths.
    pattern : :class:`Checkerboard` or :class:`Charuco`.
    min_images : fewest images with a detected pattern that a calibration accepts (3 is the
        least that fixes fx, fy, cx, cy from a plane in general position).
    distortion_terms : number of OpenCV distortion coefficients to fit (0, 4, 5 or 8).
    progress : show a progress bar over the images.

    Returns
    -------
    CalibrationResult; its ``skipped`` names every image not used and why.

    Raises
    ------
    FileNotFoundError
        ``images`` is a folder that does not exist.
    ValidationError
        No images, or fewer than ``min_images`` usable ones (the message lists the others).

    Warns
    -----
    CalibrationWarning
        Once per skipped image, naming it.

    Examples
    --------
    Four pinhole photos of a 5 x 6 checkerboard (3 cm squares) made by warping its texture, and a
    blank photo:

    >>> import cv2, tempfile, warnings
    >>> from crossdomain.geometry.poses import look_at
    >>> cam = PinholeCamera(width=320, height=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0)
    >>> px, sq = 20, 0.03
    >>> j, i = np.mgrid[0:7 * px, 0:8 * px] // px           # 5 x 6 squares and a white margin
    >>> texture = np.where(((i + j) % 2 == 0) & (j >= 1) & (j <= 5) & (i >= 1) & (i <= 6), 0, 255).astype(np.uint8)
    >>> m, o = sq / px, sq / px / 2 - 2 * sq                # texture pixel -> board metres
    >>> board_from_texture = np.array([[m, 0, o], [0, m, o], [0, 0, 1]])
    >>> center = np.array([2 * sq, 1.5 * sq, 0.0])
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     for k in range(4):
    ...         a = np.pi / 2 * k
    ...         pose = look_at(center + [0.12 * np.cos(a), 0.12 * np.sin(a), -0.3], center, up=(0.0, -1.0, 0.0))
    ...         h = cam.K @ np.column_stack([pose.rotation[:, :2], pose.translation]) @ board_from_texture
    ...         _ = cv2.imwrite(f"{tmp}/view{k}.png", cv2.warpPerspective(texture, h, (320, 240), borderValue=255))
    ...     _ = cv2.imwrite(f"{tmp}/blank.png", np.full((240, 320), 255, np.uint8))
    ...     with warnings.catch_warnings(record=True):
    ...         warnings.simplefilter("always")
    ...         result = calibrate_images(tmp, Checkerboard(rows=5, cols=6, square_m=sq), distortion_terms=0,
    ...                                   progress=False)
    >>> abs(result.camera.fx - 300.0) < 2.0, abs(result.camera.cx - 160.0) < 1.0, result.rms_px < 0.1
    (True, True, True)
    >>> sorted(result.per_image_rms_px), result.skipped
    (['view0.png', 'view1.png', 'view2.png', 'view3.png'], {'blank.png': 'checkerboard of 5 x 6 squares not found'})
    """
    from tqdm import tqdm
    if not isinstance(pattern, (Checkerboard, Charuco)):
        raise ValidationError(f"pattern: expected a Checkerboard or Charuco, got {type(pattern).__name__}")
    min_images = positive_int(min_images, name="min_images")
    paths, where = _image_paths(images)
    plain = [p.name for p in paths]
    names = plain if len(set(plain)) == len(plain) else [str(p) for p in paths]
    detections: list[tuple[str, tuple[int, int], np.ndarray, np.ndarray]] = []
    skipped: dict[str, str] = {}
    for path, name in tqdm(list(zip(paths, names)), desc="calibrate", unit="image", disable=not progress):
        gray = read_gray(path)
        found = None if gray is None else pattern.detect(gray)
        if gray is None:
            skipped[name] = "not a readable image"
        elif found is None:
            skipped[name] = f"{pattern} not found"
        else:
            detections.append((name, (gray.shape[1], gray.shape[0]), found[0], found[1]))
    sizes = [d[1] for d in detections]
    size = max(dict.fromkeys(sizes), key=sizes.count) if sizes else None
    for name, s, _, _ in detections:
        if s != size:
            skipped[name] = f"size {s[0]}x{s[1]} differs from the other images' {size[0]}x{size[1]}"
    skipped = {n: skipped[n] for n in names if n in skipped}
    for name, reason in skipped.items():
        warnings.warn(f"{name}: {reason}; skipped", CalibrationWarning, stacklevel=2)
    used = [d for d in detections if d[1] == size]
    if len(used) < min_images:
        why = "; ".join(f"{r}: {listing([n for n, rr in skipped.items() if rr == r])}"
                        for r in dict.fromkeys(skipped.values()))
        raise ValidationError(f"images {where}: {len(used)} of {len(paths)} images usable, need at least "
                              f"{min_images}" + (f" ({why})" if why else ""))
    result = calibrate_points([d[2] for d in used], [d[3] for d in used], size, names=[d[0] for d in used],
                              distortion_terms=distortion_terms)
    return CalibrationResult(camera=result.camera, rms_px=result.rms_px, per_image_rms_px=result.per_image_rms_px,
                             cam_from_board=result.cam_from_board, skipped=skipped, std=result.std,
                             pattern=pattern.describe())

"""The ``crossdomain calibrate`` command and the ``crossdomain rig`` group.

They live in the calibration package, not in ``crossdomain.cli``, because nothing in crossdomain
may import calibration (an import-linter contract); ``crossdomain.cli.main`` names them in its
``SUBCOMMANDS`` table and imports them by name when they run. Bad input raises the toolkit's
errors, which ``crossdomain.cli.main.main`` turns into one line on stderr and exit code 2.
"""

from __future__ import annotations

import contextlib
import sys
import warnings
from pathlib import Path
from typing import Iterator

import click

from calibration._common import CalibrationWarning

_DISTORTION_HELP = ("OpenCV distortion coefficients to fit: 0 none, 4 k1 k2 p1 p2, 5 adds k3, "
                    "8 the rational model")


@contextlib.contextmanager
def _warnings_to_stderr() -> Iterator[None]:
    """Print the calibration's skip warnings as ``crossdomain: warning: ...`` lines, on success only
    (an error's own line already says what was skipped)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CalibrationWarning)
        yield
    for w in caught:
        if issubclass(w.category, CalibrationWarning):
            click.echo(f"crossdomain: warning: {w.message}", err=True)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _progress(no_progress: bool) -> bool:
    return not no_progress and sys.stderr.isatty()


@click.command("calibrate")
@click.argument("images_dir", type=click.Path(path_type=Path))
@click.option("--pattern", type=click.Choice(["checkerboard", "charuco"]), default="checkerboard", show_default=True,
              help="Calibration board.")
@click.option("--rows", type=int, required=True, help="Squares along the board's height (not inner corners).")
@click.option("--cols", type=int, required=True, help="Squares along the board's width (not inner corners).")
@click.option("--square-m", type=float, required=True, help="Side of one square in metres.")
@click.option("--marker-m", type=float, default=None, help="ChArUco: side of one ArUco marker in metres.")
@click.option("--dictionary", default="DICT_5X5_100", show_default=True, help="ChArUco: OpenCV ArUco dictionary.")
@click.option("--legacy", is_flag=True, help="ChArUco: pre-4.6 OpenCV layout (even row counts, calib.io boards).")
@click.option("--distortion", "distortion_terms", type=click.Choice(["0", "4", "5", "8"]), default="5",
              show_default=True, help=_DISTORTION_HELP)
@click.option("--min-images", type=int, default=3, show_default=True, help="Fewest usable images accepted.")
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True,
              help="Camera file to write (.json, .yaml or .yml).")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def calibrate(images_dir: Path, pattern: str, rows: int, cols: int, square_m: float, marker_m: float | None,
              dictionary: str, legacy: bool, distortion_terms: str, min_images: int, output: Path,
              no_progress: bool) -> None:
    """Calibrate a camera from photos of a checkerboard or ChArUco board in IMAGES_DIR.

    Writes the camera with its RMS and per-image reprojection errors; images where the board is
    not found are skipped with a warning.

    \f
    Examples
    --------
    >>> from click.testing import CliRunner
    >>> result = CliRunner().invoke(calibrate, ["photos", "--cols", "9", "--square-m", "0.025", "-o", "cam.json"])
    >>> result.exit_code, result.output.splitlines()[0], result.output.splitlines()[-1]
    (2, 'Usage: calibrate [OPTIONS] IMAGES_DIR', "Error: Missing option '--rows'.")
    """
    from calibration.intrinsics import Charuco, Checkerboard, calibrate_images
    from crossdomain.core.errors import ValidationError
    from crossdomain.io.cameras import write_camera

    if pattern == "charuco":
        if marker_m is None:
            raise ValidationError("--marker-m: required with --pattern charuco (the ArUco marker side in metres)")
        board = Charuco(rows=rows, cols=cols, square_m=square_m, marker_m=marker_m, dictionary=dictionary,
                        legacy=legacy)
    else:
        board = Checkerboard(rows=rows, cols=cols, square_m=square_m)
    with _warnings_to_stderr():
        result = calibrate_images(images_dir, board, min_images=min_images, distortion_terms=int(distortion_terms),
                                  progress=_progress(no_progress))
    write_camera(output, result.camera, metadata=result.metadata())
    cam = result.camera
    n_used, n_all = len(result.per_image_rms_px), len(result.per_image_rms_px) + len(result.skipped)
    click.echo(f"{output}: {cam.width}x{cam.height} camera from {n_used} of {n_all} images, "
               f"RMS {result.rms_px:.3f} px")
    click.echo(f"  fx {cam.fx:.3f}  fy {cam.fy:.3f}  cx {cam.cx:.3f}  cy {cam.cy:.3f}  distortion "
               f"{[round(d, 6) for d in cam.distortion] if cam.distortion else 'none'}")
    for name, rms in result.per_image_rms_px.items():
        click.echo(f"  {name}: {rms:.3f} px")


@click.group("rig")
def rig() -> None:
    """Build, inspect and refine rig files (per image: file name, camera, cam_from_world).

    \f
    Examples
    --------
    >>> from click.testing import CliRunner
    >>> result = CliRunner().invoke(rig, ["--help"])
    >>> result.exit_code, result.output.splitlines()[0]
    (0, 'Usage: rig [OPTIONS] COMMAND [ARGS]...')
    >>> sorted(rig.commands)
    ['from-colmap', 'from-mount', 'info', 'refine']
    """


@rig.command("from-colmap")
@click.argument("model_dir", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="Rig file to write.")
@click.option("--images", "images_dir", type=click.Path(path_type=Path), default=None,
              help="The model's image folder; every image must exist there.")
@click.option("--undistort-to", type=click.Path(path_type=Path), default=None,
              help="Write undistorted (pinhole) copies of the images here; the rig describes them.")
@click.option("--alpha", type=float, default=0.0, show_default=True,
              help="Undistortion: 0 crops to valid pixels, 1 keeps every source pixel.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def from_colmap(model_dir: Path, output: Path, images_dir: Path | None, undistort_to: Path | None, alpha: float,
                no_progress: bool) -> None:
    """Rig from a COLMAP sparse model folder (cameras, images, points3D as .bin or .txt).

    \f
    Examples
    --------
    A text model with one 64x48 pinhole camera and two images, written with pycolmap:

    >>> import numpy as np, pycolmap
    >>> from click.testing import CliRunner
    >>> model = pycolmap.Reconstruction()
    >>> camera = pycolmap.Camera.create_from_model_name(1, "PINHOLE", 50.0, 64, 48)
    >>> model.add_camera_with_trivial_rig(camera)
    >>> for image_id in (1, 2):
    ...     pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.zeros(3)), np.array([0.5 * image_id, 0.0, 0.0]))
    ...     model.add_image_with_trivial_frame(pycolmap.Image(name=f"im{image_id}.jpg", camera_id=1,
    ...                                                       image_id=image_id), pose)
    >>> import tempfile
    >>> runner = CliRunner()
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     Path(tmp, "sparse").mkdir()
    ...     model.write_text(f"{tmp}/sparse")
    ...     result = runner.invoke(from_colmap, [f"{tmp}/sparse", "-o", f"{tmp}/rig.json"])
    ...     missing = runner.invoke(from_colmap, [f"{tmp}/nothing", "-o", f"{tmp}/rig.json"])
    >>> result.exit_code, result.output.replace(f"{tmp}/", "").splitlines()[0]
    (0, 'rig.json: 2 images, 1 cameras from sparse')

    A missing folder raises, and ``crossdomain rig from-colmap`` prints it as one line and exits 2:

    >>> missing.exit_code, type(missing.exception).__name__, str(missing.exception).replace(f"{tmp}/", "")
    (1, 'FileNotFoundError', 'COLMAP model folder nothing does not exist')
    """
    from calibration.colmap import rig_from_colmap
    from crossdomain.io.cameras import write_rig
    with _warnings_to_stderr():
        result = rig_from_colmap(model_dir, images_dir=images_dir, undistort_to=undistort_to, alpha=alpha,
                                 progress=_progress(no_progress))
    write_rig(output, result)
    click.echo(f"{output}: {len(result)} images, {len(result.cameras)} cameras from {model_dir}"
               + (f", undistorted into {undistort_to}" if undistort_to else ""))


@rig.command("from-mount")
@click.option("--scans", type=click.Path(path_type=Path), required=True,
              help="Scan poses (world_from_scan): an .e57 file (scan headers) or a .csv "
                   "(scan,tx,ty,tz,qw,qx,qy,qz).")
@click.option("--mount", "mount_file", type=click.Path(path_type=Path), required=True,
              help="Mount file: the cameras on the scanner and their scan_from_cam.")
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="Rig file to write.")
@click.option("--image-name", default="{scan}_{mount}.jpg", show_default=True,
              help="Image file of a scan and a mount; fields {scan}, {mount}, {index}.")
@click.option("--images", "images_dir", type=click.Path(path_type=Path), default=None,
              help="Image folder; every image must exist there.")
@click.option("--skip-missing", is_flag=True, help="With --images: leave out views whose image is missing.")
def from_mount(scans: Path, mount_file: Path, output: Path, image_name: str, images_dir: Path | None,
               skip_missing: bool) -> None:
    """Rig of a camera mounted on a laser scanner: world_from_cam = world_from_scan @ scan_from_cam.

    \f
    Examples
    --------
    One camera 0.2 m above the scanner's centre, two scan positions:

    >>> import json
    >>> from click.testing import CliRunner
    >>> camera = {"width": 64, "height": 48, "fx": 50.0, "fy": 50.0, "cx": 31.5, "cy": 23.5}
    >>> mount = {"version": 1, "kind": "mount", "mounts": [{"name": "front", "camera": camera, "scan_from_cam":
    ...          {"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation": [0, 0, 0.2]}}]}
    >>> import tempfile
    >>> runner = CliRunner()
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     _ = Path(tmp, "mount.json").write_text(json.dumps(mount))
    ...     _ = Path(tmp, "scans.csv").write_text("scan,tx,ty,tz,qw,qx,qy,qz\\n"
    ...                                           "S1,10,20,1.5,1,0,0,0\\nS2,15,20,1.5,1,0,0,0\\n")
    ...     result = runner.invoke(from_mount, ["--scans", f"{tmp}/scans.csv", "--mount", f"{tmp}/mount.json",
    ...                                         "-o", f"{tmp}/rig.json"])
    >>> result.exit_code, result.output.replace(f"{tmp}/", "").splitlines()[0]
    (0, 'rig.json: 2 images from 2 scan positions and 1 mounted cameras')
    """
    from calibration.rig import read_mounts, read_scan_poses, rig_from_mount
    from crossdomain.io.cameras import write_rig
    poses = read_scan_poses(scans)
    mounts = read_mounts(mount_file)
    with _warnings_to_stderr():
        result = rig_from_mount(poses, mounts, image_name=image_name, images_dir=images_dir,
                                skip_missing=skip_missing)
    write_rig(output, result)
    click.echo(f"{output}: {len(result)} images from {len(poses)} scan positions and {len(mounts)} mounted cameras")


@rig.command("info")
@click.argument("rig_file", type=click.Path(path_type=Path))
@click.option("--images", "images_dir", type=click.Path(path_type=Path), default=None,
              help="Check that every image the rig names exists in this folder.")
def info(rig_file: Path, images_dir: Path | None) -> None:
    """Images, cameras and camera positions of a rig file.

    \f
    Examples
    --------
    >>> from click.testing import CliRunner
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.core.rigid import Rigid3
    >>> from crossdomain.io.cameras import Rig, RigView, write_rig
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> views = [RigView("a.png", cam, Rigid3.identity()),
    ...          RigView("b.png", cam, Rigid3.from_rotvec([0, 0, 0], translation=[-1, 0, 0]))]
    >>> import tempfile
    >>> runner = CliRunner()
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     _ = write_rig(f"{tmp}/rig.json", Rig(views))
    ...     result = runner.invoke(info, [f"{tmp}/rig.json"])
    >>> result.exit_code
    0
    >>> print(result.output.replace(f"{tmp}/", ""), end="")
    rig.json: 2 images, 1 cameras
      camera 1: PinholeCamera 4x3, 2 images
      camera centres: x 0.000 .. 1.000, y 0.000 .. 0.000, z 0.000 .. 0.000 m
    """
    import numpy as np

    from crossdomain.io.cameras import read_rig
    result = read_rig(rig_file, images_dir=images_dir)
    centres = np.array([v.cam_from_world.center for v in result])
    click.echo(f"{rig_file}: {len(result)} images, {len(result.cameras)} cameras"
               + (f", all present in {images_dir}" if images_dir is not None else ""))
    for cid, cam in result.cameras.items():
        users = sum(v.camera_id == cid for v in result)
        click.echo(f"  camera {cid}: {type(cam).__name__} {cam.width}x{cam.height}, {users} images")
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    click.echo(f"  camera centres: x {lo[0]:.3f} .. {hi[0]:.3f}, y {lo[1]:.3f} .. {hi[1]:.3f}, "
               f"z {lo[2]:.3f} .. {hi[2]:.3f} m")


@rig.command("refine")
@click.argument("rig_file", type=click.Path(path_type=Path))
@click.option("--image", "image_name", required=True, help="Name of the image whose pose is refined.")
@click.option("--pairs", type=click.Path(path_type=Path), required=True,
              help="CSV of picked point pairs: u,v,x,y,z (pixel, world point in metres).")
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True,
              help="Rig file to write with the refined pose (may be RIG_FILE itself).")
@click.option("--threshold-px", type=float, default=4.0, show_default=True, help="RANSAC inlier threshold.")
def refine(rig_file: Path, image_name: str, pairs: Path, output: Path, threshold_px: float) -> None:
    """Refine one image's pose from 2D-3D point pairs (RANSAC PnP + least squares).

    \f
    Examples
    --------
    Eight exact pairs of a camera at the origin; the rig's pose is 5 cm off:

    >>> import numpy as np
    >>> from click.testing import CliRunner
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.core.rigid import Rigid3
    >>> from crossdomain.io.cameras import Rig, RigView, read_rig, write_rig
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    >>> xyz = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.4, 0.4) for z in (2.0, 3.0)])
    >>> uv = 50.0 * xyz[:, :2] / xyz[:, 2:] + [31.5, 23.5]
    >>> rows = "u,v,x,y,z\\n" + "".join(",".join(f"{v:.9g}" for v in row) + "\\n" for row in np.hstack([uv, xyz]))
    >>> import tempfile
    >>> runner = CliRunner()
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     off = Rig([RigView("a.png", cam, Rigid3.from_rotvec([0, 0, 0], translation=[0.05, 0, 0]))])
    ...     _ = write_rig(f"{tmp}/rig.json", off)
    ...     _ = Path(tmp, "pairs.csv").write_text(rows)
    ...     result = runner.invoke(refine, [f"{tmp}/rig.json", "--image", "a.png", "--pairs", f"{tmp}/pairs.csv",
    ...                                     "-o", f"{tmp}/out.json"])
    ...     refined = read_rig(f"{tmp}/out.json").view("a.png").cam_from_world
    >>> result.exit_code, result.output.replace(f"{tmp}/", "").splitlines()[0]
    (0, 'out.json: a.png: 8 of 8 pairs inliers, reprojection RMS 1.062 px before, 0.000 px after')
    >>> np.round(refined.translation, 6).tolist()
    [0.0, 0.0, 0.0]
    """
    from calibration.registration import read_correspondences, refine_pose
    from crossdomain.io.cameras import Rig, RigView, read_rig, write_rig
    from crossdomain.core.camera import PinholeCamera
    from crossdomain.core.errors import ValidationError

    current = read_rig(rig_file)
    view = current.view(image_name)
    if not isinstance(view.camera, PinholeCamera):
        raise ValidationError(f"--image {image_name}: its camera is {type(view.camera).__name__}, expected pinhole")
    points, pixels = read_correspondences(pairs)
    est = refine_pose(points, pixels, view.camera, cam_from_world_init=view.cam_from_world, threshold_px=threshold_px)
    views = [RigView(v.name, v.camera, est.cam_from_world, v.camera_id) if v.name == image_name else v
             for v in current]
    metadata = dict(current.metadata)
    metadata.setdefault("refined", {})[image_name] = {
        "pairs": str(pairs), "inliers": est.n_inliers, "correspondences": int(est.inliers.size),
        "rms_before_px": est.rms_before_px, "rms_after_px": est.rms_after_px}
    write_rig(output, Rig(tuple(views), metadata=metadata))
    click.echo(f"{output}: {image_name}: {est.n_inliers} of {est.inliers.size} pairs inliers, reprojection RMS "
               f"{est.rms_before_px:.3f} px before, {est.rms_after_px:.3f} px after")


# click commands are objects, not functions, so doctest would not find the Examples in their docstrings
__test__ = {name: command.callback for name, command in
            (("calibrate", calibrate), ("rig", rig), ("from_colmap", from_colmap), ("from_mount", from_mount),
             ("info", info), ("refine", refine))}

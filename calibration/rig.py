"""Cameras mounted on a laser scanner: one rig view per scan position and mounted camera.

A camera bolted to a scanner keeps its pose relative to the scanner, ``scan_from_cam`` (the
*mount* calibration). At every scan position the scanner's registration gives
``world_from_scan``, so each photo's pose is

    world_from_cam = world_from_scan @ scan_from_cam,  cam_from_world = inverse(world_from_cam).

Scan poses come from E57 headers (each scan's ``pose``, which maps scan-local points into the
file's coordinate system; a scan without a pose is at the identity, as the E57 standard says)
or from a CSV with one row per scan position::

    scan,tx,ty,tz,qw,qx,qy,qz
    station_01,512340.20,5403210.75,102.31,0.9659258,0,0,0.2588190

``world_from_scan``: translation in metres, unit quaternion (w, x, y, z) as E57 and COLMAP store
it (normalised on reading). Extra columns are ignored; blank lines and lines starting with ``#``
are skipped.

Mounts live in a mount file (JSON or YAML)::

    {"version": 1, "kind": "mount",
     "mounts": [{"name": "front", "camera": "camera.json",
                 "scan_from_cam": {"rotation": [[...], [...], [...]], "translation": [0.0, 0.0, 0.21]}}]}

``camera`` is a camera mapping (as in a camera file) or the path of a camera file, relative to
the mount file's folder.
"""

from __future__ import annotations

import csv
import os
import string
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from calibration._common import CalibrationWarning, listing
from crossdomain.core.camera import Camera, OrthographicCamera, PinholeCamera, camera_from_dict
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.io.cameras import Rig, RigView, check_images, read_camera, read_document, write_document

#: Schema version of mount files.
MOUNT_FILE_VERSION = 1

#: Columns a scan-pose CSV must have.
SCAN_CSV_COLUMNS = ("scan", "tx", "ty", "tz", "qw", "qx", "qy", "qz")


@dataclass(frozen=True, eq=False)
class Mount:
    """A camera fixed to the scanner.

    Parameters
    ----------
    name : the mount's name (used in image names and as the rig's camera id).
    camera : the mounted camera's intrinsics.
    scan_from_cam : camera frame -> scanner frame, metres.

    Examples
    --------
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    >>> mount = Mount("front", cam, Rigid3.from_rotvec([0, 0, 0], [0, 0, 0.21]))
    >>> mount.name, mount.scan_from_cam.translation.tolist()
    ('front', [0.0, 0.0, 0.21])
    >>> Mount("", cam, Rigid3.identity())
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: name: expected a non-empty string, got ''
    """

    name: str
    camera: Camera
    scan_from_cam: Rigid3

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValidationError(f"name: expected a non-empty string, got {self.name!r}")
        if not isinstance(self.camera, (PinholeCamera, OrthographicCamera)):
            raise ValidationError(f"camera: expected a PinholeCamera, got {type(self.camera).__name__}")
        if not isinstance(self.scan_from_cam, Rigid3):
            raise ValidationError(f"scan_from_cam: expected a Rigid3, got {type(self.scan_from_cam).__name__}")


# mount files -------------------------------------------------------------------------------------
def read_mounts(path: str | os.PathLike) -> list[Mount]:
    """Read a mount file (``.json``, ``.yaml`` or ``.yml``; schema in the module docstring).

    Raises
    ------
    FileNotFoundError
        No such mount file, or a camera file it names is missing.
    FileFormatError
        A missing key, a wrong type, a bad transform, duplicate mount names.

    Examples
    --------
    >>> import tempfile
    >>> import json, tempfile
    >>> camera = {"width": 64, "height": 48, "fx": 50.0, "fy": 50.0, "cx": 31.5, "cy": 23.5}
    >>> front = {"name": "front", "camera": camera,
    ...          "scan_from_cam": {"rotation": np.eye(3).tolist(), "translation": [0, 0, 0.21]}}
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = Path(tmp) / "mount.json"
    ...     _ = path.write_text(json.dumps({"version": 1, "kind": "mount", "mounts": [front]}))
    ...     mounts = read_mounts(path)
    ...     del front["scan_from_cam"]
    ...     _ = path.write_text(json.dumps({"version": 1, "kind": "mount", "mounts": [front]}))
    ...     try:
    ...         read_mounts(path)
    ...     except FileFormatError as exc:
    ...         print(str(exc).replace(tmp, "TMP"))
    TMP/mount.json: mounts[0]: missing key(s) 'scan_from_cam'
    >>> [(m.name, m.camera.width, m.scan_from_cam.translation.tolist()) for m in mounts]
    [('front', 64, [0.0, 0.0, 0.21])]
    """
    p, doc = read_document(path, kind="mount", newest_version=MOUNT_FILE_VERSION)
    items = doc.get("mounts")
    if not isinstance(items, list) or not items:
        raise FileFormatError(f"{p}: 'mounts' must be a non-empty list of mounts, got {items!r:.60}")
    mounts: list[Mount] = []
    for i, item in enumerate(items):
        where = f"{p}: mounts[{i}]"
        if not isinstance(item, dict):
            raise FileFormatError(f"{where}: expected a mapping, got {type(item).__name__}")
        missing = [k for k in ("name", "camera", "scan_from_cam") if k not in item]
        if missing:
            raise FileFormatError(f"{where}: missing key(s) {', '.join(repr(k) for k in missing)}")
        name = item["name"]
        if not isinstance(name, str) or not name:
            raise FileFormatError(f"{where}: 'name' must be a non-empty string, got {name!r}")
        if any(m.name == name for m in mounts):
            raise FileFormatError(f"{where}: mount name {name!r} used twice")
        cam = item["camera"]
        try:
            if isinstance(cam, str):
                camera = read_camera(p.parent / cam)
            elif isinstance(cam, dict):
                camera = camera_from_dict(cam)
            else:
                raise FileFormatError(f"'camera' must be a camera mapping or a camera file path, got {cam!r:.60}")
            scan_from_cam = Rigid3.from_dict(item["scan_from_cam"])
        except (ValidationError, TypeError) as exc:
            raise FileFormatError(f"{where} ({name!r}): {exc}") from None
        mounts.append(Mount(name, camera, scan_from_cam))
    return mounts


def write_mounts(path: str | os.PathLike, mounts: Sequence[Mount]) -> Path:
    """Write mounts atomically as a mount file, cameras inline.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "mount.json"
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    >>> _ = write_mounts(path, [Mount("front", cam, Rigid3.from_rotvec([0, 0, 0], [0, 0, 0.2]))])
    >>> [(m.name, m.scan_from_cam.translation.tolist()) for m in read_mounts(path)]
    [('front', [0.0, 0.0, 0.2])]
    """
    mounts = list(mounts)
    if not mounts or not all(isinstance(m, Mount) for m in mounts):
        raise ValidationError("mounts: expected a non-empty sequence of Mount")
    doc = {"version": MOUNT_FILE_VERSION, "kind": "mount",
           "mounts": [{"name": m.name, "camera": m.camera.to_dict(), "scan_from_cam": m.scan_from_cam.to_dict()}
                      for m in mounts]}
    return write_document(path, doc)


# scan poses --------------------------------------------------------------------------------------
def read_scan_poses(path: str | os.PathLike) -> dict[str, Rigid3]:
    """``world_from_scan`` per scan name from an ``.e57`` file's headers or a ``.csv``, in file order.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     text = "scan,tx,ty,tz,qw,qx,qy,qz\\nA,10,20,1.5,1,0,0,0\\nB,0,0,0,1,0,0,0\\n"
    ...     _ = (Path(tmp) / "scans.csv").write_text(text)
    ...     poses = read_scan_poses(Path(tmp) / "scans.csv")
    >>> list(poses), poses["A"].translation.tolist()
    (['A', 'B'], [10.0, 20.0, 1.5])
    >>> read_scan_poses("poses.txt")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.UnsupportedFormatError: poses.txt: scan poses are read from .e57 or .csv files, got '.txt'
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".e57":
        return read_scan_poses_e57(p)
    if suffix == ".csv":
        return read_scan_poses_csv(p)
    raise UnsupportedFormatError(f"{p}: scan poses are read from .e57 or .csv files, got {p.suffix!r}")


def read_scan_poses_e57(path: str | os.PathLike) -> dict[str, Rigid3]:
    """``world_from_scan`` of every scan in an E57 file, from the scan headers (no points are read).

    Scans without a name are called ``scan000``, ``scan001``, ... by their index.

    Raises
    ------
    FileNotFoundError
        No such file.
    FileFormatError
        Not an E57 file, no scans, duplicate scan names, a bad pose.

    Examples
    --------
    An E57 file with a named scan at (10, 20, 1.5) and an unnamed one, written with pye57:

    >>> import tempfile, pye57
    >>> xyz = {"cartesianX": np.zeros(3), "cartesianY": np.zeros(3), "cartesianZ": np.arange(3.0)}
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     e57 = pye57.E57(f"{tmp}/scans.e57", mode="w")
    ...     e57.write_scan_raw(xyz, name="station_A", rotation=np.array([1.0, 0, 0, 0]),
    ...                        translation=np.array([10.0, 20.0, 1.5]))
    ...     e57.write_scan_raw(xyz, name="")
    ...     e57.close()
    ...     poses = read_scan_poses_e57(f"{tmp}/scans.e57")
    >>> list(poses), poses["station_A"].translation.tolist()
    (['station_A', 'scan001'], [10.0, 20.0, 1.5])
    """
    import pye57
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"E57 file {p} does not exist")
    try:
        e57 = pye57.E57(str(p))
    except pye57.libe57.E57Exception as exc:
        raise FileFormatError(f"{p}: not a readable E57 file ({str(exc).strip().splitlines()[0]})") from None
    poses: dict[str, Rigid3] = {}
    try:
        if e57.scan_count == 0:
            raise FileFormatError(f"{p}: the E57 file holds no scans")
        for i in range(e57.scan_count):
            header = e57.get_header(i)
            name = header["name"].value() if header.node.isDefined("name") else ""
            name = name or f"scan{i:03d}"
            if name in poses:
                raise FileFormatError(f"{p}: scan name {name!r} used by two scans; scan poses need unique names")
            try:
                poses[name] = Rigid3.from_quaternion(np.asarray(header.rotation, dtype=float),
                                                     np.asarray(header.translation, dtype=float))
            except ValidationError as exc:
                raise FileFormatError(f"{p}: scan {name!r} pose: {exc}") from None
    finally:
        e57.close()
    return poses


def read_scan_poses_csv(path: str | os.PathLike) -> dict[str, Rigid3]:
    """``world_from_scan`` per scan from a CSV with columns :data:`SCAN_CSV_COLUMNS`.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "scans.csv"
    >>> _ = path.write_text("scan,tx,ty,tz,qw,qx,qy,qz\\nA,10,20,1.5,1,0,0,0\\n")
    >>> read_scan_poses_csv(path)["A"].translation.tolist()
    [10.0, 20.0, 1.5]
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"scan pose file {p} does not exist")
    with p.open(newline="", encoding="utf-8") as f:
        lines = [(n, line) for n, line in enumerate(f, start=1) if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise FileFormatError(f"{p}: empty; expected a header {','.join(SCAN_CSV_COLUMNS)} and one row per scan")
    reader = csv.reader([line for _, line in lines])
    header = [h.strip() for h in next(reader)]
    missing = [c for c in SCAN_CSV_COLUMNS if c not in header]
    if missing:
        raise FileFormatError(f"{p}: missing column(s) {', '.join(missing)}; the header is {','.join(header)}")
    col = {c: header.index(c) for c in SCAN_CSV_COLUMNS}
    poses: dict[str, Rigid3] = {}
    for (lineno, _), row in zip(lines[1:], reader):
        if len(row) < len(header):
            raise FileFormatError(f"{p}: line {lineno}: {len(row)} fields, the header has {len(header)}")
        name = row[col["scan"]].strip()
        if not name:
            raise FileFormatError(f"{p}: line {lineno}: empty scan name")
        if name in poses:
            raise FileFormatError(f"{p}: line {lineno}: scan {name!r} listed twice")
        try:
            values = {c: float(row[col[c]]) for c in SCAN_CSV_COLUMNS[1:]}
        except ValueError:
            bad = next(c for c in SCAN_CSV_COLUMNS[1:] if not _is_float(row[col[c]]))
            raise FileFormatError(f"{p}: line {lineno}: column {bad} is {row[col[bad]]!r}, expected a number") from None
        try:
            poses[name] = Rigid3.from_quaternion([values["qw"], values["qx"], values["qy"], values["qz"]],
                                                 [values["tx"], values["ty"], values["tz"]])
        except ValidationError as exc:
            raise FileFormatError(f"{p}: line {lineno}: {exc}") from None
    if not poses:
        raise FileFormatError(f"{p}: a header but no scan rows")
    return poses


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# the rig -----------------------------------------------------------------------------------------
def _check_pattern(image_name: str, n_mounts: int) -> None:
    fields = {f for _, f, _, _ in string.Formatter().parse(image_name) if f is not None}
    unknown = fields - {"scan", "mount", "index"}
    if unknown:
        raise ValidationError(f"image_name {image_name!r}: unknown field(s) {sorted(unknown)}; "
                              "use {scan}, {mount} and {index}")
    if not fields & {"scan", "index"}:
        raise ValidationError(f"image_name {image_name!r}: needs {{scan}} or {{index}} to tell scan positions apart")
    if n_mounts > 1 and "mount" not in fields:
        raise ValidationError(f"image_name {image_name!r}: needs {{mount}} with {n_mounts} mounted cameras")


def rig_from_mount(world_from_scan: Mapping[str, Rigid3], mounts: Sequence[Mount], *,
                   image_name: str = "{scan}_{mount}.jpg", images_dir: str | os.PathLike | None = None,
                   skip_missing: bool = False) -> Rig:
    """One view per scan position and mount: ``world_from_cam = world_from_scan @ scan_from_cam``.

    Parameters
    ----------
    world_from_scan : scan name -> scanner pose (e.g. from :func:`read_scan_poses`), in order.
    mounts : the cameras on the scanner.
    image_name : the image file of a scan and mount, a format string with ``{scan}`` (the scan
        name), ``{mount}`` (the mount name) and ``{index}`` (the scan's position, from 0).
    images_dir : when given, the images must exist in this folder.
    skip_missing : with ``images_dir``, leave out views whose image is missing (with a warning)
        instead of raising.

    Returns
    -------
    Rig; the camera id of each view is its mount's name.

    Examples
    --------
    >>> cam = PinholeCamera(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)
    >>> mount = Mount("front", cam, Rigid3.from_rotvec([0, 0, 0], [0.0, 0.0, 0.2]))
    >>> scans = {"s1": Rigid3.from_rotvec([0, 0, 0], [10.0, 0.0, 0.0])}
    >>> rig = rig_from_mount(scans, [mount])
    >>> rig.names, rig.view("s1_front.jpg").world_from_cam.translation.tolist()
    (['s1_front.jpg'], [10.0, 0.0, 0.2])
    """
    mounts = list(mounts)
    if not mounts or not all(isinstance(m, Mount) for m in mounts):
        raise ValidationError("mounts: expected a non-empty sequence of Mount")
    if not world_from_scan:
        raise ValidationError("world_from_scan: expected at least one scan pose, got none")
    _check_pattern(image_name, len(mounts))
    views = []
    for index, (scan, pose) in enumerate(world_from_scan.items()):
        if not isinstance(pose, Rigid3):
            raise ValidationError(f"world_from_scan[{scan!r}]: expected a Rigid3, got {type(pose).__name__}")
        for m in mounts:
            name = image_name.format(scan=scan, mount=m.name, index=index)
            views.append(RigView(name, m.camera, (pose @ m.scan_from_cam).inverse(), m.name))
    if images_dir is not None:
        names = [v.name for v in views]
        if skip_missing:
            d = Path(images_dir)
            if not d.is_dir():
                raise FileNotFoundError(f"images folder {d} does not exist")
            missing = [n for n in names if not (d / n).is_file()]
            if missing:
                warnings.warn(f"{len(missing)} of {len(names)} images not found in {d}, left out: {listing(missing)}",
                              CalibrationWarning, stacklevel=2)
            views = [v for v in views if v.name not in set(missing)]
            if not views:
                raise FileNotFoundError(f"none of the {len(names)} images ({listing(names)}) is in {d}")
        else:
            check_images(names, images_dir, what="rig from mount")
    metadata = {"source": "mount", "scans": list(world_from_scan), "mounts": [m.name for m in mounts],
                "image_name": image_name}
    return Rig(tuple(views), metadata=metadata)

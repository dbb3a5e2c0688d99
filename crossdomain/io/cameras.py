"""Camera and rig files (JSON or YAML, by the file's suffix).

Two documented, versioned schemas (see docs/calibration.md for examples):

**camera file** — one camera::

    {"version": 1, "kind": "camera",
     "camera": {"model": "pinhole", "width": 640, "height": 480,
                "fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5,
                "distortion": [k1, k2, p1, p2, k3]},        # optional, OpenCV order
     "metadata": {...}}                                      # optional, free-form

``camera`` is ``PinholeCamera.to_dict()`` / ``OrthographicCamera.to_dict()``; pixel coordinates
follow OpenCV (centre of the top-left pixel at (0, 0)). :func:`read_camera` also reads Open3D's
``PinholeCameraIntrinsic`` JSON (``width``, ``height``, column-major ``intrinsic_matrix``).

**rig file** — the views a label transfer uses: per image, its file name, its camera (cameras
are shared by id) and its pose::

    {"version": 1, "kind": "rig",
     "cameras": {"<id>": {camera as above}, ...},
     "images": [{"name": "IMG_0001.JPG", "camera": "<id>",
                 "cam_from_world": {"rotation": [[...], [...], [...]], "translation": [tx, ty, tz]}},
                ...],
     "metadata": {...}}

``name`` is a path relative to the images folder the rig is used with; ``cam_from_world`` maps
world coordinates (metres) into the camera frame (``Rigid3.to_dict()``; a 4x4 ``"matrix"`` is
accepted too).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from crossdomain.core.camera import Camera, OrthographicCamera, PinholeCamera, camera_from_dict
from crossdomain.core.errors import FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.io.atomic import write_atomic

#: Schema version written by :func:`write_camera`; readers accept versions up to this one.
CAMERA_FILE_VERSION = 1
#: Schema version written by :func:`write_rig`; readers accept versions up to this one.
RIG_FILE_VERSION = 1

_JSON_SUFFIXES = (".json",)
_YAML_SUFFIXES = (".yaml", ".yml")
_MAX_LISTED = 5


# documents ----------------------------------------------------------------------------------------
def _format(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix in _JSON_SUFFIXES:
        return "json"
    if suffix in _YAML_SUFFIXES:
        return "yaml"
    raise UnsupportedFormatError(
        f"{path}: suffix {path.suffix!r} not supported; expected one of {_JSON_SUFFIXES + _YAML_SUFFIXES}")


def _load(path: str | os.PathLike, what: str) -> tuple[Path, dict]:
    p = Path(path)
    fmt = _format(p)
    if not p.exists():
        raise FileNotFoundError(f"{what} file {p} does not exist")
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder, expected a {what} file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(f"{p}: not a UTF-8 text file, expected a {what} file (JSON or YAML)") from None
    if not text.strip():
        raise FileFormatError(f"{p}: empty file, expected a {what} file")
    if fmt == "json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FileFormatError(f"{p}: not valid JSON (line {exc.lineno} column {exc.colno}: {exc.msg})") from None
    else:
        import yaml
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise FileFormatError(f"{p}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(doc, dict):
        raise FileFormatError(f"{p}: expected a mapping at the top level, got {type(doc).__name__}")
    return p, doc


def _check_header(p: Path, doc: dict, kind: str, newest: int) -> None:
    if "version" not in doc:
        raise FileFormatError(f"{p}: missing key 'version' (a {kind} file starts with \"version\": {newest})")
    version = doc["version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise FileFormatError(f"{p}: 'version' must be an integer, got {version!r}")
    if version < 1 or version > newest:
        raise UnsupportedFormatError(f"{p}: {kind} file version {version}; this reader knows versions 1 to {newest}")
    got = doc.get("kind")
    if got != kind:
        raise FileFormatError(f"{p}: 'kind' is {got!r}, expected {kind!r}")
    if "metadata" in doc and not isinstance(doc["metadata"], dict):
        raise FileFormatError(f"{p}: 'metadata' must be a mapping, got {type(doc['metadata']).__name__}")


def _camera(value: Any, where: str) -> Camera:
    if not isinstance(value, dict):
        raise FileFormatError(f"{where}: expected a camera mapping, got {type(value).__name__}")
    try:
        return camera_from_dict(value)
    except (ValidationError, TypeError) as exc:
        raise FileFormatError(f"{where}: {exc}") from None


def _pose(value: Any, where: str) -> Rigid3:
    try:
        return Rigid3.from_dict(value)
    except (ValidationError, TypeError) as exc:
        raise FileFormatError(f"{where}: {exc}") from None


def _json_text(value: Any, indent: str = "") -> str:
    """JSON with two-space indents, lists of numbers on one line (matrix rows stay readable)."""
    inner = indent + "  "
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(str(k))}: {_json_text(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(value, list):
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            return json.dumps(value, allow_nan=False)
        return "[\n" + ",\n".join(inner + _json_text(v, inner) for v in value) + "\n" + indent + "]"
    return json.dumps(value, allow_nan=False)


def _dump(path: Path, doc: dict) -> Path:
    if _format(path) == "json":
        text = _json_text(doc)
    else:
        import yaml
        text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    return write_atomic(path, lambda tmp: tmp.write_text(text + "\n", encoding="utf-8"))


def _plain(value: Any, where: str) -> Any:
    """Metadata as JSON-able builtins (numpy scalars and arrays become numbers and lists)."""
    import numpy as np
    if isinstance(value, dict):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, where) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if value is None or isinstance(value, (str, int, float, bool)):
        if isinstance(value, float) and not np.isfinite(value):
            raise ValidationError(f"{where}: {value} cannot be written to a camera/rig file")
        return value
    raise ValidationError(f"{where}: {type(value).__name__} cannot be written to a camera/rig file")


def read_document(path: str | os.PathLike, *, kind: str, newest_version: int) -> tuple[Path, dict]:
    """Load a versioned JSON/YAML document whose ``kind`` is ``kind`` (camera, rig, mount, ...).

    Returns the path and the top-level mapping after checking ``version`` (1 to
    ``newest_version``), ``kind`` and, when present, that ``metadata`` is a mapping.

    Examples
    --------
    >>> import tempfile
    >>> mount = Path(tempfile.mkdtemp()) / "mount.json"
    >>> _ = write_document(mount, {"version": 1, "kind": "mount", "height_m": 1.5})
    >>> read_document(mount, kind="mount", newest_version=1)[1]["height_m"]
    1.5
    """
    p, doc = _load(path, kind)
    _check_header(p, doc, kind, newest_version)
    return p, doc


def write_document(path: str | os.PathLike, doc: Mapping) -> Path:
    """Write a mapping atomically as JSON or YAML (by the suffix), matrix rows on one line.

    Examples
    --------
    >>> import tempfile
    >>> out = write_document(Path(tempfile.mkdtemp()) / "doc.yaml", {"version": 1, "kind": "note", "rows": [[1, 0], [0, 1]]})
    >>> print(out.read_text().strip())
    version: 1
    kind: note
    rows:
    - [1, 0]
    - [0, 1]
    """
    p = Path(path)
    _format(p)
    return _dump(p, dict(doc))


# camera files ------------------------------------------------------------------------------------
def read_camera(path: str | os.PathLike) -> Camera:
    """Read a camera file (``.json``, ``.yaml`` or ``.yml``).

    Parameters
    ----------
    path : a camera file in the schema of this module, or an Open3D ``PinholeCameraIntrinsic``
        JSON (``width``, ``height`` and a column-major 9-element ``intrinsic_matrix``).

    Returns
    -------
    PinholeCamera or OrthographicCamera

    Raises
    ------
    FileNotFoundError
        No such file.
    FileFormatError
        Invalid JSON/YAML, a missing key, a value of the wrong type.
    UnsupportedFormatError
        Another suffix, or a version newer than :data:`CAMERA_FILE_VERSION`.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "camera.json"
    >>> cam = PinholeCamera(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)
    >>> _ = write_camera(path, cam, metadata={"source": "example"})
    >>> read_camera(path) == cam, read_camera_metadata(path)
    (True, {'source': 'example'})
    """
    p, doc = _load(path, "camera")
    if "version" not in doc and "intrinsic_matrix" in doc:
        return _open3d_camera(p, doc)
    _check_header(p, doc, "camera", CAMERA_FILE_VERSION)
    if "camera" not in doc:
        raise FileFormatError(f"{p}: missing key 'camera'")
    return _camera(doc["camera"], f"{p}: camera")


def read_camera_metadata(path: str | os.PathLike) -> dict:
    """The ``metadata`` mapping of a camera file ({} when it has none).

    Examples
    --------
    >>> import tempfile
    >>> bare = Path(tempfile.mkdtemp()) / "bare.yaml"
    >>> _ = write_camera(bare, PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0))
    >>> read_camera_metadata(bare)
    {}
    """
    p, doc = _load(path, "camera")
    if "version" not in doc and "intrinsic_matrix" in doc:
        return {}
    _check_header(p, doc, "camera", CAMERA_FILE_VERSION)
    return dict(doc.get("metadata", {}))


def _open3d_camera(p: Path, doc: dict) -> PinholeCamera:
    import numpy as np
    missing = [k for k in ("width", "height") if k not in doc]
    if missing:
        raise FileFormatError(f"{p}: Open3D intrinsic file without {', '.join(missing)}")
    k = np.asarray(doc["intrinsic_matrix"], dtype=float) if isinstance(doc["intrinsic_matrix"], list) else None
    if k is None or k.shape != (9,):
        raise FileFormatError(f"{p}: 'intrinsic_matrix' must be a list of 9 numbers (column-major 3x3)")
    try:
        return PinholeCamera.from_K(k.reshape(3, 3).T, doc["width"], doc["height"])
    except ValidationError as exc:
        raise FileFormatError(f"{p}: {exc}") from None


def write_camera(path: str | os.PathLike, camera: Camera, *, metadata: Mapping | None = None) -> Path:
    """Write ``camera`` atomically as a camera file (JSON or YAML by the suffix).

    Parameters
    ----------
    path : destination ``.json``, ``.yaml`` or ``.yml``; its folder must exist.
    camera : PinholeCamera or OrthographicCamera.
    metadata : free-form mapping stored beside the camera (e.g. calibration errors).

    Returns
    -------
    Path of the written file.

    Examples
    --------
    >>> import tempfile
    >>> import numpy as np
    >>> ortho = OrthographicCamera(width=4, height=3, m_per_px=0.5, cx=1.5, cy=1.0)
    >>> written = write_camera(Path(tempfile.mkdtemp()) / "top.json", ortho, metadata={"rmse_px": np.float64(0.25)})
    >>> written.name, read_camera_metadata(written)
    ('top.json', {'rmse_px': 0.25})
    """
    if not isinstance(camera, (PinholeCamera, OrthographicCamera)):
        raise ValidationError(f"camera: expected a PinholeCamera or OrthographicCamera, got {type(camera).__name__}")
    p = Path(path)
    _format(p)
    doc: dict = {"version": CAMERA_FILE_VERSION, "kind": "camera", "camera": camera.to_dict()}
    if metadata:
        doc["metadata"] = _plain(dict(metadata), "metadata")
    return _dump(p, doc)


# rig files ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RigView:
    """One image of a rig: its file name, its camera and its pose.

    Parameters
    ----------
    name : image path relative to the rig's images folder.
    camera : the image's camera.
    cam_from_world : world (metres) -> camera frame.
    camera_id : id under which the camera is stored in the rig file; None lets :class:`Rig`
        share one id between views whose cameras are equal.

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> view = RigView("left.png", cam, Rigid3.from_rotvec([0, 0, 0], translation=[0, 0, 2]), camera_id=7)
    >>> view.camera_id, view.world_from_cam.translation.tolist()
    ('7', [0.0, 0.0, -2.0])
    """

    name: str
    camera: Camera
    cam_from_world: Rigid3
    camera_id: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValidationError(f"name: expected a non-empty string, got {self.name!r}")
        if not isinstance(self.camera, (PinholeCamera, OrthographicCamera)):
            raise ValidationError(f"camera: expected a PinholeCamera or OrthographicCamera, got {type(self.camera).__name__}")
        if not isinstance(self.cam_from_world, Rigid3):
            raise ValidationError(f"cam_from_world: expected a Rigid3, got {type(self.cam_from_world).__name__}")
        if self.camera_id is not None:
            if isinstance(self.camera_id, bool) or not isinstance(self.camera_id, (str, int)) or str(self.camera_id) == "":
                raise ValidationError(f"camera_id: expected a non-empty string, got {self.camera_id!r}")
            object.__setattr__(self, "camera_id", str(self.camera_id))

    @property
    def world_from_cam(self) -> Rigid3:
        """Inverse of :attr:`cam_from_world` (the camera's pose in the world)."""
        return self.cam_from_world.inverse()


@dataclass(frozen=True, eq=False)
class Rig:
    """Views with unique image names, and the rig's metadata.

    Camera ids are settled on construction: views without a ``camera_id`` get the id of an
    equal camera already in the rig, or the next free integer id (``"1"``, ``"2"``, ...).

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> rig = Rig([RigView("a.png", cam, Rigid3.identity()),
    ...            RigView("b.png", cam, Rigid3.from_rotvec([0, 0, 0], translation=[1, 0, 0]))])
    >>> len(rig), rig.names, sorted(rig.cameras)
    (2, ['a.png', 'b.png'], ['1'])
    >>> rig.view("b.png").cam_from_world.translation.tolist()
    [1.0, 0.0, 0.0]
    """

    views: tuple[RigView, ...]
    metadata: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:
        views = tuple(self.views)
        if not views:
            raise ValidationError("views: a rig needs at least one view, got 0")
        for i, v in enumerate(views):
            if not isinstance(v, RigView):
                raise ValidationError(f"views[{i}]: expected a RigView, got {type(v).__name__}")
        seen: dict[str, int] = {}
        for i, v in enumerate(views):
            if v.name in seen:
                raise ValidationError(f"views[{i}]: image name {v.name!r} already used by views[{seen[v.name]}]")
            seen[v.name] = i
        object.__setattr__(self, "views", _settle_camera_ids(views))
        if not isinstance(self.metadata, Mapping):
            raise ValidationError(f"metadata: expected a mapping, got {type(self.metadata).__name__}")
        object.__setattr__(self, "metadata", dict(self.metadata))

    def __len__(self) -> int:
        return len(self.views)

    def __iter__(self) -> Iterator[RigView]:
        return iter(self.views)

    @property
    def names(self) -> list[str]:
        """Image names in rig order."""
        return [v.name for v in self.views]

    @property
    def cameras(self) -> dict[str, Camera]:
        """Camera id -> camera, in order of first use."""
        return {v.camera_id: v.camera for v in self.views}

    def view(self, name: str) -> RigView:
        """The view of image ``name``."""
        for v in self.views:
            if v.name == name:
                return v
        raise ValidationError(f"name: no image {name!r} in the rig (it has {_listing(self.names)})")


def _settle_camera_ids(views: tuple[RigView, ...]) -> tuple[RigView, ...]:
    by_id: dict[str, Camera] = {}
    for i, v in enumerate(views):
        if v.camera_id is None:
            continue
        if v.camera_id in by_id and by_id[v.camera_id] != v.camera:
            raise ValidationError(f"views[{i}] ({v.name!r}): camera id {v.camera_id!r} names two different cameras")
        by_id[v.camera_id] = v.camera
    out = []
    next_id = 1
    for v in views:
        if v.camera_id is None:
            cid = next((k for k, c in by_id.items() if c == v.camera), None)
            if cid is None:
                while str(next_id) in by_id:
                    next_id += 1
                cid = str(next_id)
                by_id[cid] = v.camera
            v = RigView(v.name, v.camera, v.cam_from_world, cid)
        out.append(v)
    return tuple(out)


def _listing(names: Sequence[str]) -> str:
    shown = ", ".join(repr(n) for n in names[:_MAX_LISTED])
    return shown + (f" and {len(names) - _MAX_LISTED} more" if len(names) > _MAX_LISTED else "")


def check_images(names: Sequence[str], images_dir: str | os.PathLike, *, what: str = "rig") -> None:
    """Raise FileNotFoundError (one line, the first few names) unless every image exists.

    Parameters
    ----------
    names : image names relative to ``images_dir``.
    images_dir : the folder the names are relative to.
    what : what names the images, for the message (``"rig.json"``).

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "a.png").write_bytes(b"")
    >>> check_images(["a.png"], folder)
    >>> try:
    ...     check_images(["a.png", "b.png"], folder, what="rig.json")
    ... except FileNotFoundError as exc:
    ...     print(str(exc).split(" in ")[0], str(exc).split(": ")[-1])
    rig.json: 1 of 2 images not found 'b.png'
    """
    d = Path(images_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"images folder {d} does not exist")
    missing = [n for n in names if not (d / n).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{what}: {len(missing)} of {len(names)} images not found in {d}: {_listing(missing)}")


def read_rig(path: str | os.PathLike, *, images_dir: str | os.PathLike | None = None) -> Rig:
    """Read a rig file (``.json``, ``.yaml`` or ``.yml``).

    Parameters
    ----------
    path : the rig file.
    images_dir : when given, every image the rig names must exist under this folder.

    Returns
    -------
    Rig, views in file order.

    Raises
    ------
    FileNotFoundError
        No such rig file, or (with ``images_dir``) images the rig names that are missing.
    FileFormatError
        Invalid JSON/YAML, a missing key, a wrong type, an unknown camera id, a bad pose.
    UnsupportedFormatError
        Another suffix, or a version newer than :data:`RIG_FILE_VERSION`.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "rig.yaml"
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> _ = write_rig(path, Rig([RigView("a.png", cam, Rigid3.identity())], metadata={"source": "doc"}))
    >>> rig = read_rig(path)
    >>> rig.names, rig.view("a.png").camera == cam, rig.metadata
    (['a.png'], True, {'source': 'doc'})
    """
    p, doc = _load(path, "rig")
    _check_header(p, doc, "rig", RIG_FILE_VERSION)
    for key in ("cameras", "images"):
        if key not in doc:
            raise FileFormatError(f"{p}: missing key {key!r}")
    if not isinstance(doc["cameras"], dict):
        raise FileFormatError(f"{p}: 'cameras' must be a mapping of id -> camera, got {type(doc['cameras']).__name__}")
    cameras = {str(cid): _camera(c, f"{p}: cameras[{cid!r}]") for cid, c in doc["cameras"].items()}
    images = doc["images"]
    if not isinstance(images, list):
        raise FileFormatError(f"{p}: 'images' must be a list, got {type(images).__name__}")
    if not images:
        raise FileFormatError(f"{p}: 'images' is empty; a rig needs at least one image")
    views = []
    names: dict[str, int] = {}
    for i, item in enumerate(images):
        where = f"{p}: images[{i}]"
        if not isinstance(item, dict):
            raise FileFormatError(f"{where}: expected a mapping, got {type(item).__name__}")
        missing = [k for k in ("name", "camera", "cam_from_world") if k not in item]
        if missing:
            raise FileFormatError(f"{where}: missing key(s) {', '.join(repr(k) for k in missing)}")
        name = item["name"]
        if not isinstance(name, str) or not name:
            raise FileFormatError(f"{where}: 'name' must be a non-empty string, got {name!r}")
        where = f"{where} ({name!r})"
        if name in names:
            raise FileFormatError(f"{where}: name already used by images[{names[name]}]")
        names[name] = i
        cid = item["camera"]
        if isinstance(cid, bool) or not isinstance(cid, (str, int)):
            raise FileFormatError(f"{where}: 'camera' must be a camera id (string), got {cid!r}")
        if str(cid) not in cameras:
            raise FileFormatError(f"{where}: camera id {str(cid)!r} is not in 'cameras' (ids: {sorted(cameras)})")
        pose = _pose(item["cam_from_world"], f"{where}: cam_from_world")
        views.append(RigView(name, cameras[str(cid)], pose, str(cid)))
    if images_dir is not None:
        check_images(list(names), images_dir, what=str(p))
    return Rig(tuple(views), metadata=doc.get("metadata", {}))


def write_rig(path: str | os.PathLike, rig: Rig | Sequence[RigView]) -> Path:
    """Write a rig atomically (JSON or YAML by the suffix); cameras are stored once per id.

    Parameters
    ----------
    path : destination ``.json``, ``.yaml`` or ``.yml``; its folder must exist.
    rig : a :class:`Rig`, or a sequence of :class:`RigView` (written without metadata).

    Returns
    -------
    Path of the written file.

    Examples
    --------
    >>> import json, tempfile
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> views = [RigView(n, cam, Rigid3.identity()) for n in ("a.png", "b.png")]
    >>> doc = json.loads(write_rig(Path(tempfile.mkdtemp()) / "rig.json", views).read_text())
    >>> sorted(doc["cameras"]), [im["camera"] for im in doc["images"]]
    (['1'], ['1', '1'])
    """
    if not isinstance(rig, Rig):
        rig = Rig(tuple(rig))
    p = Path(path)
    _format(p)
    doc: dict = {
        "version": RIG_FILE_VERSION,
        "kind": "rig",
        "cameras": {cid: cam.to_dict() for cid, cam in rig.cameras.items()},
        "images": [{"name": v.name, "camera": v.camera_id, "cam_from_world": v.cam_from_world.to_dict()}
                   for v in rig.views],
    }
    if rig.metadata:
        doc["metadata"] = _plain(dict(rig.metadata), "metadata")
    return _dump(p, doc)

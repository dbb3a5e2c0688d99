"""The record of a run: ``run.json`` beside a run's outputs, read by ``crossdomain report``.

Every run command writes one manifest describing what it made, so that the report (and any
other tool) can find the labelled cloud, the class map, the photos with their cameras, poses
and masks, the metrics, the config, the pictures and the timings without guessing file names.
Paths inside the manifest are relative to the manifest's folder, so a run folder can be moved
or copied as a whole.

Schema (``"format": "crossdomain-run/1"``)::

    command      str                       "demo", "transfer", "prelabel-rgbd", ...
    version      str                       toolkit version that wrote it
    created      str                       UTC time, ISO 8601
    cloud        str | null                labelled cloud file (fields ``labels`` and others)
    class_map    {names, colors, asprs_codes?}
    inputs       [{path, points?, views?, crs?, role?}]
                                           what the run read; a path that exists is stored
                                           relative to the manifest's folder
    settings     {name: value}             how the run was configured (transfer: the segmenter
                                           SPEC, the visibility mode used, the classes, mask
                                           values, remap, voting options), shown on the page
    views        [{name, camera, cam_from_world, image?, mask?, mask_source?, report?}]
                                           camera: PinholeCamera.to_dict(); cam_from_world:
                                           Rigid3.to_dict(); image / mask: thumbnails written
                                           by :func:`write_view_thumbnails`; report: the line
                                           the command printed for the view (visibility)
    metrics      str | null                metrics JSON file
    config       str | null                config file (YAML / JSON)
    pictures     [{file, title}]           PNGs of the run
    timings_s    {stage: seconds}
    notes        [str]                     anything a reader must know (e.g. resumed votes)
    tables       [{title, columns, rows}]  further tables (per frame, per lane, per scan, ...)
    up           [x, y, z]                 the cloud's up direction for viewers ([0, 0, 1]
                                           for surveys and lidar, [0, -1, 0] for clouds in an
                                           OpenCV camera frame)
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io.atomic import write_atomic

RUN_FORMAT = "crossdomain-run/1"
#: Longest side of the photo / mask thumbnails a run keeps for its report, in pixels.
THUMBNAIL_MAX_PX = 640


def _relative(path: str | os.PathLike | None, folder: Path) -> str | None:
    if path is None:
        return None
    p = Path(path)
    try:
        return os.path.relpath(p.resolve(), folder.resolve())
    except ValueError:  # another drive (Windows)
        return str(p.resolve())


def view_entry(view: Any, *, image: str | os.PathLike | None = None, mask: str | os.PathLike | None = None,
               mask_source: str | None = None, report: str | None = None) -> dict:
    """Manifest entry of one view (an object with ``name``, ``camera``, ``cam_from_world``);
    ``report``: what the run printed for it (points seen and labelled, how visibility was decided).

    Examples
    --------
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.core.rigid import Rigid3
    >>> from crossdomain.io.cameras import RigView
    >>> view = RigView("cam0/000001.png", PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0),
    ...                Rigid3.identity())
    >>> entry = view_entry(view, mask="thumbs/cam0__000001.mask.png", mask_source="segformer", report="12 seen")
    >>> sorted(entry), entry["camera"]["width"]
    (['cam_from_world', 'camera', 'mask', 'mask_source', 'name', 'report'], 4)
    """
    entry: dict = {"name": str(view.name), "camera": view.camera.to_dict(),
                   "cam_from_world": view.cam_from_world.to_dict()}
    if image is not None:
        entry["image"] = image
    if mask is not None:
        entry["mask"] = mask
    if mask_source is not None:
        entry["mask_source"] = mask_source
    if report is not None:
        entry["report"] = str(report)
    return entry


def write_view_thumbnails(folder: str | os.PathLike, name: str, image_rgb: np.ndarray | None, labels: np.ndarray,
                          class_map: Any, *, max_px: int = THUMBNAIL_MAX_PX) -> tuple[Path | None, Path]:
    """Write a JPEG thumbnail of a photo and a PNG of its mask in class colours into ``folder``.

    Parameters
    ----------
    image_rgb : (H, W, 3) uint8 RGB photo, or None when the photo is not at hand.
    labels : (H, W) int class ids of the photo, -1 = unlabelled (drawn black).
    class_map : ClassMap giving the colours.
    max_px : longest side of both thumbnails; smaller images are kept at their size.

    Returns
    -------
    (photo path or None, mask path). File names come from ``name`` with path separators
    replaced, so views ``cam0/000001.png`` and ``cam1/000001.png`` do not collide.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core.classmap import ClassMap
    >>> from crossdomain.io.images import read_image
    >>> thumbs = Path(tempfile.mkdtemp()) / "thumbs"
    >>> photo, mask = write_view_thumbnails(thumbs, "cam0/000001.png", np.zeros((30, 40, 3), np.uint8),
    ...                                     np.zeros((30, 40), np.int32), ClassMap(("ground", "pole")), max_px=8)
    >>> photo.name, mask.name, read_image(mask).shape
    ('cam0__000001.png.jpg', 'cam0__000001.png.mask.png', (6, 8, 3))
    """
    import cv2

    from crossdomain.io.images import write_image

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    stem = str(name).replace("/", "__").replace("\\", "__")
    labels = np.asarray(labels)
    h, w = labels.shape
    scale = min(1.0, max_px / max(h, w))
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    mask_rgb = class_map.colorize(labels)
    if scale < 1.0:
        mask_rgb = cv2.resize(mask_rgb, size, interpolation=cv2.INTER_NEAREST)
    mask_path = write_image(out / f"{stem}.mask.png", mask_rgb)
    photo_path = None
    if image_rgb is not None:
        img = np.asarray(image_rgb)
        if scale < 1.0:
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        photo_path = write_image(out / f"{stem}.jpg", img, jpeg_quality=85)
    return photo_path, mask_path


def write_run_manifest(path: str | os.PathLike, *, command: str, class_map: Any, cloud: str | os.PathLike | None,
                       inputs: Sequence[dict] = (), views: Sequence[dict] = (),
                       metrics: str | os.PathLike | None = None, config: str | os.PathLike | None = None,
                       pictures: Sequence[tuple[str | os.PathLike, str]] = (),
                       timings_s: dict[str, float] | None = None, notes: Sequence[str] = (),
                       tables: Sequence[dict] = (), up: Sequence[float] = (0.0, 0.0, 1.0),
                       settings: dict | None = None) -> Path:
    """Write a run manifest (JSON, atomically); file paths are stored relative to its folder
    (inputs too, when they name an existing file or folder).

    ``views`` entries come from :func:`view_entry`; their ``image`` / ``mask`` paths are made
    relative here. ``pictures`` are ``(png_path, title)`` pairs; ``tables`` are
    ``{"title": str, "columns": [str], "rows": [[value, ...]]}``.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core.classmap import ClassMap
    >>> d = Path(tempfile.mkdtemp())
    >>> p = write_run_manifest(d / "run.json", command="demo", class_map=ClassMap(("background", "deck")),
    ...                        cloud=d / "labelled.ply", timings_s={"voting": 1.5})
    >>> m = read_run_manifest(p)
    >>> m["cloud"], m["class_map"]["names"], m["timings_s"]
    ('labelled.ply', ['background', 'deck'], {'voting': 1.5})
    """
    from crossdomain import __version__

    path = Path(path)
    folder = path.parent
    rel_views = []
    for v in views:
        v = dict(v)
        for key in ("image", "mask"):
            if v.get(key) is not None:
                v[key] = _relative(v[key], folder)
        rel_views.append(v)
    doc = {
        "format": RUN_FORMAT,
        "command": command,
        "version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "cloud": _relative(cloud, folder),
        "class_map": class_map.to_dict(),
        "inputs": [_relative_input(i, folder) for i in inputs],
        "settings": {str(k): _plain_setting(v) for k, v in (settings or {}).items()},
        "views": rel_views,
        "metrics": _relative(metrics, folder),
        "config": _relative(config, folder),
        "pictures": [{"file": _relative(f, folder), "title": str(t)} for f, t in pictures],
        "timings_s": {k: round(float(s), 3) for k, s in (timings_s or {}).items()},
        "notes": [str(n) for n in notes],
        "tables": [{"title": str(t["title"]), "columns": [str(c) for c in t["columns"]],
                    "rows": [list(r) for r in t["rows"]]} for t in tables],
        "up": [float(u) for u in up],
    }
    return write_atomic(path, lambda tmp: tmp.write_text(json.dumps(doc, indent=2)))


def _relative_input(entry: dict, folder: Path) -> dict:
    entry = dict(entry)
    path = entry.get("path")
    if path is not None and Path(path).exists():
        entry["path"] = _relative(path, folder)
    return entry


def _plain_setting(value: Any) -> Any:
    """A setting as JSON: numbers, strings, None, lists and dicts of those; anything else as text."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, dict):
        return {str(k): _plain_setting(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_setting(v) for v in value]
    return str(value)


def find_run_manifest(run: str | os.PathLike) -> Path:
    """The manifest of a run: ``run`` itself when it is a file, else the one ``*run.json`` in the folder.

    Raises
    ------
    FileNotFoundError
        No such path, or a folder with no manifest.
    ValidationError
        A folder with several manifests (name the one you mean).

    Examples
    --------
    >>> import tempfile
    >>> run = Path(tempfile.mkdtemp())
    >>> _ = (run / "transfer.run.json").write_text("{}")
    >>> find_run_manifest(run).name
    'transfer.run.json'
    >>> _ = (run / "run.json").write_text("{}")
    >>> try:
    ...     find_run_manifest(run)
    ... except ValidationError as exc:
    ...     print(str(exc).split(": ", 1)[1])
    holds 2 run manifests (run.json, transfer.run.json); pass the one you mean
    """
    p = Path(run)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    if p.is_file():
        return p
    found = sorted(p.glob("*run.json"))
    if not found:
        raise FileNotFoundError(f"{p}: no run manifest (run.json) in this folder; is it the output folder of a "
                                "crossdomain run (demo, transfer, ...)?")
    if len(found) > 1:
        raise ValidationError(f"{p}: holds {len(found)} run manifests ({', '.join(f.name for f in found)}); "
                              "pass the one you mean")
    return found[0]


def read_run_manifest(path: str | os.PathLike) -> dict:
    """Read and check a run manifest; paths stay relative (resolve them against its folder).

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core.classmap import ClassMap
    >>> out = Path(tempfile.mkdtemp())
    >>> _ = write_run_manifest(out / "run.json", command="transfer", class_map=ClassMap(("ground",)),
    ...                        cloud=out / "clouds" / "labelled.las", notes=["resumed votes"])
    >>> manifest = read_run_manifest(out)
    >>> manifest["command"], Path(manifest["cloud"]).as_posix(), manifest["notes"]
    ('transfer', 'clouds/labelled.las', ['resumed votes'])
    >>> _ = (out / "run.json").write_text('{"format": "other/2"}')
    >>> read_run_manifest(out)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.FileFormatError: ...run.json: not a run manifest (format 'other/2', expected 'crossdomain-run/1')
    """
    p = find_run_manifest(path)
    try:
        doc = json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{p}: not a run manifest (invalid JSON: {exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != RUN_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FileFormatError(f"{p}: not a run manifest (format {got!r}, expected {RUN_FORMAT!r})")
    for key in ("command", "class_map", "views", "pictures", "timings_s", "inputs", "notes"):
        if key not in doc:
            raise FileFormatError(f"{p}: run manifest without {key!r}")
    if not isinstance(doc["views"], list):
        raise ValidationError(f"{p}: 'views' must be a list")
    return doc


__all__ = ["RUN_FORMAT", "THUMBNAIL_MAX_PX", "find_run_manifest", "read_run_manifest", "view_entry",
           "write_run_manifest", "write_view_thumbnails"]

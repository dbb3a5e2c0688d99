"""Pre-labelling an RGB-D dataset with GPCP: frame discovery per dataset layout, resumable runs.

Layouts that :func:`discover_frames` reads (FRAMES_DIR is the folder given):

=========  =====================================================================================
format     layout
=========  =====================================================================================
plain      ``color/`` (or ``rgb/``, ``image/``) and ``depth/``, paired by file stem
           (Redwood / Open3D: ``color/00000.jpg`` + ``depth/00000.png``); a ``camera*.json``
           in FRAMES_DIR is the camera when none is given. Frame name: the stem.
tum        ``rgb/`` + ``depth/`` of one TUM RGB-D sequence, paired by nearest timestamp within
           ``max_time_difference_s`` (0.02 s, TUM's ``associate.py``), from ``rgb.txt`` /
           ``depth.txt`` when present, else from the file names (``<timestamp>.png``).
           Frame name: the colour timestamp.
sunrgbd    every folder below FRAMES_DIR that holds ``image/`` and ``depth/`` (or
           ``depth_bfx/``, SUN RGB-D's filled depth; ``sun_depth`` picks) and usually
           ``intrinsics.txt``. Frame name: the folder's path below FRAMES_DIR, ``/`` -> ``__``.
nyu        every folder below FRAMES_DIR with raw Kinect dumps ``r-<t>-<n>.ppm`` (colour) and
           ``d-<t>-<n>.pgm`` (depth), paired by nearest timestamp as for tum. Frame name: the
           folder path and the colour file's stem. Raw NYU depth is not registered to colour:
           GPCP needs ``assume_registered`` (colour pixel (r, c) taken for depth pixel (r, c),
           off by the 25 mm baseline, about f b / z = 7 px at 2 m).
=========  =====================================================================================

A run writes, into the output folder, one labelled PLY per frame (``<name>.ply``: camera-frame
``x y z`` in metres, ``red green blue`` (class colours or the photo's), ``scalar_label``,
``scalar_confidence``, ``scalar_row``, ``scalar_col``), optionally ``<name>.png`` (a render of the
labelled cloud), ``summary.csv`` (one row per frame, rewritten after every frame) and
``prelabel.json`` (the settings). A frame whose PLY exists is skipped, so an interrupted run
resumes where it stopped; every file is written atomically (a crash leaves no half file), and
the PNG is written before the PLY. A folder written with other settings is refused.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import CrossdomainError, FileFormatError, ValidationError
from crossdomain.io.rgbd import FORMATS
from crossdomain.pipelines.rgbd.gpcp import GPCPConfig

COLOR_DIRS = ("color", "rgb", "image")
COLOR_EXTENSIONS = (".png", ".jpg", ".jpeg", ".ppm", ".bmp", ".tif", ".tiff")
SUMMARY_COLUMNS = ("name", "status", "color", "depth", "time_difference_s", "points", "labelled", "agreement",
                   "agreement_all", "hole_fraction", "seconds", "message")
_NYU = re.compile(r"^([rd])-(\d+(?:\.\d+)?)-(\d+)$")


@dataclass(frozen=True)
class FramePair:
    """One colour + depth pair: its name (the output file stem), paths, and for timestamp-paired
    formats the time between the two images in seconds (else None).

    Examples
    --------
    A TUM sequence whose depth image came 10 ms after the colour image:

    >>> import tempfile
    >>> from crossdomain.io.rgbd import RGBDFrame, write_rgbd
    >>> d = Path(tempfile.mkdtemp()); (d / "rgb").mkdir(); (d / "depth").mkdir()
    >>> cam = PinholeCamera(width=2, height=1, fx=1.0, fy=1.0, cx=0.5, cy=0.0)
    >>> frame = RGBDFrame(np.zeros((1, 2, 3), np.uint8), np.ones((1, 2), np.float32), cam)
    >>> _ = write_rgbd(frame, d / "rgb" / "1.000.png", d / "depth" / "1.010.png", format="tum")
    >>> [pair] = discover_frames(d, format="tum")
    >>> pair.name, pair.color.name, pair.depth.name, round(pair.time_difference_s, 3)
    ('1.000', '1.000.png', '1.010.png', 0.01)
    """

    name: str
    color: Path
    depth: Path
    time_difference_s: float | None = None


def associate_timestamps(first: Sequence[float], second: Sequence[float], *,
                         max_difference_s: float = 0.02) -> list[tuple[int, int]]:
    """Pairs (i, j) of timestamps less than ``max_difference_s`` apart, each used once.

    TUM's ``associate.py``: all candidate pairs sorted by their difference, taken greedily
    when both ends are still free; returned sorted by ``i``. KD-free: each ``first`` timestamp
    looks only at the window of ``second`` within the limit (binary search).

    Examples
    --------
    >>> associate_timestamps([0.0, 0.033, 0.066], [0.01, 0.04, 0.5])
    [(0, 0), (1, 1)]
    """
    a = np.asarray(first, dtype=np.float64)
    b = np.asarray(second, dtype=np.float64)
    order = np.argsort(b, kind="stable")
    sb = b[order]
    cand: list[tuple[float, int, int]] = []
    lo = np.searchsorted(sb, a - max_difference_s, side="left")
    hi = np.searchsorted(sb, a + max_difference_s, side="right")
    for i in range(a.size):
        for k in range(lo[i], hi[i]):
            d = abs(a[i] - sb[k])
            if d < max_difference_s:
                cand.append((d, i, int(order[k])))
    cand.sort()
    used_a, used_b, pairs = set(), set(), []
    for _, i, j in cand:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    return sorted(pairs)


def read_timestamp_list(path: str | os.PathLike) -> list[tuple[float, str]]:
    """A TUM list file (``rgb.txt``, ``depth.txt``): ``timestamp filename`` lines, ``#`` comments.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "rgb.txt"
    >>> _ = p.write_text("# color images\\n1305031102.175304 rgb/1305031102.175304.png\\n")
    >>> read_timestamp_list(p)
    [(1305031102.175304, 'rgb/1305031102.175304.png')]
    """
    p = Path(path)
    out = []
    for number, line in enumerate(p.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            out.append((float(parts[0]), parts[1]))
        except (ValueError, IndexError):
            raise FileFormatError(f"{p}:{number}: expected 'timestamp filename', got {line!r:.80}") from None
    return out


def _files(folder: Path, extensions: Sequence[str]) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in extensions
                  and not p.name.startswith("."))


def _stamped(folder: Path, extensions: Sequence[str]) -> list[tuple[float, Path]]:
    out = []
    for p in _files(folder, extensions):
        try:
            out.append((float(p.stem), p))
        except ValueError:
            continue
    return out


def _pair_by_time(colors: list[tuple[float, Path]], depths: list[tuple[float, Path]], max_dt: float,
                  name: Any) -> list[FramePair]:
    pairs = associate_timestamps([t for t, _ in colors], [t for t, _ in depths], max_difference_s=max_dt)
    return [FramePair(name(colors[i][1]), colors[i][1], depths[j][1], abs(colors[i][0] - depths[j][0]))
            for i, j in pairs]


def _plain(root: Path) -> list[FramePair]:
    color_dir = next((root / d for d in COLOR_DIRS if (root / d).is_dir()), None)
    if color_dir is None or not (root / "depth").is_dir():
        raise ValidationError(f"{root}: the plain layout needs a colour folder ({' or '.join(COLOR_DIRS)}) "
                              "and a depth/ folder")
    depths = {p.stem: p for p in _files(root / "depth", (".png",))}
    return [FramePair(c.stem, c, depths[c.stem]) for c in _files(color_dir, COLOR_EXTENSIONS) if c.stem in depths]


def _tum(root: Path, max_dt: float) -> list[FramePair]:
    if (root / "rgb.txt").is_file() and (root / "depth.txt").is_file():
        colors = [(t, root / f) for t, f in read_timestamp_list(root / "rgb.txt")]
        depths = [(t, root / f) for t, f in read_timestamp_list(root / "depth.txt")]
    elif (root / "rgb").is_dir() and (root / "depth").is_dir():
        colors, depths = _stamped(root / "rgb", (".png",)), _stamped(root / "depth", (".png",))
    else:
        raise ValidationError(f"{root}: the tum layout needs rgb/ and depth/ folders (or rgb.txt and depth.txt)")
    return _pair_by_time(colors, depths, max_dt, lambda p: p.stem)


def _relative_name(root: Path, folder: Path) -> str:
    rel = folder.relative_to(root).as_posix()
    return folder.name if rel == "." else rel.replace("/", "__")


def _sunrgbd(root: Path, sun_depth: str) -> list[FramePair]:
    frames = []
    folders = [root] + sorted(p for p in root.rglob("*") if p.is_dir())
    for folder in folders:
        image = folder / "image"
        depth_dirs = [folder / sun_depth] + [folder / d for d in ("depth", "depth_bfx") if d != sun_depth]
        depth = next((d for d in depth_dirs if d.is_dir()), None)
        if not image.is_dir() or depth is None:
            continue
        colors, depths = _files(image, COLOR_EXTENSIONS), _files(depth, (".png",))
        if len(colors) != 1 or len(depths) != 1:
            raise FileFormatError(f"{folder}: a SUN RGB-D frame folder holds one image and one depth PNG, "
                                  f"found {len(colors)} in image/ and {len(depths)} in {depth.name}/")
        frames.append(FramePair(_relative_name(root, folder), colors[0], depths[0]))
    return frames


def _nyu(root: Path, max_dt: float) -> list[FramePair]:
    frames = []
    for folder in [root] + sorted(p for p in root.rglob("*") if p.is_dir()):
        colors, depths = [], []
        for p in _files(folder, (".ppm", ".pgm")):
            m = _NYU.match(p.stem)
            if m:
                (colors if m.group(1) == "r" else depths).append((float(m.group(2)), p))
        prefix = "" if folder == root else _relative_name(root, folder) + "__"
        frames += _pair_by_time(colors, depths, max_dt, lambda p: prefix + p.stem)
    return frames


def discover_frames(frames_dir: str | os.PathLike, *, format: str = "plain", max_time_difference_s: float = 0.02,
                    sun_depth: str = "depth") -> list[FramePair]:
    """The colour + depth pairs of a dataset folder (layouts in the module docstring), by name.

    Parameters
    ----------
    frames_dir : the dataset folder.
    format : ``plain``, ``tum``, ``sunrgbd`` or ``nyu``.
    max_time_difference_s : tum / nyu: largest time between a paired colour and depth image.
    sun_depth : sunrgbd: ``"depth"`` (raw) or ``"depth_bfx"`` (filled); the other is used when
        a frame lacks it.

    Returns
    -------
    list of FramePair sorted by name.

    Raises
    ------
    FileNotFoundError
        No such folder.
    ValidationError
        Unknown format, a folder that is not in the format's layout, no frame found, two
        frames of one name.

    Examples
    --------
    Pairs are found by file stem (the files are not read here); a photo without depth is left out:

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp()); (d / "color").mkdir(); (d / "depth").mkdir()
    >>> for p in ("color/00000.jpg", "depth/00000.png", "color/00001.jpg", "depth/00002.png"):
    ...     _ = (d / p).write_bytes(b"")
    >>> [(f.name, f.color.name, f.depth.name, f.time_difference_s) for f in discover_frames(d)]
    [('00000', '00000.jpg', '00000.png', None)]
    >>> discover_frames(d, format="tum")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: ...: the tum layout needs rgb/ and depth/ folders (or rgb.txt and depth.txt)
    """
    root = Path(frames_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such folder")
    if format not in FORMATS:
        raise ValidationError(f"format {format!r}: expected one of {list(FORMATS)}")
    if sun_depth not in ("depth", "depth_bfx"):
        raise ValidationError(f"sun_depth: expected 'depth' or 'depth_bfx', got {sun_depth!r}")
    if not max_time_difference_s > 0:
        raise ValidationError(f"max_time_difference_s: expected a value > 0, got {max_time_difference_s}")
    if format == "plain":
        frames = _plain(root)
    elif format == "tum":
        frames = _tum(root, max_time_difference_s)
    elif format == "sunrgbd":
        frames = _sunrgbd(root, sun_depth)
    else:
        frames = _nyu(root, max_time_difference_s)
    if not frames:
        raise ValidationError(f"{root}: no {format} frames found (expected layout: see 'crossdomain prelabel-rgbd --help')")
    names = [f.name for f in frames]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValidationError(f"{root}: several frames named {dup[:3]}")
    return sorted(frames, key=lambda f: f.name)


def default_camera(frames_dir: str | os.PathLike) -> PinholeCamera | None:
    """The camera of a plain dataset folder: its only ``camera*.json`` (our camera file or an
    Open3D intrinsic JSON), None when there is none.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.io.cameras import write_camera
    >>> d = Path(tempfile.mkdtemp())
    >>> print(default_camera(d))
    None
    >>> cam = PinholeCamera(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)
    >>> _ = write_camera(d / "camera.json", cam)
    >>> default_camera(d) == cam
    True
    """
    from crossdomain.io.cameras import read_camera

    found = sorted(Path(frames_dir).glob("camera*.json"))
    if len(found) != 1:
        return None
    camera = read_camera(found[0])
    if not isinstance(camera, PinholeCamera):
        raise ValidationError(f"{found[0]}: expected a pinhole camera, got {type(camera).__name__}")
    return camera


@dataclass(frozen=True)
class PrelabelOptions:
    """What a pre-labelling run does besides GPCP (echoed into ``prelabel.json``).

    Attributes
    ----------
    format : dataset layout (module docstring).
    gpcp : the GPCP settings.
    color_by : PLY colours: ``"labels"`` (class palette, unlabelled black) or ``"rgb"`` (photo).
    render_png : also write ``<name>.png``, the labelled cloud seen from beside the sensor.
    agreement : segment the real photo too and report the agreement (twice the segmenter time).
    assume_registered : use colour pixel (r, c) for depth pixel (r, c) in frames that are not
        registered (raw NYU).
    depth_units_per_m : plain format: depth values per metre (None: 1000, millimetres).
    max_time_difference_s, sun_depth : see :func:`discover_frames`.

    Examples
    --------
    >>> opts = PrelabelOptions(format="tum", color_by="rgb")
    >>> opts.gpcp.radius_px, opts.to_dict()["color_by"]
    (1, 'rgb')
    >>> PrelabelOptions(color_by="class")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: color_by: expected 'labels' or 'rgb', got 'class'
    """

    format: str = "plain"
    gpcp: GPCPConfig = field(default_factory=GPCPConfig)
    color_by: str = "labels"
    render_png: bool = False
    agreement: bool = True
    assume_registered: bool = False
    depth_units_per_m: float | None = None
    max_time_difference_s: float = 0.02
    sun_depth: str = "depth"

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise ValidationError(f"format {self.format!r}: expected one of {list(FORMATS)}")
        if self.color_by not in ("labels", "rgb"):
            raise ValidationError(f"color_by: expected 'labels' or 'rgb', got {self.color_by!r}")

    def to_dict(self) -> dict:
        from crossdomain.io.config import config_to_dict
        return config_to_dict(self)


@dataclass(eq=False)
class PrelabelSummary:
    """Rows of ``summary.csv`` (one dict per frame, :data:`SUMMARY_COLUMNS`) and the counts.

    Examples
    --------
    :func:`prelabel_dataset` returns one (its example shows a run); ``rows`` are ``summary.csv``'s:

    >>> summary = PrelabelSummary(rows=[{"name": "00000", "status": "labelled"},
    ...                                 {"name": "00001", "status": "failed", "message": "no depth"}],
    ...                           written=1, skipped=0, failed=1)
    >>> [row["status"] for row in summary.rows], summary.written + summary.skipped + summary.failed
    (['labelled', 'failed'], 2)
    """

    rows: list[dict]
    written: int
    skipped: int
    failed: int


def _read_summary(path: Path) -> dict[str, dict]:
    if not path.is_file():
        return {}
    with path.open(newline="") as f:
        return {row["name"]: row for row in csv.DictReader(f) if row.get("name")}


def _write_summary(path: Path, rows: list[dict]) -> None:
    from crossdomain.io.atomic import write_atomic

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(SUMMARY_COLUMNS), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in SUMMARY_COLUMNS})
    text = buf.getvalue()
    write_atomic(path, lambda tmp: tmp.write_text(text))


def _settings(options: PrelabelOptions, segmenter: Any, segmenter_spec: str | None,
              camera: PinholeCamera | None) -> dict:
    opts = options.to_dict()
    opts.pop("render_png")
    return {"version": 1, "kind": "prelabel", "segmenter": segmenter_spec or getattr(segmenter, "name", None),
            "class_map": segmenter.class_map.to_dict(), "options": opts,
            "camera": None if camera is None else camera.to_dict()}


def _check_settings(path: Path, settings: dict) -> None:
    from crossdomain.io.atomic import write_atomic

    text = json.dumps(settings, indent=2) + "\n"
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise FileFormatError(f"{path}: not valid JSON ({exc})") from None
        if old != json.loads(text):
            changed = sorted(k for k in set(old) | set(settings) if old.get(k) != json.loads(text).get(k))
            raise ValidationError(f"{path.parent}: holds a run with other settings ({', '.join(changed)} differ); "
                                  "use another output folder or delete that one")
        return
    write_atomic(path, lambda tmp: tmp.write_text(text))


def prelabel_frame(pair: FramePair, segmenter: Any, out_dir: str | os.PathLike, *,
                   options: PrelabelOptions = PrelabelOptions(), camera: PinholeCamera | None = None) -> dict:
    """GPCP on one frame; writes ``<name>.png`` (when asked) and then ``<name>.ply``.

    Returns
    -------
    The summary row of the frame (:data:`SUMMARY_COLUMNS`).

    Examples
    --------
    One TUM frame (depth 5000 units per metre) of a 4x3 camera, red on the left:

    >>> import tempfile
    >>> from crossdomain.io.rgbd import RGBDFrame, write_rgbd
    >>> from crossdomain.segmenters.callable import segmenter_from_object
    >>> from crossdomain.core.classmap import ClassMap
    >>> d = Path(tempfile.mkdtemp())
    >>> cam = PinholeCamera(width=4, height=3, fx=4.0, fy=4.0, cx=1.5, cy=1.0)
    >>> photo = np.zeros((3, 4, 3), np.uint8); photo[:, :2, 0] = 200
    >>> pair = FramePair("t0", *write_rgbd(RGBDFrame(photo, np.full((3, 4), 2.0, np.float32), cam),
    ...                                    d / "t0.png", d / "t0_depth.png", format="tum"))
    >>> fn = lambda image_rgb: (image_rgb[..., 0] > 100).astype(np.int32)
    >>> seg = segmenter_from_object(fn, class_map=ClassMap(("background", "red")))
    >>> row = prelabel_frame(pair, seg, d, options=PrelabelOptions(format="tum"), camera=cam)
    >>> row["status"], row["points"], row["labelled"], row["agreement"]
    ('labelled', 12, '1.000000', '1.000000')
    >>> from crossdomain.io.clouds import read_cloud
    >>> read_cloud(d / "t0.ply").fields["labels"].tolist()
    [1, 1, 0, 0, 1, 1, 0, 0, 1, 1, 0, 0]
    """
    from crossdomain.io.clouds import write_cloud
    from crossdomain.io.rgbd import RGBDFrame, read_rgbd
    from crossdomain.io.figures import orbit_view, render_labels_png
    from crossdomain.pipelines.rgbd.gpcp import label_frame

    t0 = time.perf_counter()
    out = Path(out_dir)
    frame = read_rgbd(pair.color, pair.depth, format=options.format, camera=camera,
                      depth_units_per_m=options.depth_units_per_m if options.format == "plain" else None)
    if not frame.registered:
        if not options.assume_registered:
            raise ValidationError(f"{pair.depth.name}: {options.format} depth is not registered to the colour image; "
                                  "pass assume_registered (--assume-registered) to take colour pixel (r, c) for depth "
                                  "pixel (r, c)")
        if frame.color.shape[:2] != frame.depth.shape:
            raise ValidationError(f"{pair.color.name} and {pair.depth.name}: colour and depth differ in size")
        frame = RGBDFrame(frame.color, frame.depth, frame.camera, registered=True)
    res = label_frame(frame, segmenter, config=options.gpcp, agreement=options.agreement)
    cloud = res.cloud
    labels = cloud.fields["labels"]
    if options.color_by == "labels":
        cloud.set_field("colors", segmenter.class_map.colorize(labels))
    if options.render_png:
        render_labels_png(out / f"{pair.name}.png", cloud, labels, segmenter.class_map, frame.camera,
                          view_from_cam=orbit_view(cloud.xyz, yaw_deg=25.0, pitch_deg=15.0))
    write_cloud(cloud, out / f"{pair.name}.ply")
    r = res.report
    return {"name": pair.name, "status": "labelled", "color": str(pair.color), "depth": str(pair.depth),
            "time_difference_s": None if pair.time_difference_s is None else f"{pair.time_difference_s:.6f}",
            "points": r["points"], "labelled": f"{r['labelled']:.6f}",
            "agreement": f"{r['agreement']:.6f}" if "agreement" in r else None,
            "agreement_all": f"{r['agreement_all']:.6f}" if "agreement_all" in r else None,
            "hole_fraction": f"{r['hole_fraction']:.6f}", "seconds": f"{time.perf_counter() - t0:.3f}", "message": None}


def prelabel_dataset(frames: Sequence[FramePair], segmenter: Any, out_dir: str | os.PathLike, *,
                     options: PrelabelOptions = PrelabelOptions(), camera: PinholeCamera | None = None,
                     segmenter_spec: str | None = None, skip_bad: bool = False,
                     progress: bool = True) -> PrelabelSummary:
    """Pre-label every frame (module docstring): resumable, one PLY per frame, ``summary.csv``.

    Parameters
    ----------
    frames : from :func:`discover_frames`.
    segmenter : anything with ``class_map`` and ``segment(image_rgb)``.
    out_dir : output folder (created when missing).
    options : PrelabelOptions.
    camera : intrinsics of every frame; None uses the format's (per-frame ``intrinsics.txt``,
        presets).
    segmenter_spec : the SPEC recorded in ``prelabel.json`` (the segmenter's ``name`` when None).
    skip_bad : record a frame that cannot be read or labelled as ``failed`` and go on (else the
        error stops the run; frames done so far stay done).
    progress : show a tqdm progress bar.

    Returns
    -------
    PrelabelSummary

    Raises
    ------
    ValidationError
        ``out_dir`` holds a run with other settings; a bad frame without ``skip_bad``.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.io.cameras import write_camera
    >>> from crossdomain.io.rgbd import RGBDFrame, write_rgbd
    >>> d = Path(tempfile.mkdtemp()); (d / "color").mkdir(); (d / "depth").mkdir()
    >>> cam = PinholeCamera(width=4, height=3, fx=4.0, fy=4.0, cx=1.5, cy=1.0)
    >>> color = np.zeros((3, 4, 3), np.uint8); color[:, :2, 0] = 255     # red left half
    >>> depth = np.ones((3, 4), np.float32); depth[2, 3] = 0              # 1 m, one pixel without depth
    >>> for name in ("00000", "00001"):
    ...     _ = write_rgbd(RGBDFrame(color, depth, cam), d / "color" / f"{name}.png", d / "depth" / f"{name}.png")
    >>> _ = write_camera(d / "camera.json", cam)
    >>> from crossdomain.core.classmap import ClassMap
    >>> from crossdomain.segmenters.callable import CallableSegmenter
    >>> red = CallableSegmenter(lambda im: (im[..., 0] > 127).astype(np.int32),
    ...                         class_map=ClassMap(("background", "red")))
    >>> summary = prelabel_dataset(discover_frames(d), red, d / "out", camera=cam, progress=False)
    >>> summary.written, summary.failed, sorted(p.name for p in (d / "out").iterdir())
    (2, 0, ['00000.ply', '00001.ply', 'prelabel.json', 'summary.csv'])
    >>> again = prelabel_dataset(discover_frames(d), red, d / "out", camera=cam, progress=False)
    >>> again.written, again.skipped, [(row["name"], row["labelled"]) for row in again.rows]
    (0, 2, [('00000', '1.000000'), ('00001', '1.000000')])
    >>> prelabel_dataset(discover_frames(d), red, d / "out", options=PrelabelOptions(color_by="rgb"),
    ...                  camera=cam, progress=False)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: ...out: holds a run with other settings (options differ); use another output folder or delete that one
    """
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out / "prelabel.json", _settings(options, segmenter, segmenter_spec, camera))
    summary_path = out / "summary.csv"
    previous = _read_summary(summary_path)
    rows: list[dict] = []
    written = skipped = failed = 0
    bar = tqdm(frames, disable=not progress, unit="frame", desc="prelabel", dynamic_ncols=True)
    for pair in bar:
        if (out / f"{pair.name}.ply").is_file():
            old = previous.get(pair.name)
            rows.append(old if old is not None and old.get("status") == "labelled" else
                        {"name": pair.name, "status": "labelled", "color": str(pair.color), "depth": str(pair.depth),
                         "message": "labelled by an earlier run (no summary row)"})
            skipped += 1
            continue
        try:
            rows.append(prelabel_frame(pair, segmenter, out, options=options, camera=camera))
            written += 1
        except (CrossdomainError, ValueError, FileNotFoundError) as exc:
            if not skip_bad:
                _write_summary(summary_path, rows)
                raise
            rows.append({"name": pair.name, "status": "failed", "color": str(pair.color), "depth": str(pair.depth),
                         "message": str(exc)})
            failed += 1
        _write_summary(summary_path, rows)
    _write_summary(summary_path, rows)
    return PrelabelSummary(rows=rows, written=written, skipped=skipped, failed=failed)

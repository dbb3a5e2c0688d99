"""A folder of scans and their poses through an :class:`InstanceMap`, resumable after a crash.

Scans are PLY / LAS / LAZ / PCD files with a ``labels`` field, or KITTI ``.bin`` files with
SemanticKITTI ``.label`` files beside them (or in ``../labels``), taken in file-name order.
Poses are KITTI ``poses.txt`` (12 numbers a line, ``world_from_scan`` row-major; a 13th leading
number, a timestamp, is dropped) or a CSV of ``name`` + 16 numbers (4 x 4 row-major). For
SemanticKITTI, whose poses are camera-0 poses, give its ``calib.txt``: the pose of velodyne scan
j becomes ``inv(Tr) @ P_j @ Tr``.

The output folder gets ``map.ply``, ``instances.csv``, ``scans.csv`` and ``state/``: a head
(instances, union-find, reports) and one delta per scan (its new points and the normals it
updated), each written atomically after every scan, so that a run killed at any moment
resumes where it stopped and ends with the same map, instance ids included.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.pipelines.incremental.checks import ALIGN_WARN_M, alignment_residual, crop_warnings
from crossdomain.pipelines.incremental.map import IncrementalConfig, InstanceMap, ScanReport

SCAN_EXTENSIONS = (".bin", ".las", ".laz", ".pcd", ".ply")
INSTANCE_COLUMNS = ("id", "class", "points", "min_x", "min_y", "min_z", "max_x", "max_y", "max_z",
                    "first_scan", "last_scan")


def natural_key(path: str | os.PathLike) -> tuple:
    """Sort key of a file name in natural order: its runs of digits compare as numbers, so
    ``scan_2`` comes before ``scan_10`` (and ``2.ply`` before ``10.ply``).

    Examples
    --------
    >>> sorted(["scan_10.ply", "scan_2.ply", "scan_1.ply"], key=natural_key)
    ['scan_1.ply', 'scan_2.ply', 'scan_10.ply']
    """
    parts = re.split(r"(\d+)", Path(path).name)
    return tuple((0, int(t), t) if t.isdigit() else (1, 0, t) for t in parts if t)


def list_scans(scans_dir: str | os.PathLike) -> list[Path]:
    """The scan files of a folder in natural file-name order (``scan_2`` before ``scan_10``).

    Raises
    ------
    FileNotFoundError, ValidationError
        No such folder, or no scan in it, or scans of several formats.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> for name in ("scan_10.ply", "scan_2.ply", "notes.txt"):
    ...     _ = (folder / name).write_text("")
    >>> [p.name for p in list_scans(folder)]
    ['scan_2.ply', 'scan_10.ply']
    """
    folder = Path(scans_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"SCANS_DIR: {folder}: no such folder")
    files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in SCAN_EXTENSIONS),
                   key=natural_key)
    if not files:
        raise ValidationError(f"SCANS_DIR: {folder} holds no scan ({', '.join(SCAN_EXTENSIONS)})")
    kinds = sorted({p.suffix.lower() for p in files})
    if len(kinds) > 1:
        raise ValidationError(f"SCANS_DIR: {folder} mixes scan formats {kinds}; keep one per folder")
    return files


def read_scan(path: str | os.PathLike, *, truth_field: str | None = None,
              labels_needed: bool = True) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(points_in_scan (N, 3) float64, labels (N,) int32, truth (N,) int64 or None) of one scan.

    Without ``labels_needed`` a scan without a ``labels`` field gives labels None.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core.pointcloud import PointCloud
    >>> from crossdomain.io.clouds import write_cloud
    >>> path = Path(tempfile.mkdtemp()) / "scan_0.ply"
    >>> _ = write_cloud(PointCloud(np.eye(3), {"labels": np.array([0, 1, 1])}), path)
    >>> points, labels, truth = read_scan(path)
    >>> points.shape, labels.tolist(), truth
    ((3, 3), [0, 1, 1], None)
    """
    from crossdomain.io.clouds import read_cloud
    cloud = read_cloud(path)
    if "labels" not in cloud.fields and not labels_needed:
        labels = None
    elif "labels" not in cloud.fields:
        hint = " (no .label file beside it or in ../labels)" if Path(path).suffix.lower() == ".bin" else ""
        raise ValidationError(f"{path}: no 'labels' field{hint}; fields: {sorted(cloud.fields) or 'none'}")
    else:
        labels = np.asarray(cloud.fields["labels"]).astype(np.int32)
    truth = None
    if truth_field is not None:
        if truth_field not in cloud.fields:
            raise ValidationError(f"--truth-field: {path} has no field {truth_field!r}; fields: {sorted(cloud.fields)}")
        truth = np.asarray(cloud.fields[truth_field]).astype(np.int64)
    return cloud.xyz, labels, truth


def read_calib_tr(path: str | os.PathLike) -> Rigid3:
    """``Tr`` (velodyne -> camera 0) of a KITTI odometry ``calib.txt``.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "calib.txt"
    >>> _ = p.write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\\nTr: 1 0 0 0.5 0 1 0 0 0 0 1 -0.1\\n")
    >>> read_calib_tr(p).translation.tolist()
    [0.5, 0.0, -0.1]
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--calib: {path}: no such file")
    for line in path.read_text().splitlines():
        key, _, values = line.partition(":")
        if key.strip() == "Tr":
            try:
                numbers = [float(v) for v in values.split()]
            except ValueError:
                raise FileFormatError(f"{path}: the Tr line holds something that is no number") from None
            if len(numbers) != 12:
                raise FileFormatError(f"{path}: Tr has {len(numbers)} numbers, expected 12 (3 x 4 row-major)")
            return Rigid3.from_matrix(np.reshape(numbers, (3, 4)), name=f"{path}: Tr")
    raise FileFormatError(f"{path}: no 'Tr:' line (a KITTI odometry calib.txt has one)")


def read_poses(path: str | os.PathLike, *, calib_tr: Rigid3 | None = None) -> list[Rigid3] | dict[str, Rigid3]:
    """Poses ``world_from_scan`` from KITTI ``poses.txt`` (a list) or a name + 4x4 CSV (a dict).

    With ``calib_tr`` (SemanticKITTI's velodyne-to-camera ``Tr``) each camera pose P becomes
    ``inv(Tr) @ P @ Tr``, the velodyne scan's pose in the frame of the first scan's velodyne.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "poses.txt"
    >>> _ = p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 2 0 1 0 0 0 0 1 0\\n")
    >>> [t.translation.tolist() for t in read_poses(p)]
    [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--poses: {path}: no such file")
    text = path.read_text()
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise FileFormatError(f"{path}: no pose in it")

    def conj(t: Rigid3) -> Rigid3:
        return t if calib_tr is None else calib_tr.inverse() @ t @ calib_tr

    if "," in lines[0][1]:
        out: dict[str, Rigid3] = {}
        for number, ln in lines:
            cells = [c.strip() for c in ln.split(",")]
            if number == lines[0][0] and cells[0].lower() in ("name", "scan"):
                continue
            if len(cells) != 17:
                raise FileFormatError(f"{path}:{number}: expected name + 16 numbers (4 x 4 row-major), got {len(cells)} cells")
            try:
                m = np.array([float(c) for c in cells[1:]]).reshape(4, 4)
            except ValueError:
                raise FileFormatError(f"{path}:{number}: a matrix entry is no number") from None
            out[cells[0]] = conj(Rigid3.from_matrix(m, name=f"{path}:{number}"))
        return out
    poses = []
    for number, ln in lines:
        try:
            values = [float(v) for v in ln.split()]
        except ValueError:
            raise FileFormatError(f"{path}:{number}: a pose entry is no number") from None
        if len(values) == 13:  # a leading timestamp or frame number
            values = values[1:]
        if len(values) != 12:
            raise FileFormatError(f"{path}:{number}: expected 12 numbers (3 x 4 row-major world_from_scan), "
                                  f"got {len(values)}")
        poses.append(conj(Rigid3.from_matrix(np.reshape(values, (3, 4)), name=f"{path}:{number}")))
    return poses


def poses_for(scans: Sequence[Path], poses: list[Rigid3] | dict[str, Rigid3], *, where: str = "--poses") -> list[Rigid3]:
    """One pose per scan.

    - A CSV (a dict): by name (file name or stem).
    - KITTI ``poses.txt`` (a list), scans named by frame number only (``000123.bin``,
      ``123.ply``): line 123.
    - KITTI ``poses.txt``, scans named alike but for one number (``scan_1`` ... ``scan_12``):
      line k for the k-th scan in natural order (the numbers, not the text, decide it).
    - Anything else (names that carry no frame number, two names with the same number such as
      ``scan_01`` and ``scan_1``, several differing parts) cannot be matched to lines without a
      guess: refused.

    Raises
    ------
    ValidationError
        A scan without a pose, or names that cannot be matched to the lines unambiguously.

    Examples
    --------
    >>> lines = [Rigid3.from_euler_zyx(0, 0, 0, translation=[x, 0, 0]) for x in (0.0, 1.0, 2.0)]
    >>> [float(t.translation[0]) for t in poses_for([Path("000002.bin"), Path("000000.bin")], lines)]
    [2.0, 0.0]
    >>> [float(t.translation[0]) for t in poses_for([Path("s_10.ply"), Path("s_2.ply"), Path("s_1.ply")], lines)]
    [2.0, 1.0, 0.0]
    """
    if isinstance(poses, dict):
        out = []
        for s in scans:
            key = s.name if s.name in poses else s.stem
            if key not in poses:
                raise ValidationError(f"{where}: no pose for scan {s.name} (the CSV names {len(poses)} scans)")
            out.append(poses[key])
        return out
    scans = list(scans)
    hint = "; name the scans by frame number (000123.ply takes line 123) or give a CSV of name + 16 numbers"
    if all(s.stem.isdigit() for s in scans):
        frames = [int(s.stem) for s in scans]
        if len(set(frames)) < len(frames):
            raise ValidationError(f"{where}: two scans have the same frame number ({_repeated(scans, frames)}){hint}")
        if max(frames) >= len(poses):
            raise ValidationError(f"{where}: {len(poses)} poses (lines 0-{len(poses) - 1}), but scan "
                                  f"{scans[frames.index(max(frames))].name} is frame {max(frames)}{hint}")
        return [poses[f] for f in frames]
    if len(poses) != len(scans):
        raise ValidationError(f"{where}: {len(poses)} poses for {len(scans)} scans")
    if len(scans) == 1:
        return list(poses)
    parts = [re.fullmatch(r"(.*?)(\d+)(\D*)", s.stem) for s in scans]
    shapes = {(p.group(1), p.group(3)) for p in parts if p is not None}
    if any(p is None for p in parts) or len(shapes) != 1:
        names = ", ".join(s.name for s in scans[:3])
        raise ValidationError(f"{where}: one pose a line, but the scan names ({names}, ...) do not differ by one "
                              f"frame number, so which line is which scan's is a guess{hint}")
    numbers = [int(p.group(2)) for p in parts]
    if len(set(numbers)) < len(numbers):
        raise ValidationError(f"{where}: two scans have the same number ({_repeated(scans, numbers)}){hint}")
    order = sorted(range(len(scans)), key=lambda i: numbers[i])
    out = [None] * len(scans)
    for line, i in enumerate(order):  # the k-th scan in natural order takes line k
        out[i] = poses[line]
    return out


def _repeated(scans: Sequence[Path], numbers: list[int]) -> str:
    seen: dict[int, str] = {}
    for s, n in zip(scans, numbers):
        if n in seen:
            return f"{seen[n]} and {s.name}"
        seen[n] = s.name
    return ""


@dataclass
class SequenceResult:
    """The map after the last scan, the report of every scan (``ScanReport.row()`` and
    ``align_residual_m``), the truth per map point (when the scans carry it) and the
    warnings the run gave (also issued as ``UserWarning``).

    Examples
    --------
    >>> result = SequenceResult(InstanceMap(IncrementalConfig()))
    >>> len(result.map), result.reports, result.resumed_from
    (0, [], 0)
    """

    map: InstanceMap
    reports: list[dict] = field(default_factory=list)
    truth: np.ndarray | None = None
    resumed_from: int = 0
    warnings: list[str] = field(default_factory=list)


def _savez(path: Path, arrays: dict) -> None:
    from crossdomain.io.atomic import write_atomic

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    write_atomic(path, write)


def _load_npz(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise FileFormatError(f"{path}: unreadable map state ({exc}); delete {path.parent} to start over") from None


def _resume(state: Path, config: IncrementalConfig) -> tuple[InstanceMap, list[dict], np.ndarray | None]:
    from crossdomain.io.config import config_to_dict
    head = _load_npz(state / "head.npz")
    meta = json.loads(str(head["meta"]))
    if meta["config"] != config_to_dict(config):
        raise ValidationError(f"--resume: {state} was made with another config {meta['config']}; "
                              f"this run has {config_to_dict(config)}")
    deltas = []
    for k in range(int(meta["scans"])):
        p = state / f"scan_{k:06d}.npz"
        if not p.is_file():
            raise FileFormatError(f"{p}: missing; the map state in {state} is incomplete")
        deltas.append(_load_npz(p))
    m = InstanceMap.from_journal(head, deltas, where=str(state))
    truth = np.concatenate([d["truth"] for d in deltas]) if deltas and all("truth" in d for d in deltas) else None
    return m, json.loads(str(head["reports"])), truth


def run_sequence(scans: Sequence[str | os.PathLike], world_from_scan: Sequence[Rigid3], out_dir: str | os.PathLike, *,
                 config: IncrementalConfig = IncrementalConfig(), resume: bool = False, truth_field: str | None = None,
                 labeller: Callable[[Path, np.ndarray], np.ndarray] | None = None,
                 progress: bool = True) -> SequenceResult:
    """Feed scans (files) with their poses into an instance map, saving the state after each.

    Parameters
    ----------
    scans : scan files, in order.
    world_from_scan : one pose per scan.
    out_dir : output folder (created). Without ``resume`` it must hold no earlier map state.
    config : the map's settings.
    resume : continue from the state in ``out_dir`` (scans already in it are skipped).
    truth_field : a per-point field of ground-truth instances in the scans (kept per map point).
    labeller : online labelling: called as ``labeller(scan_path, points_in_scan)`` and
        returning (N,) int labels, used instead of the scan's own (see :func:`photo_labeller`).
    progress : show a progress bar over the scans.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core.pointcloud import PointCloud
    >>> from crossdomain.io.clouds import write_cloud
    >>> folder = Path(tempfile.mkdtemp())
    >>> plane = np.column_stack([np.mgrid[0:10, 0:10].reshape(2, -1).T * 0.1, np.zeros(100)])
    >>> for name in ("scan_1.ply", "scan_2.ply"):
    ...     _ = write_cloud(PointCloud(plane, {"labels": np.ones(100, np.int32)}), folder / name)
    >>> res = run_sequence(list_scans(folder), [Rigid3.identity()] * 2, folder / "out", progress=False)
    >>> len(res.map), [r["points_new"] for r in res.reports], res.reports[1]["align_residual_m"], res.warnings
    (100, [100, 0], 0.0, [])
    """
    from tqdm.auto import tqdm

    from crossdomain.io.config import config_to_dict

    scans = [Path(s) for s in scans]
    if len(world_from_scan) != len(scans):
        raise ValidationError(f"world_from_scan: {len(world_from_scan)} poses for {len(scans)} scans")
    out = Path(out_dir)
    state = out / "state"
    state.mkdir(parents=True, exist_ok=True)
    done = 0
    truth_parts: list[np.ndarray] | None = [] if truth_field is not None else None
    if (state / "head.npz").is_file():
        if not resume:
            raise ValidationError(f"--out: {out} holds the map state of an earlier run; pass --resume to continue "
                                  "it or choose another folder")
        m, reports, truth0 = _resume(state, config)
        done = m.scans
        if done > len(scans):
            raise ValidationError(f"--resume: the state holds {done} scans, the sequence only {len(scans)}")
        if [s.name for s in scans[:done]] != m.names:
            raise ValidationError(f"--resume: the state's scans {m.names[:3]}... are not the first of this sequence")
        if truth_parts is not None:
            if truth0 is None and done:
                raise ValidationError("--truth-field: the state to resume was made without it")
            truth_parts = [truth0] if truth0 is not None else []
    else:
        m, reports = InstanceMap(config), []
    previous = _previous_scan(scans, world_from_scan, done, truth_field, labeller)
    for k in tqdm(range(done, len(scans)), desc="scans", unit="scan", disable=not progress,
                  initial=done, total=len(scans)):
        path = scans[k]
        points, labels, truth = read_scan(path, truth_field=truth_field, labels_needed=labeller is None)
        if labeller is not None:
            labels = np.asarray(labeller(path, points))
        first = len(m)
        report = m.add_scan(points, labels, world_from_scan[k], name=path.name)
        row = report.row()
        row["align_residual_m"] = (round(alignment_residual(points, world_from_scan[k], *previous,
                                                            crop_m=config.crop_m), 4) if previous else "")
        previous = (points, world_from_scan[k])
        reports.append(row)
        delta = m.last_scan_delta(first)
        if truth_parts is not None:
            delta["truth"] = truth[report.new_rows]
            truth_parts.append(delta["truth"])
        _savez(state / f"scan_{k:06d}.npz", delta)
        head = m.to_arrays(first_point=len(m))
        head["reports"] = np.array(json.dumps(reports))
        _savez(state / "head.npz", head)
    notes = sequence_warnings(reports, config)
    for line in notes:
        warnings.warn(line, UserWarning, stacklevel=2)
    write_outputs(m, out, reports)
    json_config = out / "config.json"
    from crossdomain.io.atomic import write_atomic
    write_atomic(json_config, lambda tmp: tmp.write_text(json.dumps(config_to_dict(config), indent=2) + "\n"))
    truth_all = np.concatenate(truth_parts) if truth_parts else (np.zeros(0, np.int64) if truth_parts is not None else None)
    return SequenceResult(m, reports, truth_all, done, notes)


def _previous_scan(scans, world_from_scan, done, truth_field, labeller):
    """(points_in_scan, world_from_scan) of the scan before ``done`` (re-read on resume), or None."""
    if done == 0:
        return None
    points, _, _ = read_scan(scans[done - 1], truth_field=None, labels_needed=False)
    return points, world_from_scan[done - 1]


def sequence_warnings(reports: list[dict], config: IncrementalConfig) -> list[str]:
    """What a user must hear about a run: scans that do not line up with the scan before them
    (:data:`~crossdomain.pipelines.incremental.checks.ALIGN_WARN_M`), classes mostly beyond
    the crop.

    Examples
    --------
    >>> rows = [{"name": "b.ply", "align_residual_m": 1.3, "points_new": 5, "points_in": 5, "points_beyond_crop": 0}]
    >>> [line[:52] for line in sequence_warnings(rows, IncrementalConfig())]
    ['--poses: 1 of 1 scans do not line up with the scan b']
    """
    lines = []
    residuals = [(r["name"], float(r["align_residual_m"])) for r in reports
                 if r.get("align_residual_m") not in ("", None) and np.isfinite(float(r["align_residual_m"]))]
    bad = [(n, v) for n, v in residuals if v > ALIGN_WARN_M]
    if bad:
        worst = max(bad, key=lambda x: x[1])
        lines.append(f"--poses: {len(bad)} of {len(residuals)} scans do not line up with the scan before them "
                     f"(median nearest-neighbour residual up to {worst[1]:.2f} m at {worst[0]}, above "
                     f"{ALIGN_WARN_M} m; scans.csv align_residual_m): check the poses and their order "
                     "(SemanticKITTI camera poses need --calib)")
    lines += crop_warnings(reports, config.crop_m, ignore_labels=config.ignore_labels)
    if reports and sum(int(r["points_new"]) for r in reports) == 0:
        given = sum(int(r["points_in"]) for r in reports)
        beyond = sum(int(r["points_beyond_crop"]) for r in reports)
        lines.append(f"the map is empty: the {len(reports)} scans hold {given:,} points, {beyond:,} of them beyond "
                     f"the crop (crop_m {config.crop_m})")
    return lines


def _csv_text(rows: list[dict] | list[list], header: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([r[h] for h in header] if isinstance(r, dict) else r)
    return buf.getvalue()


def write_outputs(m: InstanceMap, out_dir: str | os.PathLike, reports: list[dict]) -> None:
    """``map.ply`` (x y z, ``labels`` as given, ``classes`` as used, ``instance``; no point when
    the map is empty), ``instances.csv``, ``scans.csv`` and ``instances_top.png`` (a top view
    by instance, points without one grey; not for an empty map).

    Examples
    --------
    >>> import tempfile
    >>> m = InstanceMap()
    >>> _ = m.add_scan(np.eye(3), np.ones(3, np.int32), Rigid3.identity(), name="a.ply")
    >>> out = Path(tempfile.mkdtemp())
    >>> write_outputs(m, out, [])
    >>> sorted(p.name for p in out.iterdir())
    ['instances.csv', 'instances_top.png', 'map.ply', 'scans.csv']
    """
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.atomic import write_atomic
    from crossdomain.io.clouds import write_cloud

    out = Path(out_dir)
    write_cloud(PointCloud(m.points_in_world, {"labels": m.labels, "classes": m.classes, "instance": m.instance_ids}),
                out / "map.ply")
    inst = m.instances()
    rows = [[int(i), int(c), int(n), *np.round(lo, 4).tolist(), *np.round(hi, 4).tolist(), int(f), int(last)]
            for i, c, n, lo, hi, f, last in zip(inst["id"], inst["label"], inst["points"], inst["bbox_min"],
                                                inst["bbox_max"], inst["first_scan"], inst["last_scan"])]
    write_atomic(out / "instances.csv", lambda tmp: tmp.write_text(_csv_text(rows, INSTANCE_COLUMNS)))
    header = list(reports[0]) if reports else [*ScanReport(0, "", 0, 0, 0, 0, 0, 0, (), (), (), 0.0).row(), "align_residual_m"]
    write_atomic(out / "scans.csv", lambda tmp: tmp.write_text(_csv_text(reports, header)))
    if len(m):
        from crossdomain.io.images import write_image
        from crossdomain.io.figures import render_instances_top
        write_image(out / "instances_top.png", render_instances_top(m.points_in_world, m.instance_ids))


def photo_labeller(segmenter: Any, camera: Any, cam_from_scan: Rigid3, photos: dict[str, Any] | str | os.PathLike | None, *,
                   config: Any = None) -> Callable[[Path, np.ndarray], np.ndarray]:
    """Online labelling: each scan's labels from the photo taken at its pose (label transfer).

    Parameters
    ----------
    segmenter : any segmenter (``crossdomain.segmenters.get_segmenter(spec)``) or
        :class:`~crossdomain.transfer.PrecomputedSegmentations` keyed by scan stem.
    camera : the camera (PinholeCamera) on the robot.
    cam_from_scan : scanner frame -> camera frame (the mount).
    photos : folder with one image per scan (same stem, .png / .jpg / .tif), or a mapping
        from scan stem to an (H, W, 3) uint8 RGB array (None with precomputed segmentations,
        which are then keyed by scan stem).
    config : :class:`~crossdomain.transfer.TransferConfig` (its defaults when None).

    Returns
    -------
    ``labeller(scan_path, points_in_scan) -> (N,) int32`` for :func:`run_sequence` or
    :func:`label_scan`; -1 where the photo does not see the point.

    Examples
    --------
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.core.classmap import ClassMap
    >>> from crossdomain.transfer import PrecomputedSegmentations
    >>> halves = np.repeat([[0, 1]], 6, axis=0).repeat(4, axis=1).astype(np.int32)  # (6, 8) road | car
    >>> seg = PrecomputedSegmentations(ClassMap(("road", "car")), {"000001": halves})
    >>> camera = PinholeCamera(width=8, height=6, fx=8.0, fy=8.0, cx=3.5, cy=2.5)
    >>> labeller = photo_labeller(seg, camera, Rigid3.identity(), {"000001": np.zeros((6, 8, 3), np.uint8)})
    >>> labeller(Path("000001.bin"), np.array([[-1.0, 0, 4], [1.0, 0, 4], [9.0, 0, 4]])).tolist()
    [0, 1, -1]
    >>> photo_labeller(seg, camera, Rigid3.identity(), None)(Path("000001.bin"), np.array([[1.0, 0, 4]])).tolist()
    [1]
    """
    def labeller(scan_path: Path, points_in_scan: np.ndarray) -> np.ndarray:
        stem = Path(scan_path).stem
        return label_scan(points_in_scan, _photo(photos, stem), camera=camera, cam_from_scan=cam_from_scan,
                          segmenter=segmenter, name=stem, config=config)
    return labeller


def _photo(photos: Any, stem: str) -> Any:
    if photos is None:   # precomputed segmentations keyed by scan stem: no photo to read
        return None
    if isinstance(photos, dict):
        if stem not in photos:
            raise ValidationError(f"photos: none for scan {stem!r}")
        return photos[stem]
    folder = Path(photos)
    found = sorted(p for p in folder.glob(f"{stem}.*") if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".tif", ".tiff"))
    if not found:
        raise FileNotFoundError(f"--photos: no image {stem}.png/.jpg in {folder}")
    return found[0]


@dataclass(frozen=True)
class _View:
    name: str
    camera: Any
    cam_from_world: Rigid3


def label_scan(points_in_scan: Any, image: Any, *, camera: Any, cam_from_scan: Rigid3, segmenter: Any,
               name: str = "photo", config: Any = None) -> np.ndarray:
    """Semantic labels of one scan from one photo: segment it, keep the points the photo sees
    (z-buffer visibility), take the label at their pixels (:func:`crossdomain.transfer.transfer_labels`).

    ``image`` is an (H, W, 3) uint8 RGB array, an image file (segmenters that read files, such
    as ``masks:DIR``, find their mask by its stem) or None with precomputed segmentations
    keyed by ``name``. Returns (N,) int32, -1 for points outside the photo or hidden in it.

    Examples
    --------
    >>> from crossdomain.core.camera import PinholeCamera
    >>> from crossdomain.core.classmap import ClassMap
    >>> from crossdomain.transfer import PrecomputedSegmentations
    >>> cam = PinholeCamera(width=4, height=4, fx=4.0, fy=4.0, cx=1.5, cy=1.5)
    >>> seg = PrecomputedSegmentations(ClassMap(("bg", "wall")), {"s": np.ones((4, 4), np.int32)})
    >>> label_scan(np.array([[0.0, 0, 5], [0, 0, -5]]), None, camera=cam, cam_from_scan=Rigid3.identity(),
    ...            segmenter=seg, name="s").tolist()
    [1, -1]
    """
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.transfer.labels import TransferConfig, transfer_labels
    config = TransferConfig() if config is None else config
    if image is None:
        images = None
    elif isinstance(image, (str, os.PathLike)):
        images, name = Path(image).parent, Path(image).name
    else:
        images = {name: np.asarray(image)}
    res = transfer_labels(PointCloud(points_in_scan), [_View(name, camera, cam_from_scan)], segmenter,
                          images=images, config=config, progress=False)
    return res.cloud.fields["labels"].astype(np.int32)

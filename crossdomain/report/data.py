"""What the report page embeds: the run's cloud (subsampled), views, metrics, config and pictures.

Everything the page shows comes from the run's files through the run manifest
(:mod:`crossdomain.io.runs`), so the page can be rebuilt from a run folder at any time with
``crossdomain report RUN_DIR``. Point attributes travel as base64 little-endian typed arrays
(float32 positions relative to the cloud's centre, so survey coordinates keep their precision
in the viewer; the centre itself is stored in float64).
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError

#: Points the viewer receives at most (a uniform random sample above it).
DEFAULT_MAX_POINTS = 2_000_000
#: Percentiles of the shown points per axis that the viewer frames (stray SfM points left out).
FRAME_PERCENTILES = (2.0, 98.0)


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).astype(array.dtype.newbyteorder("<")).tobytes()).decode("ascii")


def _data_uri(path: Path) -> str | None:
    if not path.is_file():
        return None
    mime = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}.get(path.suffix.lower())
    if mime is None:
        return None
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def sample_points(n: int, max_points: int, *, seed: int = 0) -> np.ndarray:
    """Sorted indices of a uniform random sample of ``min(n, max_points)`` of ``n`` points.

    Examples
    --------
    >>> sample_points(5, 10).tolist()
    [0, 1, 2, 3, 4]
    >>> idx = sample_points(1000, 10)
    >>> len(idx), bool(np.all(np.diff(idx) > 0))
    (10, True)
    """
    if max_points < 1:
        raise ValidationError(f"max_points: expected >= 1, got {max_points}")
    if n <= max_points:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=max_points, replace=False))


def stage_metrics(doc: Any) -> dict[str, dict]:
    """The per-stage score objects of a metrics JSON, whichever layout wrote it.

    Accepts ``{"stages": {name: scores}}`` and the flat ``{name: scores, "config": ...}``;
    a score object is recognised by its ``miou`` and ``per_class`` keys.
    """
    if not isinstance(doc, dict):
        return {}
    stages = doc.get("stages", doc)
    if not isinstance(stages, dict):
        return {}
    return {k: v for k, v in stages.items() if isinstance(v, dict) and "miou" in v and "per_class" in v}


def class_counts(labels: np.ndarray, num_classes: int) -> list[int]:
    """Points per class 0..C-1 followed by the unlabelled count (label < 0)."""
    lab = np.asarray(labels, dtype=np.int64)
    counts = np.bincount(lab[(lab >= 0) & (lab < num_classes)], minlength=num_classes)[:num_classes]
    return [int(c) for c in counts] + [int((lab < 0).sum())]


def _point_payload(cloud: Any, idx: np.ndarray, class_map: ClassMap) -> dict:
    xyz = cloud.xyz[idx]
    lo, hi = cloud.xyz.min(axis=0), cloud.xyz.max(axis=0)
    centre = (lo + hi) / 2
    f = cloud.fields
    attrs: dict[str, dict] = {}

    def put(name: str, values: np.ndarray, kind: str) -> None:
        attrs[name] = {"dtype": values.dtype.name, "kind": kind, "data": _b64(values)}

    C = len(class_map)
    if "labels" in f:
        put("labels", np.clip(np.asarray(f["labels"])[idx], -1, C - 1).astype(np.int16), "class")
    if "truth" in f:
        put("truth", np.clip(np.asarray(f["truth"])[idx], -1, C - 1).astype(np.int16), "class")
    if "confidence" in f:
        conf = np.nan_to_num(np.asarray(f["confidence"], dtype=np.float64)[idx], nan=0.0)
        put("confidence", np.clip(np.rint(conf * 255), 0, 255).astype(np.uint8), "unit")
    if "views" in f:
        put("views", np.clip(np.asarray(f["views"])[idx], 0, 255).astype(np.uint8), "count")
    if "instance" in f:
        put("instance", np.asarray(f["instance"])[idx].astype(np.int32), "instance")
    if "lane" in f:
        put("lane", np.asarray(f["lane"])[idx].astype(np.int32), "instance")
    if "colors" in f:
        put("colors", np.asarray(f["colors"])[idx].astype(np.uint8).reshape(-1), "rgb")
    local = xyz - centre
    lo_f, hi_f = (np.percentile(local, FRAME_PERCENTILES, axis=0) if len(local) else np.zeros((2, 3)))
    return {
        "total": int(len(cloud)),
        "shown": int(len(idx)),
        # what the viewer frames: the box of the 2nd..98th percentiles, in the centred frame
        "frame": {"centre": [float(c) for c in (lo_f + hi_f) / 2], "extent": [float(e) for e in hi_f - lo_f]},
        "sampling": (f"all {len(cloud):,} points" if len(idx) == len(cloud) else
                     f"a uniform random sample of {len(idx):,} of {len(cloud):,} points (seed 0)"),
        "centre": [float(c) for c in centre],
        "extent": [float(e) for e in hi - lo],
        "positions": _b64((xyz - centre).astype(np.float32).reshape(-1)),
        "attributes": attrs,
    }


def _views_payload(views: list[dict], folder: Path, centre: np.ndarray) -> list[dict]:
    from crossdomain.core.rigid import Rigid3

    out = []
    for v in views:
        cam = v["camera"]
        cam_from_world = Rigid3.from_dict(v["cam_from_world"])
        world_from_cam = cam_from_world.inverse()
        out.append({
            "name": v["name"],
            "width": int(cam["width"]), "height": int(cam["height"]),
            "fx": float(cam["fx"]), "fy": float(cam["fy"]), "cx": float(cam["cx"]), "cy": float(cam["cy"]),
            # camera axes and centre in the viewer's (centred) frame
            "rotation": world_from_cam.rotation.tolist(),
            "centre": (world_from_cam.translation - centre).tolist(),
            "image": _data_uri(folder / v["image"]) if v.get("image") else None,
            "mask": _data_uri(folder / v["mask"]) if v.get("mask") else None,
            "mask_source": v.get("mask_source"),
            "report": v.get("report"),
        })
    return out


def up_from_cameras(cams_from_world, *, crs: str | None = None) -> list[float]:
    """The up direction a viewer should use for a cloud photographed by cameras with these
    ``cam_from_world`` poses (:class:`~crossdomain.core.rigid.Rigid3`, OpenCV axes).

    A cloud in a CRS is z-up. Otherwise photos are mostly taken upright, so up is the mean of the
    cameras' up axes (minus their y axis) when they agree (mean length at least 0.5: COLMAP
    models, whose world frame is the first camera's, have up about -y); else z.

    Examples
    --------
    >>> from crossdomain.core.rigid import Rigid3
    >>> up_from_cameras([Rigid3.identity(), Rigid3.identity()])     # level cameras of a COLMAP model
    [0.0, -1.0, 0.0]
    >>> up_from_cameras([Rigid3.identity()], crs="EPSG:25832")
    [0.0, 0.0, 1.0]
    """
    poses = list(cams_from_world)
    if crs is not None or not poses:
        return [0.0, 0.0, 1.0]
    ups = np.array([-np.asarray(p.rotation)[1] for p in poses])   # row 1 of R_cam_from_world: camera y in world
    mean = ups.mean(axis=0)
    if np.linalg.norm(mean) < 0.5:
        return [0.0, 0.0, 1.0]
    return [float(round(v, 6)) + 0.0 for v in mean / np.linalg.norm(mean)]


def report_data(run: str | os.PathLike, *, max_points: int = DEFAULT_MAX_POINTS, seed: int = 0) -> dict:
    """Everything the report page of a run shows, as one JSON-serialisable dict.

    Parameters
    ----------
    run : a run folder (holding one ``*run.json``) or the manifest file itself.
    max_points : most points sent to the 3D viewer (uniform random sample above it).
    seed : seed of that sample.

    Returns
    -------
    dict with ``run`` (command, version, created, inputs, notes), ``classes`` (names, colours),
    ``points`` (positions and attributes, see :func:`_point_payload`), ``views``, ``stages``
    (per-stage scores), ``counts`` (per-stage points per class, unlabelled last), ``timings_s``,
    ``config`` (text), ``pictures`` (title + data URI), ``tables`` and ``up`` (the viewer's up axis).
    """
    from crossdomain.io import read_cloud
    from crossdomain.io.runs import find_run_manifest, read_run_manifest

    path = find_run_manifest(run)
    manifest = read_run_manifest(path)
    folder = path.parent
    class_map = ClassMap.from_dict(manifest["class_map"])
    if manifest.get("cloud") is None:
        raise ValidationError(f"{path}: the run wrote no cloud, nothing to show")
    cloud_path = folder / manifest["cloud"]
    cloud = read_cloud(cloud_path)
    idx = sample_points(len(cloud), max_points, seed=seed)
    points = _point_payload(cloud, idx, class_map)

    stages: dict[str, dict] = {}
    if manifest.get("metrics") and (folder / manifest["metrics"]).is_file():
        stages = stage_metrics(json.loads((folder / manifest["metrics"]).read_text()))
    counts = {name[len("labels_"):]: class_counts(values, len(class_map))
              for name, values in cloud.fields.items() if name.startswith("labels_")}
    if "labels" in cloud.fields:
        counts["final"] = class_counts(cloud.fields["labels"], len(class_map))
    if "truth" in cloud.fields:
        counts["truth"] = class_counts(cloud.fields["truth"], len(class_map))

    config_text = None
    if manifest.get("config") and (folder / manifest["config"]).is_file():
        config_text = (folder / manifest["config"]).read_text()
    pictures = []
    for pic in manifest["pictures"]:
        uri = _data_uri(folder / pic["file"])
        if uri is not None:
            pictures.append({"title": pic["title"], "file": Path(pic["file"]).name, "uri": uri})
    return {
        "run": {k: manifest.get(k) for k in ("command", "version", "created", "inputs", "notes", "settings")}
        | {"cloud": manifest["cloud"], "manifest": path.name},
        "classes": {"names": list(class_map.names), "colors": class_map.colors.tolist()},
        "points": points,
        "views": _views_payload(manifest["views"], folder, np.asarray(points["centre"])),
        "stages": stages,
        "counts": counts,
        "timings_s": manifest["timings_s"],
        "config": config_text,
        "pictures": pictures,
        "tables": manifest.get("tables", []),
        "up": manifest.get("up", [0.0, 0.0, 1.0]),
    }


__all__ = ["DEFAULT_MAX_POINTS", "class_counts", "report_data", "sample_points", "stage_metrics", "up_from_cameras"]

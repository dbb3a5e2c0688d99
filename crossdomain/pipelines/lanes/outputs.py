"""Reading a lane run's input and writing what it found.

Outputs in the folder of :func:`write_lane_outputs` (each written atomically):

- ``lanes.geojson``: an RFC 7946 FeatureCollection, one LineString per lane (the fitted curve
  every metre, with height), properties ``id``, ``model`` (``line`` / ``quadratic``), ``points``,
  ``dashed``, ``length_m``. Geographic input: longitude, latitude (WGS 84, as RFC 7946 asks);
  metric input: the input's coordinates, with its CRS named in a ``crs`` member (the GeoJSON
  2008 form GDAL reads; none for a cloud without a CRS).
- ``lanes.json``: the count, the frames, the intensity scale and threshold (how each was got,
  the asphalt's median and spread), per lane its equation ``t = c0 + c1 s + c2 s^2`` in the road
  frame of the local frame (module :mod:`.fit`), residual and extent, every rejected candidate
  line with its reason, the bright voxels left off the road surface, and the stage timings.
- ``lanes_cloud.<ext>``: the input points with a ``lane`` field (int32, -1 off lane), in the
  input's format (PLY for KITTI ``.bin`` and E57, which have no place for it; geographic text
  as ``lat,lon,alt,...`` rows).
- ``lanes_bev.png``: bird's-eye intensity of the kept voxels (road bright, the rest dimmed)
  through the orthographic camera and z-buffer of :mod:`crossdomain.geometry`, lanes drawn in
  colour and numbered, a scale bar and a legend.
- ``lanes_config.yaml``: the LaneConfig used.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crossdomain.core.pointcloud import PointCloud
from crossdomain.pipelines.lanes.detect import LaneConfig, LaneResult

#: Lane colours of the PNG (RGB), cycled.
PALETTE = np.array([[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
                    [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212]], np.uint8)
_GEOGRAPHIC_NAMES = {"lat", "lon"}


def read_lane_input(path: str | os.PathLike, *, columns: str | Sequence[str] | None = None,
                    bin_layout: str | None = None) -> PointCloud:
    """A cloud for :func:`~crossdomain.pipelines.lanes.detect_lanes` from any format ``read_cloud`` reads.

    Text files with ``lat lon alt`` columns (from ``columns`` or the header, named as
    ``crossdomain info --columns`` names them) keep longitude / latitude in degrees with
    ``crs="EPSG:4326"``, so the pipeline's local frame is east-north-up around their mean
    (instead of the UTM projection ``read_cloud`` makes of them). ``bin_layout``: as ``read_cloud``.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "scan.txt"
    >>> _ = p.write_text("lat lon alt intensity\\n48.1 11.5 520.0 10\\n48.1001 11.5002 520.1 200\\n")
    >>> cloud = read_lane_input(p)
    >>> cloud.crs, cloud.xyz[1].round(4).tolist(), sorted(cloud.fields)
    ('EPSG:4326', [11.5002, 48.1001, 520.1], ['intensity'])
    """
    from crossdomain.io import text
    from crossdomain.io.clouds import cloud_format, read_cloud

    if cloud_format(path) == "text" and Path(path).is_file():
        names = text._parse_spec(columns) if columns is not None else None
        if names is None:
            header = text._scan_head(Path(path), 0, None)[0]
            names = text._parse_spec(header) if header else []
        if _GEOGRAPHIC_NAMES <= set(names):
            return read_cloud(path, columns=columns, crs="EPSG:4326")
    return read_cloud(path, columns=columns, bin_layout=bin_layout)


def _input_coordinates(result: LaneResult, local: np.ndarray) -> np.ndarray:
    return result.frame.from_local(local) if len(local) else np.zeros((0, 3))


def lanes_geojson(result: LaneResult) -> dict:
    """The RFC 7946 FeatureCollection of the lanes (module notes); empty but valid without lanes.

    Examples
    --------
    >>> from crossdomain.pipelines.lanes import detect_lanes
    >>> from crossdomain.synthetic.road import RoadConfig, make_road
    >>> doc = lanes_geojson(detect_lanes(make_road(RoadConfig(n_markings=3, length_m=20.0, paint=False)).cloud))
    >>> doc["type"], doc["features"]
    ('FeatureCollection', [])
    """
    from crossdomain.io._crs import label

    geographic = result.frame.geographic
    digits = 9 if geographic else 4
    features = []
    for lane in result.lanes:
        coords = _input_coordinates(result, lane.polyline_local)
        features.append({
            "type": "Feature",
            "geometry": {"type": "LineString",
                         "coordinates": [[round(float(v), digits) for v in c[:2]] + [round(float(c[2]), 4)]
                                         for c in coords]},
            "properties": {"id": lane.id, "model": lane.model, "points": lane.points, "dashed": lane.dashed,
                           "length_m": round(lane.length_m, 3)},
        })
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": features}
    if not geographic and result.frame.crs is not None:
        name = label(result.frame.crs)
        if name and name.startswith("EPSG:"):
            name = f"urn:ogc:def:crs:EPSG::{name.split(':', 1)[1]}"
        doc["crs"] = {"type": "name", "properties": {"name": name}}
    return doc


def lanes_json(result: LaneResult, config: LaneConfig) -> dict:
    """Count, frames, per-lane equations and residuals, timings (module notes).

    Examples
    --------
    >>> from crossdomain.pipelines.lanes import detect_lanes
    >>> from crossdomain.synthetic.road import RoadConfig, make_road
    >>> doc = lanes_json(detect_lanes(make_road(RoadConfig(n_markings=2, length_m=10.0, clutter=False)).cloud),
    ...                  LaneConfig())
    >>> doc["count"], [lane["model"] for lane in doc["lanes"]], doc["lanes"][0]["equation"]
    (2, ['line', 'line'], 't = c0 + c1 s + c2 s^2')
    """
    return {
        "count": len(result.lanes),
        "summary": result.summary(),
        "message": result.message,
        "frame": result.frame.to_dict(),
        "road_frame": {"heading_deg": float(np.rad2deg(result.heading_rad)),
                       "center_local_m": [float(v) for v in result.center_local],
                       "s": "along the heading, metres", "t": "left of the heading, metres"},
        "intensity": {"threshold": result.threshold, "threshold_mode": result.threshold_mode,
                      "full_scale": result.intensity_scale, "full_scale_source": result.scale_source,
                      "asphalt_median": result.asphalt[0], "asphalt_spread": result.asphalt[1]},
        "rejected": result.rejected,
        "off_surface_bright_voxels": result.off_surface,
        "points": {"input": result.input_points, "voxels": int(len(result.voxels)), "kept": int(result.kept.sum()),
                   "road": int(result.road.sum()), "on_lanes": int((result.point_lane >= 0).sum())},
        "lanes": [{"id": lane.id, "model": lane.model, "equation": "t = c0 + c1 s + c2 s^2",
                   "road_frame": {"heading_deg": float(np.rad2deg(lane.heading_rad)),
                                  "center_local_m": [float(v) for v in lane.center_local]},
                   "coefficients": [float(c) for c in lane.fit.coefficients],
                   "height_coefficients": [float(c) for c in lane.fit.z_coefficients],
                   "s_range_m": [float(v) for v in lane.fit.s_range], "rms_m": lane.fit.rms_m,
                   "points": lane.points, "dashed": lane.dashed, "length_m": lane.length_m,
                   "start_local_m": [float(v) for v in lane.polyline_local[0]],
                   "end_local_m": [float(v) for v in lane.polyline_local[-1]]} for lane in result.lanes],
        "config": config.to_dict(),
        "timings_s": result.timings,
    }


def _nice(value: float) -> float:
    exp = 10 ** np.floor(np.log10(value))
    return float(max(m for m in (1, 2, 5, 10) if m * exp <= value) * exp)


def render_lanes_bev(result: LaneResult, *, m_per_px: float | None = None, max_size_px: int = 2000) -> np.ndarray:
    """(H, W, 3) uint8 bird's-eye image of a result (module notes); ``m_per_px`` None: the voxel
    size, coarser when the image would exceed ``max_size_px``.

    Examples
    --------
    >>> from crossdomain.pipelines.lanes import detect_lanes
    >>> from crossdomain.synthetic.road import RoadConfig, make_road
    >>> result = detect_lanes(make_road(RoadConfig(n_markings=2, length_m=10.0, clutter=False)).cloud)
    >>> image = render_lanes_bev(result, m_per_px=0.5)
    >>> image.shape, image.dtype
    ((32, 33, 3), dtype('uint8'))
    """
    import cv2

    from crossdomain.core.camera import OrthographicCamera
    from crossdomain.geometry.zbuffer import zbuffer

    kept = np.flatnonzero(result.kept)
    pts = result.voxels[kept] if len(kept) else np.zeros((1, 3))
    lo, hi = pts[:, :2].min(axis=0) - 2.0, pts[:, :2].max(axis=0) + 2.0
    extent = float((hi - lo).max())
    res = m_per_px or max(0.1, extent / max_size_px)
    camera, cam_from_world = OrthographicCamera.birds_eye((lo[0], lo[1], hi[0], hi[1]), m_per_px=res,
                                                          height_m=float(pts[:, 2].max()) + 10.0)
    image = np.full((camera.height, camera.width, 3), 24, np.uint8)
    if len(kept):
        # road first on top: render road and the rest separately, road wins where both land
        for mask, gain, tint in ((~result.road[kept], 0.45, np.array([0.7, 0.8, 1.0])),
                                 (result.road[kept], 1.0, np.array([1.0, 1.0, 1.0]))):
            idx = kept[mask]
            if not len(idx):
                continue
            zb = zbuffer(camera, cam_from_world, result.voxels[idx], radius_px=1 if res <= 0.1 else 0)
            hit = zb.index >= 0
            level = 40 + 215 * result.voxel_intensity[idx][zb.index[hit]] * gain
            image[hit] = np.clip(level[:, None] * tint, 0, 255).astype(np.uint8)
    bright = kept[result.road[kept] & (result.voxel_intensity[kept] > result.voxel_threshold[kept])]
    if len(bright):  # candidates above the threshold: orange, or their lane's colour
        uv = np.round(camera.project(cam_from_world.apply(result.voxels[bright]))).astype(np.int64)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        lane_of = result.voxel_lane[bright]
        colors = np.where(lane_of[:, None] >= 0, PALETTE[np.maximum(lane_of, 0) % len(PALETTE)],
                          np.array([255, 140, 0], np.uint8))
        image[uv[inside, 1], uv[inside, 0]] = colors[inside]
    scale = max(1, camera.width // 900)
    font, thick = cv2.FONT_HERSHEY_SIMPLEX, max(1, scale)
    for lane in result.lanes:
        color = tuple(int(c) for c in PALETTE[lane.id % len(PALETTE)])
        uv = camera.project(cam_from_world.apply(lane.polyline_local))
        cv2.polylines(image, [np.round(uv).astype(np.int32).reshape(-1, 1, 2)], False, color, scale, cv2.LINE_AA)
        for end in (uv[0], uv[-1]):
            p = (int(np.clip(end[0], 5, camera.width - 25)), int(np.clip(end[1], 20, camera.height - 5)))
            cv2.putText(image, str(lane.id), p, font, 0.6 * scale, (0, 0, 0), 4 * thick, cv2.LINE_AA)
            cv2.putText(image, str(lane.id), p, font, 0.6 * scale, color, thick, cv2.LINE_AA)
    # scale bar, bottom left
    bar_m = _nice(extent / 5)
    bar_px = int(round(bar_m / res))
    y0, x0 = camera.height - 15 * scale, 15 * scale
    cv2.rectangle(image, (x0 - 5, y0 - 25 * scale), (x0 + bar_px + 5, y0 + 8), (0, 0, 0), -1)
    cv2.line(image, (x0, y0), (x0 + bar_px, y0), (255, 255, 255), 3 * scale)
    cv2.putText(image, f"{bar_m:g} m", (x0, y0 - 8 * scale), font, 0.5 * scale, (255, 255, 255), thick, cv2.LINE_AA)
    # legend, top left
    rows = [f"{len(result.lanes)} lanes (orange: above threshold {result.threshold:.2g})"]
    rows += [f"{lane.id}: {lane.model}{', dashed' if lane.dashed else ''}, {lane.length_m:.1f} m"
             for lane in result.lanes]
    line_h = 18 * scale
    width = max(cv2.getTextSize(r, font, 0.5 * scale, thick)[0][0] for r in rows) + 40 * scale
    cv2.rectangle(image, (5, 5), (min(camera.width - 1, 5 + width), 10 + line_h * len(rows)), (0, 0, 0), -1)
    for i, r in enumerate(rows):
        y = 5 + line_h * (i + 1)
        if i:
            color = tuple(int(c) for c in PALETTE[result.lanes[i - 1].id % len(PALETTE)])
            cv2.line(image, (12, y - 5 * scale), (12 + 18 * scale, y - 5 * scale), color, 3 * scale)
        cv2.putText(image, r, (12 + (24 * scale if i else 0), y), font, 0.5 * scale, (255, 255, 255), thick,
                    cv2.LINE_AA)
    axes = "north up" if result.frame.geographic or result.frame.crs else "+x right, +y up"
    cv2.putText(image, axes, (camera.width - 130 * scale, camera.height - 10 * scale), font, 0.45 * scale,
                (200, 200, 200), thick, cv2.LINE_AA)
    return image


def _write_text_atomic(path: Path, text_: str) -> Path:
    from crossdomain.io.atomic import write_atomic
    return write_atomic(path, lambda tmp: tmp.write_text(text_, encoding="utf-8"))


def _write_cloud(cloud: PointCloud, result: LaneResult, folder: Path, input_path: Path | None) -> Path:
    from crossdomain.io.atomic import write_atomic
    from crossdomain.io.clouds import cloud_format, write_cloud

    ext = input_path.suffix.lower() if input_path is not None else ".ply"
    fmt = cloud_format(f"x{ext}")
    if fmt in ("kitti", "e57"):
        ext = ".ply"
    target = folder / f"lanes_cloud{ext}"
    labelled = PointCloud(cloud.xyz, {**cloud.fields, "lane": result.point_lane}, cloud.crs)
    if fmt == "text" and result.frame.geographic:
        names = ["lat", "lon", "alt"]
        cols = [cloud.xyz[:, 1], cloud.xyz[:, 0], cloud.xyz[:, 2]]
        for name, values in labelled.fields.items():
            if values.ndim == 1:
                names.append(name)
                cols.append(values)
        table = np.column_stack([c.astype(np.float64) for c in cols])
        fmts = ["%.10f", "%.10f", "%.4f"] + ["%d" if np.issubdtype(c.dtype, np.integer) else "%.9g" for c in cols[3:]]
        sep = "," if ext == ".csv" else " "
        return write_atomic(target, lambda tmp: np.savetxt(tmp, table, fmt=fmts, delimiter=sep,
                                                           header=sep.join(names), comments=""))
    return write_cloud(labelled, target)


def write_lane_outputs(result: LaneResult, cloud: PointCloud, folder: str | os.PathLike, *,
                       config: LaneConfig = LaneConfig(), input_path: str | os.PathLike | None = None) -> dict[str, Path]:
    """Write every output of a lane run into ``folder`` (created; module notes). Returns name -> path.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.pipelines.lanes import detect_lanes
    >>> from crossdomain.synthetic.road import RoadConfig, make_road
    >>> cloud = make_road(RoadConfig(n_markings=2, length_m=10.0, clutter=False)).cloud
    >>> paths = write_lane_outputs(detect_lanes(cloud), cloud, Path(tempfile.mkdtemp()) / "lanes")
    >>> sorted(p.name for p in paths.values())
    ['lanes.geojson', 'lanes.json', 'lanes_bev.png', 'lanes_cloud.ply', 'lanes_config.yaml']
    """
    from crossdomain.io.images import write_image

    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "geojson": _write_text_atomic(out / "lanes.geojson", json.dumps(lanes_geojson(result)) + "\n"),
        "json": _write_text_atomic(out / "lanes.json", json.dumps(lanes_json(result, config), indent=2) + "\n"),
        "cloud": _write_cloud(cloud, result, out, Path(input_path) if input_path is not None else None),
        "png": write_image(out / "lanes_bev.png", render_lanes_bev(result)),
        "config": config.save(out / "lanes_config.yaml"),
    }
    return paths

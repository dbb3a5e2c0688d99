"""``crossdomain lanes INPUT --out DIR``: lane markings of a road cloud from its lidar intensity."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import click

from crossdomain.cli.options import bin_layout_option

from crossdomain.pipelines.lanes.detect import LaneConfig

_HELP = {
    "voxel_size_m": "Voxel side of the max-intensity downsampling (m).",
    "outlier_radius_m": "Radius outlier removal: search radius (m).",
    "outlier_min_neighbors": "Radius outlier removal: other voxels needed within the radius (0: off).",
    "plane_distance_m": "RANSAC inlier band of the road plane (m).",
    "plane_iterations": "RANSAC hypotheses at most.",
    "max_tilt_deg": "Steepest road plane accepted (degrees).",
    "road_tile_m": "Side of the tiles with a road plane each (m; 0: one plane).",
    "intensity_threshold": "'relative' (the road's median + k robust spreads), an absolute value on normalised "
                           "intensity (0-1; the paper's 0.5), or 'otsu'.",
    "relative_k": "Robust spreads (1.4826 MAD) above the asphalt's median of the relative threshold.",
    "surface_cell_m": "Cells of the continuous road surface (m).",
    "surface_link_m": "Surface cells this close are compared (m; spans a lidar's ring gaps).",
    "max_step_m": "Largest step between linked surface cells (m): kerbs and verges are steps.",
    "max_height_m": "Largest height of a road voxel above its local surface (m).",
    "max_marking_width_m": "Widest marking stripe (m).",
    "intensity_scale": "Raw intensity full scale (e.g. 100, 255), or 'auto'.",
    "direction": "Start of the heading search.",
    "max_curvature_per_m": "Sharpest bend searched (1 / smallest radius, 1/m).",
    "cluster_eps_m": "DBSCAN eps on lateral offsets (m).",
    "cluster_min_points": "DBSCAN min_samples, at least (more on dense scans: docs/lanes.md).",
    "min_lane_length_m": "Shortest lane kept (m along the road).",
    "min_lane_coverage": "Fraction of the 1 m steps along a lane that must hold paint, at least.",
    "min_lane_contrast": "Paint proportion in a lane's strip over its side strips', at least.",
    "quadratic_min_gain": "Quadratic instead of line when it cuts the RMS residual by this fraction.",
    "dash_gap_m": "Gaps longer than this (m) make a lane dashed.",
    "seed": "Random seed.",
}


def _number_or_word(value: str) -> float | str:
    try:
        return float(value)
    except ValueError:
        return value


def _config_options(func):
    for f in reversed(dataclasses.fields(LaneConfig)):
        flag = "--" + f.name.replace("_", "-")
        if f.name == "direction":
            kind = click.Choice(["hough", "pca"])
        elif isinstance(f.default, bool):
            kind = bool
        elif isinstance(f.default, int):
            kind = int
        elif isinstance(f.default, float) and f.type in (float, "float"):
            kind = float
        else:
            kind = str
        func = click.option(flag, f.name, type=kind, default=None,
                            help=f"{_HELP.get(f.name, f.name)} [default: {f.default}]")(func)
    return func


@click.command("lanes")
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Output folder (created).")
@click.option("--columns", default=None, metavar="SPEC",
              help="Text input: column names, e.g. 'lat lon alt intensity' (as for crossdomain info).")
@bin_layout_option
@click.option("--config", "config_path", default=None, type=click.Path(dir_okay=False),
              help="LaneConfig file (YAML/JSON); options given here override it.")
@_config_options
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar over the stages.")
@click.option("--report/--no-report", default=True, show_default=True,
              help="Write report.html (the voxels by lane and stage in a 3D viewer, the lanes table, the picture).")
def lanes(input_path: str, out_dir: str, columns: str | None, bin_layout: str | None, config_path: str | None,
          progress: bool, report: bool, **overrides) -> None:
    """Lane markings of INPUT (.csv/.txt rows of lat lon alt intensity, .las .laz .ply .pcd, KITTI .bin).

    Writes lanes.geojson, lanes.json, lanes_cloud.<ext> (a 'lane' field, -1 off lane),
    lanes_bev.png and lanes_config.yaml into --out, and prints one summary line.

    Example: crossdomain lanes road.csv --columns 'lat lon alt intensity' --out lanes/
    """
    from crossdomain.pipelines.lanes.detect import detect_lanes
    from crossdomain.pipelines.lanes.outputs import read_lane_input, write_lane_outputs

    config = LaneConfig.load(config_path) if config_path is not None else LaneConfig()
    given = {k: v for k, v in overrides.items() if v is not None}
    for name in ("intensity_threshold", "intensity_scale"):
        if name in given:
            given[name] = _number_or_word(given[name])
    config = LaneConfig.from_dict({**config.to_dict(), **given})
    cloud = read_lane_input(input_path, columns=columns, bin_layout=bin_layout)
    result = detect_lanes(cloud, config=config, progress=progress and sys.stderr.isatty())
    paths = write_lane_outputs(result, cloud, out_dir, config=config, input_path=input_path)
    click.echo(result.summary())
    if report and len(result.voxels):  # an empty cloud has nothing to show
        click.echo(f"{_write_report(Path(out_dir), input_path, cloud, result, paths)}: report")
    if result.message:
        click.echo(f"note: {result.message}", err=True)


def _write_report(out, input_path, cloud, result, paths):
    """Manifest + report of a lane run: the voxels (local metric frame) by lane and by stage, the lanes table."""
    import numpy as np

    from crossdomain.core.classmap import ClassMap
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io.clouds import write_cloud
    from crossdomain.io.runs import write_run_manifest
    from crossdomain.report import build_report

    classes = ClassMap(("outlier or off road", "road surface", "lane marking"),
                       colors=((160, 160, 160), (70, 70, 90), (255, 200, 0)))
    stage = np.where(result.voxel_lane >= 0, 2, np.where(result.road, 1, 0)).astype(np.int32)
    grey = np.clip(result.voxel_intensity * 255, 0, 255).astype(np.uint8)
    voxels = PointCloud(result.voxels, {"labels": stage, "lane": result.voxel_lane.astype(np.int32),
                                        "colors": np.repeat(grey[:, None], 3, axis=1)})
    cloud_file = write_cloud(voxels, out / "lanes_voxels.ply")
    rows = [[lane.id, lane.model, lane.points, "yes" if lane.dashed else "no", round(lane.length_m, 2),
             round(lane.fit.rms_m, 4)] for lane in result.lanes]
    return build_report(write_run_manifest(
        out / "run.json", command="lanes", class_map=classes, cloud=cloud_file,
        inputs=[{"path": str(input_path), "points": len(cloud), **({"crs": str(cloud.crs)} if cloud.crs else {})}],
        config=paths["config"], pictures=[(paths["png"], "Bird's-eye intensity with the lanes found, numbered")],
        timings_s=result.timings,
        tables=[{"title": f"Lanes ({len(result.lanes)})", "columns": ["id", "model", "points", "dashed", "length_m",
                                                                   "rms_m"], "rows": rows}],
        notes=[f"The viewer shows the {len(voxels):,} voxels of the run (voxel centroids in the local metric "
               "frame, grey = normalised intensity); lanes_cloud holds every input point with its lane.",
               result.summary()]))

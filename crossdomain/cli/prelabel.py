"""``crossdomain prelabel-rgbd``: pre-label every frame of an RGB-D dataset with GPCP."""

from __future__ import annotations

import click

from crossdomain.cli.options import parse_classes

SPEC_HELP = ("Segmenter SPEC: torchvision:NAME:WEIGHTS_FILE|pretrained|random (the paper's model is "
             "torchvision:deeplabv3_resnet101:pretrained, downloaded once), pixel-rf:MODEL_FILE, masks:DIR, "
             "python:MODULE:CALLABLE.")


@click.command("prelabel-rgbd")
@click.argument("frames_dir", type=click.Path())
@click.option("--format", "fmt", type=click.Choice(["plain", "tum", "sunrgbd", "nyu"]), default="plain",
              show_default=True, help="Dataset layout (listed above).")
@click.option("--segmenter", "spec", required=True, help=SPEC_HELP)
@click.option("--out", "out_dir", required=True, type=click.Path(), help="Output folder (created; resumed when it exists).")
@click.option("--classes", default=None, help="Class names of masks: / python: SPECs: a JSON/YAML file or 'background,a,b'.")
@click.option("--camera", "camera_path", default=None, type=click.Path(),
              help="Camera file (JSON/YAML, or an Open3D intrinsic JSON) for every frame.")
@click.option("--camera-preset", default=None, type=click.Choice(["primesense", "tum", "sunrgbd", "nyu"]),
              help="A preset camera for every frame instead of --camera.")
@click.option("--depth-units-per-m", type=float, default=None, help="plain: depth values per metre [default: 1000].")
@click.option("--config", "config_path", default=None, type=click.Path(), help="GPCP config (YAML/JSON).")
@click.option("--rotation-noise-deg", type=float, default=None, help="Std of the virtual view's random rotation (overrides --config).")
@click.option("--translation-noise-m", type=float, default=None, help="Std of its random translation (overrides --config).")
@click.option("--seed", type=int, default=None, help="Seed of the perturbation (overrides --config).")
@click.option("--color-by", type=click.Choice(["labels", "rgb"]), default="labels", show_default=True,
              help="PLY colours: class palette or the photo's colours.")
@click.option("--render/--no-render", default=False, show_default=True, help="Also write <frame>.png, a render of the labelled cloud.")
@click.option("--agreement/--no-agreement", default=True, show_default=True,
              help="Segment the real photo too and report the agreement with the virtual view.")
@click.option("--assume-registered", is_flag=True, help="nyu: take colour pixel (r, c) for depth pixel (r, c).")
@click.option("--max-dt", type=float, default=0.02, show_default=True, help="tum/nyu: largest colour-depth time difference (s).")
@click.option("--sun-depth", type=click.Choice(["depth", "depth_bfx"]), default="depth", show_default=True,
              help="sunrgbd: raw or filled depth.")
@click.option("--skip-bad", is_flag=True, help="Record unreadable frames as failed in summary.csv and go on.")
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda for torch segmenters.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@click.option("--report/--no-report", default=True, show_default=True,
              help="Write report.html (the first labelled frame in a 3D viewer, the per-frame table) in --out.")
def prelabel(frames_dir, fmt, spec, out_dir, classes, camera_path, camera_preset, depth_units_per_m, config_path,
             rotation_noise_deg, translation_noise_m, seed, color_by, render, agreement, assume_registered, max_dt,
             sun_depth, skip_bad, device, progress, report) -> None:
    """Label every RGB-D frame of FRAMES_DIR with GPCP: one labelled PLY per frame, summary.csv.

    Each frame becomes a cloud, is projected into a virtual image, segmented, and every point
    takes the label at its pixel (-1 where hidden or outside). Frames whose PLY already exists
    in --out are skipped, so a stopped run resumes.

    \b
    Layouts (--format):
      plain    color/ (or rgb/, image/) + depth/ paired by file stem; camera*.json in FRAMES_DIR
               or --camera
      tum      rgb/ + depth/ (or rgb.txt, depth.txt), nearest timestamps within --max-dt
      sunrgbd  frame folders with image/, depth/ (or depth_bfx/) and intrinsics.txt
      nyu      raw dumps r-<t>-<n>.ppm + d-<t>-<n>.pgm, nearest timestamps (--assume-registered)

    Example: crossdomain prelabel-rgbd SUNRGBD/kv2 --format sunrgbd
    --segmenter torchvision:deeplabv3_resnet101:pretrained --out prelabels/
    """
    from dataclasses import replace

    from crossdomain.core.camera import PinholeCamera
    from crossdomain.core.errors import ValidationError
    from crossdomain.io.cameras import read_camera
    from crossdomain.io.rgbd import PRESET_CAMERAS
    from crossdomain.pipelines.rgbd.gpcp import GPCPConfig
    from crossdomain.pipelines.rgbd.prelabel import PrelabelOptions, default_camera, discover_frames, prelabel_dataset
    from crossdomain.segmenters import get_segmenter

    if camera_path is not None and camera_preset is not None:
        raise ValidationError("--camera, --camera-preset: give one of them, not both")
    if depth_units_per_m is not None and fmt != "plain":
        raise ValidationError(f"--depth-units-per-m: the {fmt} format fixes its own depth units")
    frames = discover_frames(frames_dir, format=fmt, max_time_difference_s=max_dt, sun_depth=sun_depth)
    camera = None
    if camera_path is not None:
        camera = read_camera(camera_path)
        if not isinstance(camera, PinholeCamera):
            raise ValidationError(f"--camera: {camera_path} holds a {type(camera).__name__}, expected a pinhole camera")
    elif camera_preset is not None:
        camera = PRESET_CAMERAS[camera_preset]
    elif fmt == "plain":
        camera = default_camera(frames_dir)
        if camera is None:
            raise ValidationError(f"--camera: the plain format has no default intrinsics and {frames_dir} holds no "
                                  "(single) camera*.json; pass --camera FILE or --camera-preset NAME")
    config = GPCPConfig.load(config_path) if config_path is not None else GPCPConfig()
    overrides = {k: v for k, v in (("rotation_noise_deg", rotation_noise_deg), ("translation_noise_m", translation_noise_m),
                                   ("seed", seed)) if v is not None}
    config = replace(config, **overrides)
    options = PrelabelOptions(format=fmt, gpcp=config, color_by=color_by, render_png=render, agreement=agreement,
                              assume_registered=assume_registered, depth_units_per_m=depth_units_per_m,
                              max_time_difference_s=max_dt, sun_depth=sun_depth)
    segmenter = get_segmenter(spec, device=device, class_map=parse_classes(classes))
    summary = prelabel_dataset(frames, segmenter, out_dir, options=options, camera=camera, segmenter_spec=spec,
                               skip_bad=skip_bad, progress=progress)
    click.echo(f"prelabel-rgbd: {summary.written} frames labelled, {summary.skipped} already done, "
               f"{summary.failed} failed -> {out_dir}")
    if report and any(r.get("status") == "labelled" for r in summary.rows):
        click.echo(f"{_write_report(out_dir, frames, summary, segmenter, options, camera, spec)}: report")
    if summary.failed:
        click.echo(f"crossdomain: {summary.failed} frames failed, see {out_dir}/summary.csv", err=True)


def _write_report(out_dir, frames, summary, segmenter, options, camera, spec):
    """Manifest + report of a pre-labelling run: the first labelled frame in the viewer, every frame in a table."""
    from pathlib import Path

    from crossdomain.core.rigid import Rigid3
    from crossdomain.geometry.render import render_labels
    from crossdomain.io import read_cloud
    from crossdomain.io.rgbd import read_rgbd
    from crossdomain.io.runs import view_entry, write_run_manifest, write_view_thumbnails
    from crossdomain.pipelines.rgbd.prelabel import SUMMARY_COLUMNS
    from crossdomain.report import build_report

    out = Path(out_dir)
    first = next(r for r in summary.rows if r.get("status") == "labelled")
    pair = next(p for p in frames if p.name == first["name"])
    frame = read_rgbd(pair.color, pair.depth, format=options.format, camera=camera,
                      depth_units_per_m=options.depth_units_per_m if options.format == "plain" else None)
    cloud = read_cloud(out / f"{pair.name}.ply")

    class _View:  # the frame's own camera at the origin of its cloud's frame
        name, camera, cam_from_world = pair.name, frame.camera, Rigid3.identity()

    mask = render_labels(frame.camera, Rigid3.identity(), cloud, cloud.fields["labels"], radius_px=1)
    photo, mask_file = write_view_thumbnails(out / "report_views", pair.name, frame.color, mask, segmenter.class_map)
    view = view_entry(_View, image=photo, mask=mask_file, mask_source="the frame's labelled points drawn in its photo")
    columns = [c for c in SUMMARY_COLUMNS if c not in ("color", "depth")]
    rows = [[_number(r.get(c)) for c in columns] for r in summary.rows]
    return build_report(write_run_manifest(
        out / "run.json", command="prelabel-rgbd", class_map=segmenter.class_map, cloud=out / f"{pair.name}.ply",
        inputs=[{"path": str(p.color), "points": None} for p in frames[:1]] + [{"path": f"{len(frames)} frames"}],
        views=[view], config=out / "prelabel.json", up=(0.0, -1.0, 0.0),
        tables=[{"title": f"Frames ({len(summary.rows)}; segmenter {spec})", "columns": columns, "rows": rows}],
        notes=[f"The viewer shows frame {pair.name} in its camera frame; summary.csv lists every frame."]))


def _number(value):
    """summary.csv values are text: numbers back to numbers for the report's table."""
    if value in (None, ""):
        return None
    try:
        return int(value)
    except (TypeError, ValueError):
        try:
            return float(value)
        except (TypeError, ValueError):
            return value

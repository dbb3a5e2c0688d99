"""``crossdomain incremental``: object instances over a sequence of labelled, registered scans."""

from __future__ import annotations

import click


@click.command("incremental")
@click.argument("scans_dir", type=click.Path())
@click.option("--poses", "poses_path", required=True, type=click.Path(),
              help="KITTI poses.txt (12 numbers a line, world_from_scan row-major) or a CSV of name + 4x4.")
@click.option("--out", "out_dir", required=True, type=click.Path(), help="Output folder (created).")
@click.option("--resume", is_flag=True, help="Continue the run whose map state is in --out.")
@click.option("--calib", "calib_path", default=None, type=click.Path(),
              help="SemanticKITTI calib.txt: poses are camera-0 poses, conjugated by its Tr.")
@click.option("--config", "config_path", default=None, type=click.Path(), help="IncrementalConfig (YAML/JSON).")
@click.option("--ignore-labels", default=None,
              help="Comma-separated classes that get no instance (e.g. 0 for SemanticKITTI's unlabeled).")
@click.option("--truth-field", default=None, help="A field of ground-truth instance ids: scores NMI/AMI/ARI/V-measure.")
@click.option("--segmenter", "spec", default=None,
              help="Online labelling: label each scan from its photo with this segmenter SPEC (masks:DIR, "
                   "torchvision:NAME:WEIGHTS, pixel-rf:FILE, python:MODULE:CALLABLE) instead of its labels field.")
@click.option("--model", "model_path", default=None, type=click.Path(),
              help="Online labelling without photos: label each scan with this 3D network (crossdomain train3d).")
@click.option("--photos", "photos_dir", default=None, type=click.Path(), help="One photo per scan, same stem.")
@click.option("--camera", "camera_path", default=None, type=click.Path(), help="The photos' camera file.")
@click.option("--cam-from-scan", "mount_path", default=None, type=click.Path(),
              help="JSON/YAML transform scan -> camera ({rotation, translation} or {matrix}).")
@click.option("--classes", default=None, help="Class names of masks: / python: SPECs: a JSON/YAML file or 'background,a,b'.")
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda for torch segmenters.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@click.option("--report/--no-report", default=True, show_default=True,
              help="Write report.html (the map in a 3D viewer by instance and class, instances and scans tables).")
def incremental(scans_dir, poses_path, out_dir, resume, calib_path, config_path, ignore_labels, truth_field,
                spec, model_path, photos_dir, camera_path, mount_path, classes, device, progress, report) -> None:
    """Segment object instances scan by scan (after the disaster-site paper's Algorithm 1).

    SCANS_DIR holds PLY/LAS/LAZ/PCD scans with a `labels` field, or KITTI .bin scans with
    SemanticKITTI .label files beside them (semantic id in the low 16 bits), in natural name
    order (scan_2 before scan_10). The default join rule smooths each point's class over its
    neighbourhood, holds back groups under min_instance_points and merges instances a group
    joins (beyond the paper, for noisy predicted classes); `join_rule: paper` in --config runs
    Algorithm 1 as written. Writes map.ply (x y z, labels, classes, instance), instances.csv,
    scans.csv (one report per scan), instances_top.png and state/ (the map after every scan,
    so --resume continues a killed run); warns when consecutive scans do not line up or a
    class lies mostly beyond the crop. With --segmenter the labels come from the photo of each
    scan (--photos, --camera, --cam-from-scan) by label transfer; with --model from a 3D
    network trained by `crossdomain train3d` (no photos).

    Example: crossdomain incremental sequences/08/velodyne --poses sequences/08/poses.txt
    --calib sequences/08/calib.txt --ignore-labels 0 --out map08/
    """
    import json
    from dataclasses import replace
    from pathlib import Path

    from crossdomain.core.errors import ValidationError
    from crossdomain.io.config import load_config
    from crossdomain.pipelines.incremental.map import IncrementalConfig
    from crossdomain.pipelines.incremental.sequence import (list_scans, poses_for, read_calib_tr, read_poses,
                                                            run_sequence)

    config = load_config(IncrementalConfig, config_path) if config_path is not None else IncrementalConfig()
    if ignore_labels is not None:
        try:
            values = tuple(int(v) for v in ignore_labels.split(",") if v.strip())
        except ValueError:
            raise ValidationError(f"--ignore-labels: expected comma-separated integers, got {ignore_labels!r}") from None
        config = replace(config, ignore_labels=values)
    scans = list_scans(scans_dir)
    calib = read_calib_tr(calib_path) if calib_path is not None else None
    poses = poses_for(scans, read_poses(poses_path, calib_tr=calib))
    labeller = None
    online = {"--photos": photos_dir, "--camera": camera_path, "--cam-from-scan": mount_path}
    if model_path is not None:
        if spec is not None:
            raise ValidationError("--model, --segmenter: label scans with one of them, not both")
        labeller = _network_labeller(model_path, device)
    if spec is not None:
        missing = [k for k, v in online.items() if v is None]
        if missing:
            raise ValidationError(f"--segmenter: online labelling also needs {', '.join(missing)}")
        labeller = _photo_labeller(spec, photos_dir, camera_path, mount_path, classes, device)
    elif any(v is not None for v in online.values()):
        raise ValidationError(f"{', '.join(k for k, v in online.items() if v is not None)}: only used with --segmenter")
    import warnings
    with warnings.catch_warnings():  # run_sequence's warnings, as one line each on stderr below
        warnings.simplefilter("ignore", UserWarning)
        res = run_sequence(scans, poses, out_dir, config=config, resume=resume, truth_field=truth_field,
                           labeller=labeller, progress=progress)
    for note in res.warnings:
        click.echo(f"warning: {note}", err=True)
    m = res.map
    inst = m.instances()
    beyond = sum(int(r["points_beyond_crop"]) for r in res.reports)
    crop = f"beyond the {config.crop_m:g} m crop" if config.crop_m is not None else "beyond the crop"
    line = (f"incremental: {len(scans)} scans ({res.resumed_from} resumed), {len(m):,} map points "
            f"({beyond:,} scan points {crop}), {len(inst['id'])} instances, "
            f"{int((m.instance_ids < 0).sum()):,} points without one -> {out_dir}")
    scores = None
    if res.truth is not None:
        from crossdomain.io.atomic import write_atomic
        from crossdomain.pipelines.incremental.scores import instance_scores
        scores = instance_scores(m.instance_ids, res.truth, m.classes)
        write_atomic(Path(out_dir) / "metrics.json", lambda tmp: tmp.write_text(json.dumps(scores, indent=2) + "\n"))
        line += (f"; NMI {scores['nmi']:.3f} ARI {scores['ari']:.3f} homogeneity {scores['homogeneity']:.3f} "
                 f"completeness {scores['completeness']:.3f}, {scores['instances_per_object']:.2f} instances per "
                 f"object, {100 * scores['small_share']:.1f} % of points in instances under {scores['small_points']} "
                 f"points")
    click.echo(line)
    if report and not len(m):
        click.echo("report: none, the map is empty (map.ply, instances.csv and scans.csv are written, empty)")
    elif report:
        from crossdomain.cli.options import parse_classes

        names = labeller.class_map if labeller is not None and hasattr(labeller, "class_map") else parse_classes(classes)
        click.echo(f"{_write_report(Path(out_dir), scans_dir, res, names, scores)}: report")


def _write_report(out, scans_dir, res, class_map, scores):
    """Manifest + report of an incremental run: the map by instance and class, instances and
    scans tables, the over-segmentation per class when scored."""
    import numpy as np

    from crossdomain.core.classmap import ClassMap
    from crossdomain.io.runs import write_run_manifest
    from crossdomain.pipelines.incremental.sequence import INSTANCE_COLUMNS
    from crossdomain.report import build_report

    m = res.map
    top = int(m.labels.max()) if len(m) else 0
    if class_map is None or len(class_map) <= top:  # semantic ids without names (SemanticKITTI's raw ids, ...)
        class_map = ClassMap(tuple(f"class {i}" for i in range(top + 1)))
    inst = m.instances()
    order = np.argsort(-inst["points"], kind="stable")[:200]
    rows = [[int(inst["id"][i]), class_map.names[int(inst["label"][i])], int(inst["points"][i]),
             *np.round(inst["bbox_min"][i], 2).tolist(), *np.round(inst["bbox_max"][i], 2).tolist(),
             int(inst["first_scan"][i]), int(inst["last_scan"][i])] for i in order]
    scan_cols = ["scan", "name", "points_in", "points_beyond_crop", "points_new", "points_touched", "opened", "joined",
                 "merges", "instances", "small_instances", "pending", "align_residual_m", "seconds"]
    tables = [{"title": f"Instances ({len(inst['id'])}; the {len(rows)} largest)", "columns": list(INSTANCE_COLUMNS),
               "rows": rows},
              {"title": f"Scans ({len(res.reports)})", "columns": scan_cols,
               "rows": [[r.get(c, "") for c in scan_cols] for r in res.reports]}]
    if scores is not None:
        cols = ["class", "objects", "instances", "instances_per_object", "small_instances", "small_share",
                "unassigned_share", "homogeneity", "completeness"]

        def fmt(v):
            return round(v, 4) if isinstance(v, float) else v
        name = {str(i): n for i, n in enumerate(class_map.names)}
        tables.append({"title": f"Over-segmentation per class (small: under {scores['small_points']} points)",
                       "columns": cols,
                       "rows": [["all", *[fmt(scores[c]) for c in cols[1:]]]] + [
                           [name.get(k, k), *[fmt(v.get(c, "")) for c in cols[1:]]]
                           for k, v in scores["per_class"].items()]})
    notes = [f"{len(m):,} map points from {len(res.reports)} scans; colour by instance to see the objects."]
    notes += [f"warning: {w}" for w in res.warnings]
    return build_report(write_run_manifest(
        out / "run.json", command="incremental", class_map=class_map, cloud=out / "map.ply",
        inputs=[{"path": str(scans_dir), "points": int(sum(r["points_in"] for r in res.reports))}],
        metrics=out / "metrics.json" if scores is not None else None, config=out / "config.json",
        timings_s={"instance steps (all scans)": float(sum(r["seconds"] for r in res.reports))},
        pictures=[(out / "instances_top.png", "Top view by instance (grey: no instance)")],
        tables=tables, notes=notes))


def _network_labeller(model_path, device):
    """``labeller(scan_path, points_in_scan)`` of a trained 3D network, with its class map."""
    from crossdomain.learn3d import PointLabeller

    net = PointLabeller(model_path, device=device)

    def labeller(scan_path, points_in_scan):
        return net(points_in_scan)

    labeller.class_map = net.class_map
    return labeller


def _photo_labeller(spec, photos_dir, camera_path, mount_path, classes, device):
    import json
    from pathlib import Path

    from crossdomain.cli.options import parse_classes
    from crossdomain.core.errors import FileFormatError, ValidationError
    from crossdomain.core.rigid import Rigid3
    from crossdomain.io.cameras import read_camera
    from crossdomain.pipelines.incremental.sequence import photo_labeller
    from crossdomain.segmenters import get_segmenter

    if not Path(photos_dir).is_dir():
        raise FileNotFoundError(f"--photos: {photos_dir}: no such folder")
    mount = Path(mount_path)
    if not mount.is_file():
        raise FileNotFoundError(f"--cam-from-scan: {mount}: no such file")
    try:
        if mount.suffix.lower() in (".yaml", ".yml"):
            import yaml
            doc = yaml.safe_load(mount.read_text())
        else:
            doc = json.loads(mount.read_text())
    except Exception as exc:  # json.JSONDecodeError, yaml.YAMLError
        raise FileFormatError(f"--cam-from-scan: {mount}: not valid JSON/YAML ({' '.join(str(exc).split())})") from None
    try:
        cam_from_scan = Rigid3.from_dict(doc)
    except ValidationError as exc:
        raise ValidationError(f"--cam-from-scan: {mount}: {exc}") from None
    segmenter = get_segmenter(spec, device=device, class_map=parse_classes(classes))
    labeller = photo_labeller(segmenter, read_camera(camera_path), cam_from_scan, photos_dir)
    labeller.class_map = segmenter.class_map  # names for the report
    return labeller

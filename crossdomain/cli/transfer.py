"""``crossdomain transfer``: label a cloud from segmented photos."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import click

from crossdomain.cli.options import parse_classes, read_views

SPEC_HELP = (
    "Segmenter SPEC: masks:DIR (one mask per photo, same file stem: PNG/TIFF/PGM of class ids, 0/255 or JPEG "
    "masks of one class, or any values with --mask-values), "
    "torchvision:NAME[:WEIGHTS_FILE|pretrained] (e.g. torchvision:deeplabv3_resnet50:weights.pt), "
    "pixel-rf:MODEL_FILE (a trained pixel classifier), python:MODULE:CALLABLE."
)


@click.command("transfer")
@click.option("--cloud", "cloud_path", required=True, type=click.Path(),
              help="Input cloud (PLY, LAS/LAZ, PCD, E57, XYZ, ...), a COLMAP sparse model folder (with its tracks) or "
                   "a dense fused.ply (with fused.ply.vis beside it).")
@click.option("--rig", required=True, type=click.Path(), help="Rig file (JSON/YAML) or COLMAP sparse model folder.")
@click.option("--images", "images_dir", required=True, type=click.Path(), help="Folder holding the rig's photos.")
@click.option("--segmenter", "spec", required=True, help=SPEC_HELP)
@click.option("--out", "out_path", required=True, type=click.Path(), help="Labelled cloud to write (.las/.laz/.ply/...).")
@click.option("--classes", default=None, help="Class names: a JSON/YAML file or 'background,deck,...' (masks: and python: SPECs).")
@click.option("--mask-values", default=None,
              help="masks: SPEC only: how pixel values become classes: auto (default: binary for 0/255 or JPEG masks of "
                   "two classes, else ids), ids, binary, or VALUE=CLASS,... (e.g. 0=background,255=crack; V=ignore).")
@click.option("--refine/--no-refine", default=False, show_default=True,
              help="Region growing + quantile filtering after voting (the bridge workflow).")
@click.option("--config", "config_path", default=None, type=click.Path(), help="Bridge pipeline config (YAML/JSON) for --refine.")
@click.option("--radius-px", type=int, default=None,
              help="Fixed z-buffer splat radius (override); default: the coverage rule, per view, tile and direction.")
@click.option("--visibility", type=click.Choice(["auto", "zbuffer", "tracks", "both"]), default="auto", show_default=True,
              help="zbuffer, the cloud's own observations (tracks: SfM tracks or MVS .vis), or both; auto: tracks for "
                   "a sparse model, both for fused.ply + .vis, zbuffer otherwise.")
@click.option("--min-agreement", type=float, default=0.5, show_default=True, help="Share of votes the winning class needs.")
@click.option("--weighting", type=click.Choice(["uniform", "confidence"]), default="uniform", show_default=True)
@click.option("--votes", "votes_path", default=None, type=click.Path(), help="Vote table .npz: resumed when it exists, saved after.")
@click.option("--truth-field", default=None, help="Field of the input cloud with ground-truth labels: writes metrics.")
@click.option("--metrics", "metrics_path", default=None, type=click.Path(), help="Metrics JSON (default: beside --out).")
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda for torch segmenters.")
@click.option("--progress/--no-progress", default=True, show_default=True)
def transfer(cloud_path, rig, images_dir, spec, out_path, classes, mask_values, refine, config_path, radius_px, visibility,
             min_agreement, weighting, votes_path, truth_field, metrics_path, device, progress) -> None:
    """Label every point of CLOUD from the photos of RIG by multi-view voting.

    Each photo is segmented, the points it really sees (z-buffer visibility) take the label at
    their pixel, and each point gets the majority label of its views (-1 where no view saw it).
    The output holds every input point with the fields labels, confidence, votes and views.

    Example: crossdomain transfer --cloud scan.las --rig rig.json --images photos/
    --segmenter masks:masks/ --classes background,abutment,deck,railing --out labelled.las
    """
    from crossdomain.core.errors import ValidationError
    from crossdomain.io import write_cloud
    from crossdomain.io.colmap import read_cloud_observations
    from crossdomain.io.atomic import write_atomic
    from crossdomain.segmenters import get_segmenter
    from crossdomain.transfer.labels import TransferConfig, transfer_labels
    from crossdomain.transfer.votes import VoteTable

    out = Path(out_path)
    if not out.parent.is_dir():
        raise ValidationError(f"--out: folder {out.parent} does not exist")
    class_map = parse_classes(classes)
    views = read_views(rig)
    if not Path(images_dir).is_dir():
        raise FileNotFoundError(f"--images: {images_dir}: no such folder")
    from crossdomain.io.cameras import check_images
    check_images([v.name for v in views], images_dir, what=f"--rig {rig}")
    segmenter = get_segmenter(spec, device=device, class_map=class_map)
    if mask_values is not None:
        from crossdomain.segmenters.masks import MaskFolderSegmenter, parse_mask_values
        if not isinstance(segmenter, MaskFolderSegmenter):
            raise ValidationError(f"--mask-values: only for a masks:DIR segmenter, got {spec!r}")
        try:
            segmenter.values = parse_mask_values(mask_values, segmenter.class_map)
        except ValidationError as exc:
            raise ValidationError(f"--mask-values: {exc}") from None
    cloud, observations = read_cloud_observations(cloud_path)
    truth = None
    if truth_field is not None:
        if truth_field not in cloud.fields:
            raise ValidationError(f"--truth-field: {cloud_path} has no field {truth_field!r} (it has {sorted(cloud.fields)})")
        truth = cloud.fields[truth_field].astype("int64")
    table = None
    if votes_path is not None and Path(votes_path).exists():
        table = VoteTable.load(votes_path)
    if radius_px is not None and radius_px < 0:
        raise ValidationError(f"--radius-px: expected >= 0, got {radius_px}")
    config = TransferConfig(radius_px=radius_px, min_agreement=min_agreement, weighting=weighting, visibility=visibility)
    if visibility in ("tracks", "both") and observations is None:
        raise ValidationError(f"--visibility {visibility}: {cloud_path} carries no observations (a COLMAP sparse model "
                              "folder has tracks, a fused.ply its fused.ply.vis)")
    res = transfer_labels(cloud, views, segmenter, images=images_dir, config=config, table=table,
                          observations=observations, progress=progress)
    if votes_path is not None:
        res.table.save(votes_path)
    labelled = res.cloud
    stages = {"projected": labelled.fields["labels"].copy()}
    meta: dict = {"transfer": config.to_dict()}
    if refine:
        from crossdomain.pipelines.bridge import BridgeConfig, refine_labels
        bridge_cfg = BridgeConfig.load(config_path) if config_path else BridgeConfig()
        refined = refine_labels(labelled, segmenter.class_map, config=bridge_cfg, progress=progress)
        stages.update(refined.stages)
        labelled.set_field("labels", refined.labels)
        meta["bridge"] = bridge_cfg.to_dict()
    write_cloud(labelled, out, class_map=segmenter.class_map)
    seen = labelled.fields["views"] > 0
    for report in res.views:
        click.echo(f"  {report.describe()}")
    click.echo(f"{out}: {len(labelled):,} points, {int(seen.sum()):,} seen by a view, "
               f"{int((labelled.fields['labels'] >= 0).sum()):,} labelled, {len(res.views)} views")
    if truth is not None:
        from crossdomain.metrics import segmentation_scores

        names = segmenter.class_map.names
        metrics = {stage: segmentation_scores(lab, truth, num_classes=len(names), class_names=names, seen=seen)
                   for stage, lab in stages.items()}
        metrics["config"] = meta
        metrics["views"] = [{"name": r.name, "seen": r.seen, "labelled": r.labelled, **asdict(r.visibility),
                             "hidden_share": r.visibility.hidden_share} for r in res.views]
        mpath = Path(metrics_path) if metrics_path else out.with_suffix(".metrics.json")
        write_atomic(mpath, lambda tmp: tmp.write_text(json.dumps(metrics, indent=2)))
        for stage, m in metrics.items():
            if stage not in ("config", "views"):
                click.echo(f"{stage:>22}: OA {m['oa']:.3f}  mIoU {m['miou']:.3f}  mean recall {m['mean']['recall']:.3f}")

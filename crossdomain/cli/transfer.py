"""``crossdomain transfer``: label a cloud from segmented photos."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

import click

from crossdomain.cli.options import (bin_layout_option, make_parent, output_path, parse_classes, parse_remap,
                                     mask_summary, read_views, read_with_warnings)

SPEC_HELP = (
    "Segmenter SPEC: masks:DIR (one mask per photo, at the photo's relative path or with its file stem: "
    "PNG/TIFF/PGM of class ids, 0/255 or JPEG masks of one class, or any values with --mask-values), "
    "torchvision:NAME:WEIGHTS_FILE|pretrained|random (e.g. torchvision:deeplabv3_resnet50:weights.pt; random: "
    "untrained, for smoke tests), "
    "pixel-rf:MODEL_FILE (a trained pixel classifier), hf:DIR (a transformers model saved with save_pretrained), "
    "sam:DIR (SAM prompted by --seeds), python:MODULE:CALLABLE."
)


@click.command("transfer")
@click.option("--cloud", "cloud_path", required=True, type=click.Path(),
              help="Input cloud (PLY, LAS/LAZ, PCD, E57, XYZ, ...), a COLMAP sparse model folder (with its tracks) or "
                   "a dense fused.ply (with fused.ply.vis beside it).")
@bin_layout_option
@click.option("--rig", required=True, type=click.Path(), help="Rig file (JSON/YAML) or COLMAP sparse model folder.")
@click.option("--images", "images_dir", required=True, type=click.Path(), help="Folder holding the rig's photos.")
@click.option("--segmenter", "spec", required=True, help=SPEC_HELP)
@click.option("--out", "out_path", required=True, type=click.Path(), help="Labelled cloud to write (.las/.laz/.ply/...).")
@click.option("--classes", default=None, help="Class names: a JSON/YAML file or 'background,deck,...' (masks:, python:, sam: SPECs; with --remap, the target classes).")
@click.option("--mask-values", default=None,
              help="masks: SPEC only: how pixel values become classes: auto (default: binary for 0/255 or JPEG masks of "
                   "two classes, else ids), ids, binary, or VALUE=CLASS,... (e.g. 0=background,255=crack; V=ignore).")
@click.option("--remap", "remap_path", default=None, type=click.Path(),
              help="JSON/YAML file mapping the segmenter's class names onto --classes (e.g. wall: abutment); unmapped classes become background.")
@click.option("--seeds", "seed_field", default=None, help="Field of --cloud with a few labelled points (class ids of --classes, -1 = not labelled): the prompts of sam: SPECs.")
@click.option("--seed-instances", "instance_field", default=None, help="Field of --cloud with instance ids (-1 = none): box prompts for sam: SPECs.")
@click.option("--sam-grid", type=int, default=0, show_default=True, help="sam: prompt an N x N point grid (0 = prompt the seeds); seeds classify the masks.")
@click.option("--refine/--no-refine", default=False, show_default=True,
              help="Region growing + quantile filtering after voting (the bridge workflow).")
@click.option("--config", "config_path", default=None, type=click.Path(),
              help="Bridge pipeline config (YAML/JSON) for --refine. The default filter rules are the paper's "
                   "(its verticality rule names abutment and railing and is skipped, with a warning, for classes "
                   "you lack); bind rules to your classes with e.g. 'rules: [{classes: [board], feature: "
                   "verticality, keep_if: above, quantile: 0.75}]' (docs/refine.md).")
@click.option("--radius-px", type=int, default=None,
              help="Fixed z-buffer splat radius (override); default: the coverage rule, per view, tile and direction.")
@click.option("--visibility", type=click.Choice(["auto", "zbuffer", "tracks", "both"]), default="auto", show_default=True,
              help="zbuffer, the cloud's own observations (tracks: SfM tracks or MVS .vis), or both; auto: tracks for "
                   "a sparse model, both for fused.ply + .vis, zbuffer otherwise.")
@click.option("--min-agreement", type=float, default=0.5, show_default=True, help="Share of votes the winning class needs.")
@click.option("--min-votes", type=click.IntRange(min=1), default=1, show_default=True,
              help="Views that must vote for a class at a point before it gets a label (a count, whatever --weighting).")
@click.option("--weighting", type=click.Choice(["uniform", "confidence"]), default="uniform", show_default=True)
@click.option("--votes", "votes_path", default=None, type=click.Path(),
              help="Vote table .npz: resumed when it exists (it must be of the same cloud, classes and view poses), saved after.")
@click.option("--truth-field", default=None, help="Field of the input cloud with ground-truth labels: writes metrics.")
@click.option("--metrics", "metrics_path", default=None, type=click.Path(), help="Metrics JSON (default: beside --out).")
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda for torch segmenters.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@click.option("--scheduler", default=None,
              help="Run the views as Dask tasks: sync, threads, local (worker processes on this machine) or "
                   "tcp://HOST:PORT (a dask.distributed scheduler; its workers must see --images at the same path). "
                   "Same labels as the default in-process run, bit for bit.")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Threads or worker processes [default: one per core].")
@click.option("--checkpoint", "checkpoint_dir", default=None, type=click.Path(),
              help="Folder: the vote table after every batch of views; the same command run again resumes there.")
@click.option("--batch-size", type=click.IntRange(min=1), default=8, show_default=True, help="Views per batch (checkpoint interval).")
@click.option("--tile-size", "tile_size", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Out-of-core: stream the LAS/LAZ --cloud into XY tiles of this size in metres and write --out chunk "
                   "by chunk (memory bounded by a tile and a photo, not by the cloud; same labels). docs/scale.md.")
@click.option("--halo", type=click.FloatRange(min=0, min_open=True), default=None,
              help="--tile-size with --refine: the first halo tried per tile, metres [default: twice the tile's largest "
                   "k-th-neighbour distance; grown until every kNN list is the whole cloud's]. docs/scale.md.")
@click.option("--report/--no-report", default=True, show_default=True,
              help="Write OUT_STEM.report.html (3D viewer, scores, photos with masks) and OUT_STEM.run.json beside --out.")
def transfer(cloud_path, bin_layout, rig, images_dir, spec, out_path, classes, mask_values, remap_path, seed_field,
             instance_field, sam_grid, refine, config_path, radius_px, visibility, min_agreement, min_votes, weighting,
             votes_path, truth_field, metrics_path, device, progress, scheduler, workers, checkpoint_dir, batch_size, tile_size,
             halo, report) -> None:
    """Label every point of CLOUD from the photos of RIG by multi-view voting.

    Each photo is segmented, the points it really sees take the label at their pixel, and each
    point gets the majority label of its views (-1 where no view saw it). What a photo sees
    (--visibility): a z-buffer of the cloud, or the cloud's own observations (the tracks of a
    COLMAP sparse model, the default for one; the .vis of a fused.ply, with the z-buffer).
    The output holds every input point with the fields labels, confidence, votes and views.
    A LAS/LAZ output of a LAS/LAZ input keeps the input's scales, offsets, point format and
    VLRs, and its classification (as the extra dimension classification_in).

    Example: crossdomain transfer --cloud scan.las --rig rig.json --images photos/
    --segmenter masks:masks/ --classes background,abutment,deck,railing --out labelled.las
    """
    from crossdomain.core.errors import ValidationError
    from crossdomain.io import write_cloud
    from crossdomain.transfer.labels import TransferConfig, transfer_labels, visibility_mode

    progress = progress and sys.stderr.isatty()   # no bars in logs and pipes
    out, class_map, views, remap = _check_options(out_path, metrics_path, votes_path, classes, rig, images_dir,
                                                  remap_path, spec, scheduler, checkpoint_dir, tile_size,
                                                  cloud_path, bin_layout, halo)
    segmenter = _segmenter(spec, device, class_map, remap, mask_values)
    if tile_size is not None:
        from crossdomain.cli.transfer_tiled import transfer_tiled_command
        return transfer_tiled_command(
            cloud_path=cloud_path, views=views, images_dir=images_dir, segmenter=segmenter,
            spec=_spec(spec, device, class_map, remap, mask_values), out=out, visibility=visibility,
            radius_px=radius_px, min_agreement=min_agreement, min_votes=min_votes, weighting=weighting,
            refine=refine, config_path=config_path, votes_path=votes_path, truth_field=truth_field, report=report,
            progress=progress, scheduler=scheduler, workers=workers, checkpoint_dir=checkpoint_dir,
            batch_size=batch_size, tile_size=tile_size, halo=halo)
    cloud, observations, truth, table = _read_inputs(cloud_path, bin_layout, truth_field, votes_path, segmenter,
                                                     views)
    resumed = len(table.views_done) if table is not None else 0
    if radius_px is not None and radius_px < 0:
        raise ValidationError(f"--radius-px: expected >= 0, got {radius_px}")
    config = TransferConfig(radius_px=radius_px, min_agreement=min_agreement, min_votes=min_votes,
                            weighting=weighting, visibility=visibility)
    if visibility in ("tracks", "both") and observations is None:
        raise ValidationError(f"--visibility {visibility}: {cloud_path} carries no observations (a COLMAP sparse model "
                              "folder has tracks, a fused.ply its fused.ply.vis)")
    segmenter = _seeded(segmenter, spec, cloud, seed_field, instance_field, sam_grid, config, cloud_path)
    make_parent(out)   # the inputs are checked: the output's folder may be made now
    clock = {"start": time.perf_counter()}
    thumbs: dict[str, tuple] = {}
    keep_thumbnails = _thumbnail_keeper(thumbs, out, segmenter.class_map)
    if scheduler is None and checkpoint_dir is None:
        res = transfer_labels(cloud, views, segmenter, images=images_dir, config=config, table=table,
                              observations=observations, progress=progress, on_view=keep_thumbnails if report else None)
    else:
        res = _transfer_parallel(cloud, views, segmenter, _spec(spec, device, class_map, remap, mask_values),
                                 images_dir, config, table, scheduler or "sync", workers, batch_size, checkpoint_dir,
                                 progress, observations)
    timings = {"segmentation, projection and voting": time.perf_counter() - clock["start"]}
    if votes_path is not None:
        res.table.save(make_parent(Path(votes_path)))
    labelled = res.cloud
    stages = {"projected": labelled.fields["labels"].copy()}
    meta: dict = {"transfer": config.to_dict()}
    refined = _refine(labelled, segmenter, stages, meta, timings, config_path, truth, progress) if refine else None
    if len(stages) > 1:
        for stage, lab in stages.items():
            labelled.set_field(f"labels_{stage}", lab)
    if truth is not None:
        labelled.set_field("truth", truth.astype("int32"))
    las = {Path(p).suffix.lower() for p in (cloud_path, out)} <= {".las", ".laz"}
    write_cloud(labelled, out, class_map=segmenter.class_map, las_template=cloud_path if las else None)
    seen = labelled.fields["views"] > 0
    for view_report in res.views:
        click.echo(f"  {view_report.describe()}")
    mask_note = mask_summary(segmenter)
    if mask_note:
        click.echo(mask_note)
    mpath = None
    click.echo(f"{out}: {len(labelled):,} points, {int(seen.sum()):,} seen by a view, "
               f"{int((labelled.fields['labels'] >= 0).sum()):,} labelled, {len(res.table.views_done)} views"
               + (f" ({resumed} of them resumed from --votes)" if resumed else ""))
    if truth is not None:
        mpath = _write_metrics(stages, truth, segmenter, seen, views, meta, refined, res, metrics_path, out)
    if report:
        mode = visibility_mode(config, observations)
        settings = {"segmenter": spec, "visibility": mode + (" (auto)" if visibility == "auto" else ""),
                    "classes": list(segmenter.class_map.names), "mask values": mask_values,
                    "remap": remap, "min agreement": min_agreement, "min votes": min_votes, "weighting": weighting,
                    **({} if mode == "tracks" else
                       {"splat radius px": "coverage rule" if radius_px is None else radius_px}),
                    "refine": refine, "device": device, "scheduler": scheduler or "in-process"}
        _write_report(out, cloud, cloud_path, rig, images_dir, views, res.views, thumbs, segmenter, spec, settings,
                      mpath if truth is not None else None, config_path, timings, votes_path,
                      [n for n in (mask_note,) if n])


def _seeded(segmenter, spec, cloud, seed_field, instance_field, sam_grid, config, cloud_path):
    """A ``sam:`` segmenter prompted from the cloud's seeds (``--seeds`` and friends refused for others)."""
    from crossdomain.core.errors import ValidationError

    if spec.startswith("sam:"):
        from crossdomain.cli.options import seeded
        return seeded(segmenter, cloud, seed_field, instance_field, sam_grid, config=config, cloud_path=cloud_path)
    if seed_field or instance_field or sam_grid:
        raise ValidationError("--seeds, --seed-instances, --sam-grid: only for sam: segmenters")
    return segmenter


def _thumbnail_keeper(thumbs: dict, out: Path, class_map):
    """``on_view`` of transfer_labels: each view's photo and mask thumbnails, kept in ``thumbs`` for the report."""
    def keep(view, image, labels) -> None:
        from crossdomain.io.runs import write_view_thumbnails
        thumbs[view.name] = write_view_thumbnails(out.with_name(f"{out.stem}_views"), view.name, image, labels, class_map)
    return keep


def _check_options(out_path, metrics_path, votes_path, classes, rig, images_dir, remap_path, spec, scheduler,
                   checkpoint_dir, tile_size, cloud_path, bin_layout, halo):
    """``(out, class map or None, views, remap or None)`` of ``transfer``: the options checked
    before anything is read or written."""
    from crossdomain.core.errors import ValidationError
    from crossdomain.io.cameras import check_images

    out = output_path(out_path)
    for option, value in (("--metrics", metrics_path), ("--votes", votes_path)):
        if value is not None:
            output_path(value, option)
    class_map = parse_classes(classes)
    views = read_views(rig)
    if not Path(images_dir).is_dir():
        raise FileNotFoundError(f"--images: {images_dir}: no such folder")
    check_images([v.name for v in views], images_dir, what=f"--rig {rig}")
    remap = parse_remap(remap_path)
    if remap is not None and (class_map is None or spec.startswith("sam:")):
        raise ValidationError("--remap: give --classes, the classes the names map onto (sam: SPECs take --classes only)")
    if spec.startswith("sam:") and (scheduler is not None or checkpoint_dir is not None or tile_size is not None):
        raise ValidationError("--scheduler/--checkpoint/--tile-size: not with a sam: segmenter (run it in-process)")
    if bin_layout is not None and Path(cloud_path).suffix.lower() != ".bin":
        raise ValidationError(f"--bin-layout: only for a .bin --cloud, got {cloud_path}")
    if halo is not None and tile_size is None:
        raise ValidationError("--halo: only with --tile-size")
    return out, class_map, views, remap


def _segmenter(spec, device, class_map, remap, mask_values):
    """The segmenter of ``--segmenter`` with ``--classes``, ``--remap`` and ``--mask-values`` applied."""
    from crossdomain.core.errors import ValidationError
    from crossdomain.segmenters import get_segmenter

    if remap is not None:
        segmenter = get_segmenter(spec, device=device, remap_to=class_map, remap=remap)
    else:
        segmenter = get_segmenter(spec, device=device, class_map=class_map)
    if mask_values is not None:
        from crossdomain.segmenters.masks import MaskFolderSegmenter, parse_mask_values
        if not isinstance(segmenter, MaskFolderSegmenter):
            raise ValidationError(f"--mask-values: only for a masks:DIR segmenter, got {spec!r}")
        try:
            segmenter.values = parse_mask_values(mask_values, segmenter.class_map)
        except ValidationError as exc:
            raise ValidationError(f"--mask-values: {exc}") from None
    return segmenter


def _read_inputs(cloud_path, bin_layout, truth_field, votes_path, segmenter, views):
    """``(cloud, observations or None, truth or None, vote table or None)`` of ``transfer``, checked."""
    from crossdomain.core.errors import ValidationError
    from crossdomain.io.clouds import read_cloud_observations
    from crossdomain.transfer.votes import VoteTable

    cloud, observations = read_with_warnings(read_cloud_observations, cloud_path, bin_layout=bin_layout)
    if len(cloud) == 0:
        raise ValidationError(f"--cloud: {cloud_path} holds no points; nothing to label (nothing written)")
    truth = None
    if truth_field is not None:
        if truth_field not in cloud.fields:
            raise ValidationError(f"--truth-field: {cloud_path} has no field {truth_field!r} (it has {sorted(cloud.fields)})")
        truth = cloud.fields[truth_field].astype("int64")
    table = None
    if votes_path is not None and Path(votes_path).suffix != ".npz":
        raise ValidationError(f"--votes: expected a vote table file ending in .npz, got {votes_path}")
    if votes_path is not None and Path(votes_path).exists():
        table = VoteTable.load(votes_path)
        table.check(cloud.xyz, segmenter.class_map, views, name=f"--votes {votes_path}")
    return cloud, observations, truth, table


def _refine(labelled, segmenter, stages, meta, timings, config_path, truth, progress):
    """``--refine``: the bridge refinement of the voted labels, recorded in ``labelled``, ``stages``,
    ``meta`` and ``timings``; the RefineResult."""
    import warnings

    from crossdomain.pipelines.bridge.workflow import BridgeConfig, refine_labels
    bridge_cfg = BridgeConfig.load(config_path) if config_path else BridgeConfig()
    t_refine = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        refined = refine_labels(labelled, segmenter.class_map, config=bridge_cfg, truth=truth, progress=progress)
    timings["refinement"] = time.perf_counter() - t_refine
    for message in refined.warnings:
        click.echo(f"warning: {message}", err=True)
    click.echo(refined.summary(segmenter.class_map.names, stages["projected"]))
    stages.update(refined.stages)
    labelled.set_field("labels", refined.labels)
    meta["bridge"] = bridge_cfg.to_dict()
    return refined


def _write_metrics(stages, truth, segmenter, seen, views, meta, refined, res, metrics_path, out):
    """Score every stage against ``truth``, write the metrics JSON, print a line per stage; its path."""
    from crossdomain.io.atomic import write_atomic
    from crossdomain.metrics import metrics_document

    names = segmenter.class_map.names
    doc = metrics_document(stages, truth, class_names=names, seen=seen, views=len(views), config=meta)
    if refined is not None:  # per-stage extras: points per class, what each rule removed
        for stage, extra in refined.stage_report(names, stages["projected"]).items():
            doc["stages"][stage].update(extra)
    # per view: what it saw and labelled ("views" is their count)
    doc["view_reports"] = [{"name": r.name, "seen": r.seen, "labelled": r.labelled, **asdict(r.visibility),
                            "hidden_share": r.visibility.hidden_share} for r in res.views]
    mpath = make_parent(Path(metrics_path)) if metrics_path else out.with_suffix(".metrics.json")
    write_atomic(mpath, lambda tmp: tmp.write_text(json.dumps(doc, indent=2)))

    def f3(v) -> str:
        return "n/a" if v is None else f"{v:.3f}"

    for stage, m in doc["stages"].items():
        click.echo(f"{stage:>22}: OA {f3(m['oa'])}  mIoU {f3(m['miou'])}  mean recall {f3(m['mean']['recall'])}"
                   "  (means over the classes but background)")
    return mpath


def _write_report(out, cloud, cloud_path, rig, images_dir, views, reports, thumbs, segmenter, spec, settings,
                  metrics, config_path, timings, votes_path, notes) -> None:
    """``OUT_STEM.run.json`` (inputs relative to its folder, the run's settings, each view's
    printed line) and ``OUT_STEM.report.html``."""
    from crossdomain.io.runs import view_entry, write_run_manifest
    from crossdomain.report import build_report
    from crossdomain.report.data import up_from_cameras

    source = f"segmenter {spec}"
    lines = {r.name: r.describe() for r in reports}
    entries = [view_entry(v, image=thumbs[v.name][0], mask=thumbs[v.name][1], mask_source=source,
                          report=lines.get(v.name)) if v.name in thumbs else view_entry(v, report=lines.get(v.name))
               for v in views]
    if len(thumbs) != len(views):
        notes = notes + [f"{len(views) - len(thumbs)} views came from the resumed vote table {votes_path}; "
                         "their photos are not shown."]
    cloud_entry = {"path": str(cloud_path), "role": "cloud", "points": len(cloud),
                   **({"crs": str(cloud.crs)} if cloud.crs else {})}
    if Path(rig).resolve() == Path(cloud_path).resolve():   # a COLMAP model: the cloud and the rig
        cloud_entry.update(role="cloud and rig", views=len(views))
        inputs = [cloud_entry]
    else:
        inputs = [cloud_entry, {"path": str(rig), "role": "rig", "views": len(views)}]
    inputs.append({"path": str(images_dir), "role": "photos"})
    manifest = write_run_manifest(
        out.with_name(f"{out.stem}.run.json"), command="transfer", class_map=segmenter.class_map, cloud=out,
        inputs=inputs, views=entries, metrics=metrics, config=config_path, timings_s=timings, notes=notes,
        settings=settings, up=up_from_cameras([v.cam_from_world for v in views], crs=cloud.crs))
    click.echo(f"{build_report(manifest)}: report")


def _spec(spec, device, class_map, remap, mask_values):
    """What worker processes build their own segmenter from (crossdomain.parallel.views.SegmenterSpec)."""
    from crossdomain.parallel.views import SegmenterSpec

    return SegmenterSpec(spec, device, None if class_map is None else tuple(class_map.names),
                         None if remap is None else tuple(sorted(remap.items())), mask_values)


def _transfer_parallel(cloud, views, segmenter, spec, images_dir, config, table, scheduler, workers,
                       batch_size, checkpoint_dir, progress, observations):
    """transfer_labels with the views as Dask tasks (crossdomain.parallel.views); same result."""
    from crossdomain.parallel.views import transfer_votes_parallel
    from crossdomain.transfer.labels import TransferResult, resolve_cloud

    # in this process the segmenter is shared; worker processes build their own from the SPEC
    seg = segmenter if scheduler in ("sync", "threads") else spec
    table, reports = transfer_votes_parallel(table, cloud.xyz, views, seg, images_dir, config=config,
                                             normals=cloud.fields.get("normals"), observations=observations,
                                             scheduler=scheduler, workers=workers,
                                             batch_size=batch_size, checkpoint=checkpoint_dir,
                                             identity=spec.identity() if checkpoint_dir is not None else None,
                                             progress=progress)
    return TransferResult(cloud=resolve_cloud(cloud, table, config=config), table=table, views=reports)

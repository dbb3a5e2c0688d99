"""``crossdomain transfer --tile-size``: the out-of-core path (crossdomain.parallel.tiled, tiled_refine)."""

from __future__ import annotations

from pathlib import Path

import click

from crossdomain.core.errors import ValidationError

#: Output fields of a tiled run and their LAS extra-dimension types.
FIELDS = {"labels": "i4", "confidence": "f4", "votes": "f4", "views": "i4"}


def transfer_tiled_command(*, cloud_path, views, images_dir, segmenter, spec, out: Path, visibility, radius_px,
                           min_agreement, min_votes, weighting, refine, config_path, votes_path, truth_field, report,
                           progress, scheduler, workers, checkpoint_dir, batch_size, tile_size, halo) -> None:
    """Tile the LAS/LAZ cloud, vote per view over the tiles, refine per tile (``--refine``), write
    ``out`` chunk by chunk."""
    from crossdomain.io.las_stream import stream_las_fields
    from crossdomain.parallel.tiled import result_chunks, temporary_work, transfer_tiled
    from crossdomain.parallel.tiles import tile_las
    from crossdomain.transfer.labels import TransferConfig

    las = {".las", ".laz"}
    if Path(cloud_path).suffix.lower() not in las or out.suffix.lower() not in las:
        raise ValidationError(f"--tile-size: streams LAS/LAZ to LAS/LAZ; got --cloud {cloud_path} and --out {out}")
    from crossdomain.io.las import refuse_copc_target

    refuse_copc_target(out, "--out")
    if not Path(cloud_path).is_file():
        raise FileNotFoundError(f"--cloud: {cloud_path}: no such file")
    from crossdomain.io.las import read_las_layout

    read_las_layout(cloud_path, "--cloud")   # a readable LAS/LAZ header, before any work is done
    import laspy

    with laspy.open(str(cloud_path)) as reader:
        if reader.header.point_count == 0:
            raise ValidationError(f"--cloud: {cloud_path} holds no points; nothing to label (nothing written)")
    for flag, value in (("--votes", votes_path), ("--truth-field", truth_field)):
        if value is not None:
            raise ValidationError(f"{flag}: not with --tile-size yet (docs/scale.md, 'Not yet here')")
    if (config_path is not None or halo is not None) and not refine:
        raise ValidationError(f"{'--config' if config_path is not None else '--halo'}: only with --refine")
    if visibility in ("tracks", "both"):
        raise ValidationError(f"--visibility {visibility}: --tile-size runs use the z-buffer")
    if radius_px is not None and radius_px < 0:
        raise ValidationError(f"--radius-px: expected >= 0, got {radius_px}")
    config = TransferConfig(radius_px=radius_px, min_agreement=min_agreement, min_votes=min_votes,
                            weighting=weighting, visibility="zbuffer")
    scheduler = scheduler or "sync"
    seg = segmenter if scheduler in ("sync", "threads") else spec
    from crossdomain.cli.options import make_parent

    make_parent(out)   # the inputs are checked
    with temporary_work(checkpoint_dir, out) as work:
        tiles = tile_las(cloud_path, Path(work) / "tiles", tile_size_m=float(tile_size))
        click.echo(f"{cloud_path}: {tiles.num_points:,} points in {len(tiles.tiles)} tiles of {tile_size:g} m",
                   err=True)
        reports = transfer_tiled(tiles, views, seg, str(Path(images_dir).resolve()), work=work, config=config,
                                 scheduler=scheduler, workers=workers, batch_size=batch_size,
                                 identity=spec.identity() if checkpoint_dir is not None else None,
                                 progress=progress)
        fields = dict(FIELDS)
        if refine:
            import warnings

            from crossdomain.parallel.tiled_refine import refine_tiled
            from crossdomain.pipelines.bridge.workflow import STAGES, BridgeConfig

            bridge_cfg = BridgeConfig.load(config_path) if config_path else BridgeConfig()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                info = refine_tiled(tiles, work, segmenter.class_map, config=bridge_cfg, halo_m=halo,
                                    scheduler=scheduler, workers=workers, progress=progress)
            for message in info["warnings"]:
                click.echo(f"warning: {message}", err=True)
            click.echo(f"refinement: {info['regions']:,} regions, halo up to {info['halo_m']:.2f} m", err=True)
            fields.update({f"labels_{stage}": "i4" for stage in STAGES})
        counts = {"seen": 0, "labelled": 0}

        def chunks():
            refined = result_chunks(tiles, work, "refined") if refine else None
            for res in result_chunks(tiles, work):
                counts["seen"] += int((res["views"] > 0).sum())
                values = {name: res[name] for name in FIELDS}
                if refined is not None:
                    ref = next(refined)
                    values.update({f"labels_{stage}": ref[stage] for stage in STAGES[1:]},
                                  labels=ref["labels"], labels_projected=res["labels"])
                counts["labelled"] += int((values["labels"] >= 0).sum())
                yield values

        stream_las_fields(cloud_path, out, chunks(), fields=fields, class_map=segmenter.class_map,
                          chunk_points=tiles.chunk_points)
    for r in reports:
        click.echo(f"  {r.describe()}")
    from crossdomain.cli.options import mask_summary

    mask_note = mask_summary(segmenter)
    if mask_note:
        click.echo(mask_note)
    click.echo(f"{out}: {tiles.num_points:,} points, {counts['seen']:,} seen by a view, {counts['labelled']:,} "
               f"labelled, {len(reports)} views ({len(tiles.tiles)} tiles)")
    if report:
        click.echo("note: no HTML report for --tile-size runs (--no-report to silence this)", err=True)

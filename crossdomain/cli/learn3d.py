"""``crossdomain train3d`` and ``crossdomain predict3d``: the 3D network on labelled clouds."""

from __future__ import annotations

import math
from pathlib import Path

import click
import numpy as np

from crossdomain.cli.options import parse_classes


@click.command("train3d")
@click.argument("clouds", nargs=-1, required=True, type=click.Path())
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False),
              help="Weights file to write (.pt); OUT.ckpt.pt and OUT.history.json go beside it.")
@click.option("--val", "val_clouds", multiple=True, type=click.Path(), help="Validation cloud with labels (repeatable): mIoU per epoch.")
@click.option("--classes", default=None, help="Class names: a JSON/YAML file or 'background,deck,...' [default: 0..C-1].")
@click.option("--config", "config_path", default=None, type=click.Path(), help="Training config (YAML/JSON, TrainConfig fields); options below override it.")
@click.option("--epochs", type=int, default=None, help="Epochs [default: 50].")
@click.option("--steps-per-epoch", type=int, default=None, help="Steps per epoch [default: labelled points / (batch * points)].")
@click.option("--batch-size", type=int, default=None, help="Blocks per step [default: 8].")
@click.option("--points", "num_points", type=int, default=None, help="Points per block [default: 4096].")
@click.option("--block-size", "block_size_m", type=float, default=None, help="Block side in metres [default: 10].")
@click.option("--width", type=float, default=None, help="Multiply every layer width (0.25: a quarter of the paper's sizes).")
@click.option("--k", type=int, default=None, help="Neighbours of the edge convolutions [default: 20].")
@click.option("--lr", type=float, default=None, help="Adam learning rate [default: 0.001].")
@click.option("--seed", type=int, default=None, help="Seed of the weights and of every step [default: 0].")
@click.option("--init", "init_path", default=None, type=click.Path(), help="Start from a weights file of the same classes.")
@click.option("--resume/--no-resume", default=False, show_default=True, help="Continue from OUT.ckpt.pt when it exists.")
@click.option("--device", default=None, help="cpu, cuda or cuda:N [default: cpu].")
@click.option("--arch", default=None, type=click.Choice(["dgpointnet", "pointnet", "pointnet2", "dgcnn", "contextual"]),
              help="Network: DGPointNet, its PointNet / PointNet++ baselines, DGCNN (its ablation) or 'contextual', "
                   "the lane paper's network [default: dgpointnet].")
@click.option("--features", default=None, metavar="FIELD,...",
              help="Fields fed to the network besides geometry, e.g. 'intensity' or 'intensity,colors,normals' "
                   "(each divided by its sensor's full scale); needed again at prediction.")
@click.option("--ensemble", type=int, default=None,
              help="Bagging: train N networks on disjoint random shares of the training blocks, saved as one file "
                   "whose predictions average them [default: 1].")
@click.option("--label-field", default=None, help="Field holding the training labels [default: labels].")
@click.option("--binary/--no-binary", "binary_labels", default=None,
              help="Class 1 where --label-field >= 0, class 0 elsewhere: the 'lane' field of 'crossdomain lanes' "
                   "as marking / not marking.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="A progress bar per epoch.")
def train3d(clouds, out_path, val_clouds, classes, config_path, epochs, steps_per_epoch, batch_size, num_points,
            block_size_m, width, k, lr, seed, init_path, resume, device, arch, features, ensemble, label_field,
            binary_labels, progress) -> None:
    """Train the 3D network (DGPointNet: PointNet + DGCNN, or --arch) on labelled CLOUDS, e.g. the
    outputs of 'crossdomain transfer': their 'labels' (-1 = unlabelled, ignored) and 'confidence'
    (weights the loss). Prints the loss and validation mIoU of each epoch.

    Example: crossdomain train3d labelled_a.las labelled_b.las --val labelled_c.las --out model.pt

    Lane markings learnt from the classical pipeline: crossdomain train3d road_a/lanes_cloud.ply
    --label-field lane --binary --classes road,marking --features intensity --arch contextual --out lanes.pt
    """
    from dataclasses import replace

    from crossdomain.core.errors import ValidationError
    from crossdomain.segmenters._torch import require_torch

    require_torch("crossdomain train3d")
    from crossdomain.learn3d.config import TrainConfig
    from crossdomain.learn3d.train import train_network

    config = TrainConfig.load(config_path) if config_path else TrainConfig()
    top = {k_: v for k_, v in {"epochs": epochs, "steps_per_epoch": steps_per_epoch, "batch_size": batch_size, "lr": lr,
                               "seed": seed, "device": device, "arch": arch, "features": features, "ensemble": ensemble,
                               "label_field": label_field, "binary_labels": binary_labels}.items() if v is not None}
    blocks = {k_: v for k_, v in {"num_points": num_points, "block_size_m": block_size_m}.items() if v is not None}
    net = config.net if k is None else replace(config.net, k=k)
    pn2, ctx = config.pointnet2, config.contextual
    if width is not None:
        net, pn2, ctx = net.scaled(width), pn2.scaled(width), ctx.scaled(width)
    config = replace(config, **top, net=net, pointnet2=pn2, contextual=ctx, blocks=replace(config.blocks, **blocks))
    epochs_total = config.epochs

    def report(stats) -> None:
        miou = "n/a" if math.isnan(stats.val_miou) else f"{stats.val_miou:.4f}"
        click.echo(f"epoch {stats.epoch}/{epochs_total}  loss {stats.train_loss:.4f}  val mIoU {miou}  ({stats.seconds:.1f} s)")

    if config.ensemble > 1:
        from crossdomain.learn3d.ensemble import train_ensemble

        if init_path is not None:
            raise ValidationError("--init: an ensemble trains its members from scratch; drop --init or --ensemble")
        r = train_ensemble(list(clouds), out_path, class_map=parse_classes(classes), config=config, val=list(val_clouds),
                           resume=resume, progress=progress, on_epoch=report,
                           on_member=lambda m, n: click.echo(f"member {m}/{n}"))
        miou = "" if math.isnan(r.val_miou) else f"; ensemble val mIoU {r.val_miou:.4f}"
        click.echo(f"wrote {r.weights_path} ({len(r.members)} members: "
                   f"{', '.join(m.weights_path.name for m in r.members)}){miou}")
        return
    result = train_network(list(clouds), out_path, class_map=parse_classes(classes), config=config, val=list(val_clouds),
                           resume=resume, init=init_path, progress=progress, on_epoch=report)
    click.echo(f"wrote {result.weights_path} (epoch {result.best_epoch}), {result.checkpoint_path}, {result.history_path}")


@click.command("predict3d")
@click.argument("cloud_path", metavar="CLOUD", type=click.Path())
@click.option("--model", "model_path", required=True, type=click.Path(), help="Weights file written by 'crossdomain train3d'.")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False), help="Labelled cloud to write (.ply/.las/...).")
@click.option("--tile-size", "tile_size_m", type=float, default=None,
              help="Stream a LAS/LAZ CLOUD into a LAS/LAZ --out in tiles of this side (m) [default: automatic above "
                   "10M points, else in memory].")
@click.option("--batch-size", default=8, show_default=True, type=int, help="Blocks per forward pass.")
@click.option("--truth-field", default=None, help="Field of CLOUD with ground-truth labels: prints OA and mIoU.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the split of large blocks.")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda or cuda:N.")
@click.option("--progress/--no-progress", default=True, show_default=True)
def predict3d(cloud_path, model_path, out_path, tile_size_m, batch_size, truth_field, seed, device, progress) -> None:
    """Label every point of CLOUD with a trained 3D network: overlapping blocks, votes averaged.

    The output holds every input point and field, with 'labels' (the network's class; the
    input's labels, if any, kept as 'labels_input') and 'score' (mean probability of that class
    over the blocks that saw the point).

    A LAS/LAZ CLOUD written to a LAS/LAZ --out is streamed in tiles (one tile and one chunk of
    the file in memory) when --tile-size is given or when it holds more than 10M points; the
    labels are those of the in-memory run (scores within 1e-5). Other formats are read whole.

    Example: crossdomain predict3d scan.laz --model model.pt --out labelled.ply
    """
    from crossdomain.core.errors import ValidationError
    from crossdomain.io import read_cloud, write_cloud
    from crossdomain.segmenters._torch import require_torch

    require_torch("crossdomain predict3d")
    from crossdomain.learn3d.predict import predict_labels
    from crossdomain.learn3d.weights import load_model

    out = Path(out_path)
    if not out.parent.is_dir():
        raise ValidationError(f"--out: folder {out.parent} does not exist")
    from crossdomain.io.clouds import cloud_format
    cloud_format(out)
    las_in = Path(cloud_path).suffix.lower() in (".las", ".laz")
    las_out = out.suffix.lower() in (".las", ".laz")
    if tile_size_m is not None:
        if not (math.isfinite(tile_size_m) and tile_size_m > 0):
            raise ValidationError(f"--tile-size: expected a side > 0 in metres, got {tile_size_m}")
        if not las_in or not las_out:
            raise ValidationError(f"--tile-size: streaming reads and writes LAS/LAZ; got CLOUD {Path(cloud_path).name} "
                                  f"and --out {out.name}")
    net, info = load_model(model_path, device=device)
    if info.features and tile_size_m is not None:
        raise ValidationError(f"--tile-size: the model reads the fields {[f.name for f in info.features]}, which "
                              "streaming does not carry; label the cloud in memory (no --tile-size)")
    if las_in and las_out and not info.features:
        from crossdomain.parallel import predict3d as streamed

        if not Path(cloud_path).is_file():
            raise ValidationError(f"CLOUD: {cloud_path} does not exist")
        if tile_size_m is None and streamed.las_point_count(cloud_path) > streamed.AUTO_STREAM_POINTS:
            tile_size_m = streamed.auto_tile_size(cloud_path, info.blocks.block_size_m)
        if tile_size_m is not None:
            _predict_streamed(cloud_path, out, net, info, tile_size_m, batch_size, truth_field, seed, device, progress)
            return
    cloud = read_cloud(cloud_path)
    if truth_field is not None and truth_field not in cloud.fields:
        raise ValidationError(f"--truth-field: {cloud_path} has no field {truth_field!r} (it has {sorted(cloud.fields)})")
    from crossdomain.learn3d.features import feature_matrix

    feats = feature_matrix(cloud.fields, info.features, what=f"CLOUD {cloud_path}", n=len(cloud))
    pred = predict_labels(cloud.xyz, net, blocks=info.blocks, batch_size=batch_size, seed=seed, progress=progress,
                          features=feats)
    if "labels" in cloud.fields:
        cloud.set_field("labels_input", cloud.fields["labels"])
    cloud.set_field("labels", pred.labels)
    cloud.set_field("score", pred.score)
    write_cloud(cloud, out, class_map=info.class_map)
    counts = np.bincount(pred.labels, minlength=len(info.class_map))
    _summary(out, len(cloud), counts, float(pred.score.sum(dtype=np.float64)), info, "")
    if truth_field is not None:
        from crossdomain.metrics import segmentation_scores

        truth = cloud.fields[truth_field].astype("int64")
        m = segmentation_scores(pred.labels, truth, num_classes=len(info.class_map), class_names=info.class_map.names)
        click.echo(f"against {truth_field}: OA {m['oa']:.4f}  mIoU {m['miou']:.4f}")


def _summary(out, n, counts, score_sum, info, how) -> None:
    names = ", ".join(f"{name} {int(counts[c]):,}" for c, name in enumerate(info.class_map.names))
    click.echo(f"{out}: {n:,} points labelled{how} ({names}); mean score {score_sum / n if n else 0:.3f}")


def _predict_streamed(cloud_path, out, net, info, tile_size_m, batch_size, truth_field, seed, device, progress) -> None:
    from crossdomain.parallel.predict3d import predict_las
    from crossdomain.parallel.tiled import temporary_work

    with temporary_work(None, out) as work:
        r = predict_las(cloud_path, out, net, info, tile_size_m=tile_size_m, work=work, batch_size=batch_size,
                        device=device, seed=seed, truth_field=truth_field, progress=progress)
    _summary(out, r.num_points, r.counts, r.score_sum, info, f" in {r.num_tiles} tiles of {r.tile_size_m:g} m")
    if r.confusion is not None:
        cm = r.confusion   # as segmentation_scores: IoU over the classes in the truth or the prediction
        tp = np.diag(cm[:, :-1]).astype(np.float64)
        union = cm.sum(axis=1) + cm[:, :-1].sum(axis=0) - tp
        oa = tp.sum() / max(cm.sum(), 1)
        miou = float((tp[union > 0] / union[union > 0]).mean()) if (union > 0).any() else float("nan")
        click.echo(f"against {truth_field}: OA {oa:.4f}  mIoU {miou:.4f}")

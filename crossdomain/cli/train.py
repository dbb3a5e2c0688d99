"""``crossdomain train``: fine-tune a torchvision segmentation model on photos and masks."""

from __future__ import annotations

import math

import click

from crossdomain.segmenters.torchvision_models import SEMANTIC_MODELS


@click.command("train")
@click.option("--images", "images_dir", required=True, type=click.Path(), help="Folder of photos.")
@click.option("--masks", required=True, type=click.Path(),
              help="Folder of masks with the photos' file stems (pixel value = class id, 255 = not labelled), "
                   "or a COCO .json annotation file with polygons.")
@click.option("--classes", "classes_file", required=True, type=click.Path(),
              help="Class names: .txt with one name per line (background first) or a class map .json.")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False),
              help="Weights file to write (.pt); OUT.classes.json and OUT.history.json go beside it.")
@click.option("--model", default="deeplabv3_resnet50", show_default=True, type=click.Choice(SEMANTIC_MODELS))
@click.option("--init", "init", default="none", show_default=True, metavar="none|pretrained|PATH",
              help="Starting weights: untrained, torchvision's pretrained ones (downloaded on this request) "
                   "or a local state dict of the same model.")
@click.option("--epochs", default=10, show_default=True, type=int)
@click.option("--steps-per-epoch", default=None, type=int, help="Optimiser steps per epoch [default: images / batch size].")
@click.option("--batch-size", default=4, show_default=True, type=int)
@click.option("--crop", "crop_px", default=512, show_default=True, type=int, help="Side of the random square crops, pixels.")
@click.option("--lr", default=1e-4, show_default=True, type=float, help="AdamW learning rate.")
@click.option("--val-fraction", default=0.2, show_default=True, type=float, help="Share of images held out for validation.")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda or cuda:N.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar per epoch.")
def train(images_dir: str, masks: str, classes_file: str, out_path: str, model: str, init: str, epochs: int,
          steps_per_epoch: int | None, batch_size: int, crop_px: int, lr: float, val_fraction: float, seed: int,
          device: str, progress: bool) -> None:
    """Replace the classifier head of a torchvision model for your classes and train it on
    photos + masks, with random crops and flips, printing the loss and validation mIoU of each
    epoch. The result loads with --segmenter torchvision:MODEL:OUT."""
    from crossdomain.segmenters.classes import load_class_map
    from crossdomain.segmenters.training import TrainConfig, finetune

    class_map = load_class_map(classes_file)
    config = TrainConfig(model=model, init=None if init == "none" else init, epochs=epochs, steps_per_epoch=steps_per_epoch,
                         batch_size=batch_size, crop_px=crop_px, lr=lr, val_fraction=val_fraction, seed=seed, device=device)

    def report(stats) -> None:
        miou = "n/a" if math.isnan(stats.val_miou) else f"{stats.val_miou:.4f}"
        click.echo(f"epoch {stats.epoch}/{epochs}  loss {stats.train_loss:.4f}  val mIoU {miou}  ({stats.seconds:.1f} s)")

    result = finetune(images_dir, masks, out_path, class_map=class_map, config=config, progress=progress, on_epoch=report)
    click.echo(f"wrote {result.weights_path} (epoch {result.best_epoch}), {result.class_map_path}, {result.history_path}")
    click.echo(f"use it as: --segmenter torchvision:{model}:{result.weights_path}")

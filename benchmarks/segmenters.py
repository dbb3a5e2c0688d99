"""Segmenter benchmarks, ours against the nearest peer in the same process.

1. Pixel random forest vs scikit-image's trainable segmentation (``skimage.future.fit_segmenter``
   / ``predict_segmenter``) with the same features and forest: the peer fits on every labelled
   pixel, ours on at most ``max_pixels_per_class`` per class; fit time, predict time, accuracy on
   an unseen image.
2. Tiled vs whole-image inference of LR-ASPP (untrained weights, timing only) on a 1536x2048
   photo: seconds and the ratio, and the largest difference in class probability.
3. Seconds per 1920x1080 photo of the transformers segmenters (``hf:DIR``, ``sam:DIR``; random
   weights at the published architectures' sizes, saved with ``save_pretrained`` and loaded
   through ``get_segmenter``) next to torchvision's DeepLabV3-ResNet50, all tiled or resized by
   their own rules, on as many threads as torch uses here (2 cores).

Run: ``python benchmarks/segmenters.py`` (a few minutes on 2 cores); ``python
benchmarks/segmenters.py hf`` runs part 3 only.
"""

from __future__ import annotations

import time

import numpy as np

from crossdomain.core.classmap import ClassMap


def scene(seed: int, shape=(384, 512)):
    rng = np.random.default_rng(seed)
    H, W = shape
    image = np.clip(rng.normal(90, 14, (H, W, 3)), 0, 255)
    truth = np.zeros((H, W), np.int32)
    for label, colour, spread in ((1, (200, 120, 100), 14), (2, (40, 160, 40), 30)):
        for _ in range(6):
            y, x = rng.integers(0, H - 60), rng.integers(0, W - 60)
            h, w = rng.integers(20, 60, 2)
            image[y:y + h, x:x + w] = np.clip(rng.normal(colour, spread, (h, w, 3)), 0, 255)
            truth[y:y + h, x:x + w] = label
    return image.astype(np.uint8), truth


def bench_pixel_rf() -> None:
    from skimage.future import fit_segmenter, predict_segmenter
    from sklearn.ensemble import RandomForestClassifier

    from crossdomain.segmenters.pixel_rf import PixelFeatures, train_pixel_classifier

    classes = ClassMap(("background", "concrete", "vegetation"))
    train_image, train_truth = scene(0)
    test_image, test_truth = scene(1)
    features = PixelFeatures()

    t = time.perf_counter()
    ours = train_pixel_classifier([train_image], [train_truth], class_map=classes, features=features, n_estimators=50, n_jobs=-1)
    ours_fit = time.perf_counter() - t
    t = time.perf_counter()
    ours_labels = ours.segment(test_image).labels
    ours_predict = time.perf_counter() - t

    t = time.perf_counter()
    clf = RandomForestClassifier(n_estimators=50, max_depth=10, random_state=0, n_jobs=-1)
    clf = fit_segmenter(train_truth + 1, features.compute(train_image), clf)   # skimage: 0 = unlabelled
    peer_fit = time.perf_counter() - t
    t = time.perf_counter()
    peer_labels = predict_segmenter(features.compute(test_image), clf) - 1
    peer_predict = time.perf_counter() - t

    n = train_truth.size
    print(f"pixel RF, {train_image.shape[1]}x{train_image.shape[0]} px, {n:,} labelled training pixels")
    print(f"  fit      ours {ours_fit:6.2f} s   skimage {peer_fit:6.2f} s   ratio {peer_fit / ours_fit:5.1f}x")
    print(f"  predict  ours {ours_predict:6.2f} s   skimage {peer_predict:6.2f} s   ratio {peer_predict / ours_predict:5.1f}x")
    print(f"  accuracy ours {(ours_labels == test_truth).mean():.4f}   skimage {(peer_labels == test_truth).mean():.4f}")


def bench_tiling() -> None:
    import torch

    from crossdomain.segmenters.tiling import Tiling
    from crossdomain.segmenters.torchvision_models import TorchvisionSegmenter

    torch.manual_seed(0)
    image = np.random.default_rng(0).integers(0, 256, (1536, 2048, 3)).astype(np.uint8)
    whole = TorchvisionSegmenter("lraspp_mobilenet_v3_large", num_classes=4, tiling=Tiling(max_side_px=4096), return_scores=True)
    tiled = TorchvisionSegmenter("lraspp_mobilenet_v3_large", num_classes=4, tiling=Tiling(), return_scores=True)
    tiled.model.load_state_dict(whole.model.state_dict())
    t = time.perf_counter()
    a = whole.segment(image).scores
    t_whole = time.perf_counter() - t
    t = time.perf_counter()
    b = tiled.segment(image).scores
    t_tiled = time.perf_counter() - t
    print("LR-ASPP inference, 2048x1536 px (untrained weights)")
    print(f"  whole {t_whole:6.2f} s   tiled (512 px, 128 overlap) {t_tiled:6.2f} s   tiled/whole {t_tiled / t_whole:4.2f}")
    print(f"  largest probability difference tiled vs whole: {np.abs(a - b).max():.3f}")


def _hf_folders(root) -> dict:
    """Random-weight transformers models at the sizes users download, saved as hf:/sam: folders."""
    import torch
    from transformers import (Mask2FormerConfig, Mask2FormerForUniversalSegmentation, Mask2FormerImageProcessor,
                              SamConfig, SamImageProcessor, SamModel, SamProcessor, SegformerConfig, SegformerForSemanticSegmentation,
                              SegformerImageProcessor)
    from transformers.utils import logging

    logging.disable_progress_bar()
    torch.manual_seed(0)
    ade = {i: f"ade_{i}" for i in range(150)}
    coco = {i: f"coco_{i}" for i in range(80)}
    made = {
        # nvidia/segformer-b0-finetuned-ade-512-512: MiT-b0 is SegformerConfig's default
        "hf:SegFormer-B0 (ADE20K, 512 px)": (SegformerForSemanticSegmentation(SegformerConfig(id2label=ade, label2id={v: k for k, v in ade.items()})),
                                            SegformerImageProcessor(size={"height": 512, "width": 512})),
        # facebook/mask2former-swin-tiny-coco-instance
        "hf:Mask2Former Swin-T (COCO, 800 px)": (Mask2FormerForUniversalSegmentation(Mask2FormerConfig(
            backbone_config=dict(model_type="swin", embed_dim=96, depths=[2, 2, 6, 2], num_heads=[3, 6, 12, 24], window_size=7,
                                 out_features=["stage1", "stage2", "stage3", "stage4"]),
            num_queries=100, id2label=coco, label2id={v: k for k, v in coco.items()})),
            Mask2FormerImageProcessor(size={"shortest_edge": 800, "longest_edge": 1333}, size_divisor=32)),
        # facebook/sam-vit-base: SamConfig's default
        "sam:SAM ViT-B (1024 px, 4 classes x 8 point prompts)": (SamModel(SamConfig()),
                                                                 SamProcessor(image_processor=SamImageProcessor())),
    }
    folders = {}
    for i, (name, (model, processor)) in enumerate(made.items()):
        folder = root / f"m{i}"
        model.eval().save_pretrained(str(folder))
        processor.save_pretrained(str(folder))
        folders[name] = folder
    return folders


def bench_hf() -> None:
    import tempfile
    from pathlib import Path

    import torch

    from crossdomain.segmenters import get_segmenter
    from crossdomain.segmenters.sam import Prompts

    rng = np.random.default_rng(0)
    photo = rng.integers(0, 256, (1080, 1920, 3)).astype(np.uint8)
    seeds = Prompts(points_px=rng.uniform((0, 0), (1919, 1079), (400, 2)), point_labels=rng.integers(1, 5, 400))
    classes = ClassMap(("background", "abutment", "deck", "railing", "column"))

    def timed(seg, run) -> tuple[float, float, tuple]:
        run(seg, photo[:64, :64].copy())                      # first-call overheads out of the timing
        t, c = time.perf_counter(), time.process_time()
        out = run(seg, photo)
        return time.perf_counter() - t, time.process_time() - c, out.labels.shape

    torch.manual_seed(0)
    plain = lambda seg, im: seg.segment(im)                   # noqa: E731
    base, base_cpu, shape = timed(get_segmenter("torchvision:deeplabv3_resnet50:random"), plain)
    print(f"seconds per 1920x1080 photo, random weights, {torch.get_num_threads()} torch threads "
          "(wall; CPU seconds of all threads, steadier on a shared machine; ratio of CPU seconds)")
    print(f"  {'torchvision DeepLabV3-R50 (21 classes, 512 px tiles)':<56} {base:7.1f} s wall {base_cpu:7.1f} s CPU   1.00x   labels {shape}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, folder in _hf_folders(Path(tmp)).items():
            kind, _, label = name.partition(":")
            if kind == "sam":
                seg = get_segmenter(f"sam:{folder}", class_map=classes)
                secs, cpu, shape = timed(seg, lambda s, im: s.segment(im, Prompts(
                    points_px=seeds.points_px * [im.shape[1] / 1920, im.shape[0] / 1080], point_labels=seeds.point_labels)))
            else:
                secs, cpu, shape = timed(get_segmenter(f"hf:{folder}"), plain)
            print(f"  {label:<56} {secs:7.1f} s wall {cpu:7.1f} s CPU   {cpu / base_cpu:4.2f}x   labels {shape}")


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["hf"]:
        bench_pixel_rf()
        bench_tiling()
    bench_hf()

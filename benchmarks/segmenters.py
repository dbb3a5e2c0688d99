"""Segmenter benchmarks, ours against the nearest peer in the same process.

1. Pixel random forest vs scikit-image's trainable segmentation (``skimage.future.fit_segmenter``
   / ``predict_segmenter``) with the same features and forest: the peer fits on every labelled
   pixel, ours on at most ``max_pixels_per_class`` per class; fit time, predict time, accuracy on
   an unseen image.
2. Tiled vs whole-image inference of LR-ASPP (untrained weights, timing only) on a 1536x2048
   photo: seconds and the ratio, and the largest difference in class probability.

Run: ``python benchmarks/segmenters.py`` (about a minute on 2 cores).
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


if __name__ == "__main__":
    bench_pixel_rf()
    bench_tiling()

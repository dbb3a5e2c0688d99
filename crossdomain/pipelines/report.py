"""Pictures and tables of a run: confusion matrix, labelled-cloud renders, per-stage score table."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.geometry.poses import look_at


def confusion_image(confusion: Any, class_names: Sequence[str], *, cell_px: int = 64) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of a (C, C + 1) confusion matrix (last column: unlabelled).

    Rows are normalised to the true class's count (the colour), cells print the counts.
    """
    import cv2

    cm = np.asarray(confusion, dtype=np.int64)
    c = cm.shape[0]
    cols = [*class_names, "unlabelled"]
    margin_l, margin_t = 120, 90
    h, w = margin_t + c * cell_px + 10, margin_l + (c + 1) * cell_px + 10
    img = np.full((h, w, 3), 255, np.uint8)
    share = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for i in range(c):
        for j in range(c + 1):
            x0, y0 = margin_l + j * cell_px, margin_t + i * cell_px
            v = share[i, j]
            color = (int(255 - 200 * v), int(255 - 120 * v), 255) if i != j else (int(255 - 200 * v), 255, int(255 - 200 * v))
            cv2.rectangle(img, (x0, y0), (x0 + cell_px - 2, y0 + cell_px - 2), color[::-1], -1)
            txt = f"{cm[i, j]:,}" if cm[i, j] < 100000 else f"{cm[i, j] / 1000:.0f}k"
            cv2.putText(img, txt, (x0 + 4, y0 + cell_px // 2 + 4), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, str(class_names[i])[:14], (4, margin_t + i * cell_px + cell_px // 2 + 4), font, 0.42,
                    (0, 0, 0), 1, cv2.LINE_AA)
    for j, name in enumerate(cols):
        x = margin_l + j * cell_px + 4
        cv2.putText(img, str(name)[:10], (x, margin_t - 10 - (j % 2) * 16), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "true (rows) vs predicted (columns)", (4, 18), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def overview_cameras(points_in_world: np.ndarray, *, width: int = 640, height: int = 480,
                     focal_px: float = 520.0) -> list[tuple[str, PinholeCamera, Any]]:
    """Two viewpoints that show a whole cloud: an aerial oblique one and a low one from the side.

    Returns ``[(name, camera, cam_from_world), ...]``.
    """
    lo, hi = points_in_world.min(axis=0), points_in_world.max(axis=0)
    centre = (lo + hi) / 2
    extent = float(np.linalg.norm(hi - lo))
    cam = PinholeCamera(width=width, height=height, fx=focal_px, fy=focal_px, cx=(width - 1) / 2, cy=(height - 1) / 2)
    dist = extent * 0.9
    aerial = look_at(centre + np.array([-0.35, 0.75, 0.6]) / np.linalg.norm([-0.35, 0.75, 0.6]) * dist, centre)
    side = look_at(centre + np.array([0.45, -0.85, 0.25]) / np.linalg.norm([0.45, -0.85, 0.25]) * dist, centre)
    return [("aerial", cam, aerial), ("side", cam, side)]


def render_labelled(points_in_world: np.ndarray, labels: np.ndarray, class_map: ClassMap, camera: PinholeCamera,
                    cam_from_world: Any, *, colors: np.ndarray | None = None, radius_px: int = 1) -> np.ndarray:
    """(H, W, 3) uint8 render of a labelled cloud in its class colours on a white sky.

    Unlabelled points are drawn in their own ``colors`` turned to pale grey (black without them),
    so the scene stays readable where no label reached.
    """
    from crossdomain.geometry import render_colors

    rgb = class_map.colorize(labels)
    if colors is not None:
        grey = np.asarray(colors, dtype=np.float32).mean(axis=1, keepdims=True)
        pale = (150 + 0.4 * grey).astype(np.uint8).repeat(3, axis=1)
        rgb = np.where((np.asarray(labels) < 0)[:, None], pale, rgb)
    return render_colors(camera, cam_from_world, points_in_world, rgb, radius_px=radius_px, background=(255, 255, 255))


def stage_table(metrics: Mapping[str, Mapping], class_names: Sequence[str], *, classes: Sequence[int]) -> str:
    """Text table: one row per stage, per-class IoU and the mean precision / recall / accuracy / IoU."""
    names = [class_names[c] for c in classes]
    head = f"{'stage':<22}" + "".join(f"{n[:9]:>10}" for n in names) + f"{'prec':>8}{'recall':>8}{'acc':>8}{'mIoU':>8}{'cover':>8}"
    lines = [head, "-" * len(head)]
    def num(v) -> float:  # undefined scores are None in a metrics document
        return float("nan") if v is None else v

    for stage, m in metrics.items():
        row = f"{stage:<22}" + "".join(f"{num(m['per_class'][n]['iou']):>10.3f}" for n in names)
        row += (f"{num(m['mean']['precision']):>8.3f}{num(m['mean']['recall']):>8.3f}{num(m['mean']['accuracy']):>8.3f}"
                f"{num(m['miou']):>8.3f}{num(m.get('coverage')):>8.3f}")
        lines.append(row)
    return "\n".join(lines) + "\n(per-class columns: IoU; means over the listed classes)"

"""The toolkit's pictures, in one place: captions drawn with OpenCV (title bands, colour legends,
cropping) and the figures built from them (labelled-cloud renders, photo strips, confusion
matrices, per-stage score tables, orbit views of RGB-D frames, top views of instance maps).

matplotlib is not a dependency; a figure here is an RGB uint8 array with its explanation drawn
into it (what it shows, the colour key, the units), so a picture read on its own says what it is.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.poses import look_at

FONT_SCALE = 0.45
_WHITE = (255, 255, 255)


def text_width(text: str, scale: float = FONT_SCALE) -> int:
    """Width in pixels of ``text`` in the figures' font.

    Examples
    --------
    >>> text_width("abc") > 0
    True
    """
    import cv2

    return int(cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0])


def put_text(image: np.ndarray, text: str, x: int, y: int, *, scale: float = FONT_SCALE,
             color: Sequence[int] = (0, 0, 0)) -> None:
    """Draw ``text`` with its baseline at pixel row ``y`` starting at column ``x`` (in place).

    Examples
    --------
    >>> band = np.zeros((20, 60, 3), np.uint8)
    >>> put_text(band, "deck", 2, 15, color=(255, 255, 255))
    >>> bool(band[:16].any()), bool(band[17:].any())
    (True, False)
    """
    import cv2

    cv2.putText(image, text, (int(x), int(y)), cv2.FONT_HERSHEY_SIMPLEX, scale, tuple(int(c) for c in color), 1,
                cv2.LINE_AA)


def _wrap(text: str, width_px: int, scale: float) -> list[str]:
    lines: list[str] = []
    for paragraph in text.split("\n"):
        line = ""
        for word in paragraph.split(" "):
            trial = f"{line} {word}".strip()
            if line and text_width(trial, scale) > width_px:
                lines.append(line)
                line = word
            else:
                line = trial
        lines.append(line)
    return lines


def text_band(text: str, width: int, *, scale: float = FONT_SCALE, pad: int = 6) -> np.ndarray:
    """(H, width, 3) white band with ``text`` wrapped to the width (``\\n`` starts a line).

    Examples
    --------
    >>> text_band("one\\ntwo", 200).shape
    (42, 200, 3)
    """
    lines = _wrap(text, width - 2 * pad, scale)
    line_h = int(round(34 * scale))
    band = np.full((pad * 2 + line_h * len(lines), width, 3), 255, np.uint8)
    for i, line in enumerate(lines):
        put_text(band, line, pad, pad + line_h * (i + 1) - int(round(8 * scale)), scale=scale)
    return band


def legend_band(entries: Sequence[tuple[str, Sequence[int]]], width: int, *, scale: float = FONT_SCALE,
                pad: int = 6) -> np.ndarray:
    """(H, width, 3) white band of colour swatches with their names, wrapped onto rows.

    Examples
    --------
    >>> legend_band([("deck", (31, 119, 180)), ("railing", (255, 127, 14))], 300).shape
    (30, 300, 3)
    """
    import cv2

    sw, gap, row_h = 14, 14, 18
    rows: list[list[tuple[int, str, Sequence[int]]]] = [[]]
    x = pad
    for name, color in entries:
        w = sw + 4 + text_width(name, scale)
        if rows[-1] and x + w > width - pad:
            rows.append([])
            x = pad
        rows[-1].append((x, name, color))
        x += w + gap
    band = np.full((pad * 2 + row_h * len(rows), width, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        y = pad + r * row_h
        for x, name, color in row:
            cv2.rectangle(band, (x, y + 2), (x + sw, y + 2 + sw), tuple(int(c) for c in color), -1)
            cv2.rectangle(band, (x, y + 2), (x + sw, y + 2 + sw), (90, 90, 90), 1)
            put_text(band, name, x + sw + 4, y + sw, scale=scale)
    return band


def stack(parts: Sequence[np.ndarray], *, fill: Sequence[int] = _WHITE) -> np.ndarray:
    """Stack images top to bottom, padding narrower ones on the right with ``fill``.

    Examples
    --------
    >>> stack([np.zeros((2, 3, 3), np.uint8), np.zeros((1, 5, 3), np.uint8)]).shape
    (3, 5, 3)
    """
    width = max(p.shape[1] for p in parts)
    out = []
    for p in parts:
        if p.shape[1] < width:
            pad = np.empty((p.shape[0], width - p.shape[1], 3), np.uint8)
            pad[:] = fill
            p = np.concatenate([p, pad], axis=1)
        out.append(p)
    return np.concatenate(out, axis=0)


def crop_to_content(image: np.ndarray, background: Sequence[int], *, margin_px: int = 10) -> np.ndarray:
    """``image`` cut to the box of the pixels that differ from ``background``, plus a margin.

    Examples
    --------
    >>> im = np.full((50, 60, 3), 255, np.uint8)
    >>> im[20:25, 30:40] = 0
    >>> crop_to_content(im, (255, 255, 255), margin_px=2).shape
    (9, 14, 3)
    """
    content = np.any(image != np.asarray(background, np.uint8), axis=2)
    if not content.any():
        return image
    rows, cols = np.flatnonzero(content.any(axis=1)), np.flatnonzero(content.any(axis=0))
    r0, r1 = max(rows[0] - margin_px, 0), min(rows[-1] + 1 + margin_px, image.shape[0])
    c0, c1 = max(cols[0] - margin_px, 0), min(cols[-1] + 1 + margin_px, image.shape[1])
    return image[r0:r1, c0:c1]


def _share_color(share: float, correct: bool) -> tuple[int, int, int]:
    """RGB of a confusion cell: white at 0 % of the true class, full green (correct) or red at 100 %."""
    full = (44, 160, 44) if correct else (214, 39, 40)
    return tuple(int(round(255 + (f - 255) * share)) for f in full)  # type: ignore[return-value]


def confusion_image(confusion: Any, class_names: Sequence[str], *, stage: str, cell_px: int = 84) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of a (C, C + 1) confusion matrix (last column: unlabelled).

    Titled with ``stage``; each cell prints its point count and its share of the true class
    (the row), and is coloured by that share: green on the diagonal (correct), red off it, with
    a colour key under the matrix.

    Examples
    --------
    >>> img = confusion_image([[5, 1, 0], [2, 8, 4]], ["background", "deck"], stage="filtered")
    >>> img.dtype, img.shape[2]
    (dtype('uint8'), 3)
    """
    import cv2


    cm = np.asarray(confusion, dtype=np.int64)
    c = cm.shape[0]
    cols = [*class_names, "unlabelled"]
    cell_h = 44
    margin_l = max(text_width(str(n)) for n in class_names) + 16
    margin_t = 24
    share = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    grid = np.full((margin_t + c * cell_h + 4, margin_l + (c + 1) * cell_px + 4, 3), 255, np.uint8)
    for j, name in enumerate(cols):
        label = str(name)
        while text_width(label, 0.4) > cell_px - 6 and len(label) > 3:
            label = label[:-1]
        put_text(grid, label, margin_l + j * cell_px + (cell_px - text_width(label, 0.4)) // 2, margin_t - 8, scale=0.4)
    for i in range(c):
        put_text(grid, str(class_names[i]), 6, margin_t + i * cell_h + cell_h // 2 + 5)
        for j in range(c + 1):
            x0, y0 = margin_l + j * cell_px, margin_t + i * cell_h
            cv2.rectangle(grid, (x0, y0), (x0 + cell_px - 2, y0 + cell_h - 2), _share_color(share[i, j], i == j), -1)
            for k, txt in enumerate((f"{cm[i, j]:,}", f"{100 * share[i, j]:.1f} %")):
                put_text(grid, txt, x0 + (cell_px - 2 - text_width(txt, 0.4)) // 2, y0 + 18 + 17 * k, scale=0.4)
    width = grid.shape[1]
    key = np.full((40, width, 3), 255, np.uint8)
    bar_w = max((width - margin_l - 40) // 2, 60)
    for b, (correct, what) in enumerate(((True, "correct (diagonal)"), (False, "confused or unlabelled"))):
        x0 = margin_l + b * (bar_w + 30)
        for x in range(bar_w):
            cv2.line(key, (x0 + x, 4), (x0 + x, 16), _share_color(x / (bar_w - 1), correct), 1)
        cv2.rectangle(key, (x0 - 1, 3), (x0 + bar_w, 17), (90, 90, 90), 1)  # a frame around the ramp
        put_text(key, "0 %", x0, 30, scale=0.38)
        put_text(key, "100 %", x0 + bar_w - text_width("100 %", 0.38), 30, scale=0.38)
        put_text(key, what, x0 + (bar_w - text_width(what, 0.38)) // 2, 30, scale=0.38)
    put_text(key, "row share", 6, 14, scale=0.38)
    title = text_band(f"Confusion matrix, stage '{stage}' ({int(cm.sum()):,} points with ground truth)\n"
                      "rows: true class; columns: predicted class; cells: points and share of the true class", width)
    return stack([title, grid, key])


def overview_cameras(points_in_world: np.ndarray, *, width: int = 640, height: int = 480,
                     focal_px: float = 520.0) -> list[tuple[str, PinholeCamera, Any]]:
    """Two viewpoints that show a whole cloud: an aerial oblique one and a low one from the side.

    Returns ``[(name, camera, cam_from_world), ...]``.

    Examples
    --------
    Both cameras look at the centre of the cloud's box (it lands on their optical axis):

    >>> box = np.array([[0.0, 0.0, 0.0], [4.0, 3.0, 1.0]])
    >>> [(name, cam.width, pose.apply([[2.0, 1.5, 0.5]]).round(3).tolist()) for name, cam, pose in overview_cameras(box)]
    [('aerial', 640, [[0.0, -0.0, 4.589]]), ('side', 640, [[0.0, -0.0, 4.589]])]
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

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> pts, labels = np.array([[-1.0, 0.0, 2.0], [1.0, 0.0, 2.0]]), np.array([1, -1])
    >>> classes = ClassMap(("ground", "pole"))
    >>> render_labelled(pts, labels, classes, cam, Rigid3.identity(), radius_px=0)[1].tolist()
    [[255, 255, 255], [31, 119, 180], [255, 255, 255], [0, 0, 0]]
    >>> grey = np.full((2, 3), 100, np.uint8)
    >>> render_labelled(pts, labels, classes, cam, Rigid3.identity(), colors=grey, radius_px=0)[1, 3].tolist()
    [190, 190, 190]
    """
    from crossdomain.geometry import render_colors

    rgb = class_map.colorize(labels)
    if colors is not None:
        grey = np.asarray(colors, dtype=np.float32).mean(axis=1, keepdims=True)
        pale = (150 + 0.4 * grey).astype(np.uint8).repeat(3, axis=1)
        rgb = np.where((np.asarray(labels) < 0)[:, None], pale, rgb)
    return render_colors(camera, cam_from_world, points_in_world, rgb, radius_px=radius_px, background=(255, 255, 255))


def labelled_figure(points_in_world: np.ndarray, labels: np.ndarray, class_map: ClassMap, camera: PinholeCamera,
                    cam_from_world: Any, *, title: str, colors: np.ndarray | None = None) -> np.ndarray:
    """:func:`render_labelled` cut to the cloud, with a title band and a legend of the classes
    (and of the unlabelled points, drawn pale grey or, without ``colors``, black).

    Examples
    --------
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> figure = labelled_figure(np.array([[-1.0, 0.0, 2.0], [1.0, 0.0, 2.0]]), np.array([1, -1]),
    ...                          ClassMap(("ground", "pole")), cam, Rigid3.identity(), title="transfer")
    >>> figure.shape, figure.dtype
    ((60, 420, 3), dtype('uint8'))
    """
    from crossdomain.core.classmap import UNLABELLED_COLOR

    image = crop_to_content(render_labelled(points_in_world, labels, class_map, camera, cam_from_world, colors=colors),
                            (255, 255, 255))
    width = max(image.shape[1], 420)
    unlabelled = (205, 205, 205) if colors is not None else tuple(int(v) for v in UNLABELLED_COLOR)
    entries = [(name, tuple(int(v) for v in class_map.colors[k])) for k, name in enumerate(class_map.names)]
    if (np.asarray(labels) < 0).any():
        entries.append(("unlabelled (no label reached it)", unlabelled))
    return stack([text_band(title, width), image, legend_band(entries, width)])


def photos_figure(images: Sequence[np.ndarray], masks: Sequence[np.ndarray], names: Sequence[str],
                  class_map: ClassMap, *, title: str, columns: int = 4, tile_width: int = 240) -> np.ndarray:
    """Every photo above its mask (class colours), named, in a grid of ``columns``, titled,
    with the colour key of the classes.

    Examples
    --------
    >>> photo = np.zeros((3, 4, 3), np.uint8)
    >>> mask = np.array([[0, 1, 1, -1]] * 3)
    >>> sheet = photos_figure([photo], [mask], ["a.png"], ClassMap(("ground", "pole")), title="masks",
    ...                       columns=2, tile_width=40)
    >>> sheet.shape
    (179, 92, 3)
    """
    import cv2


    tiles = []
    for image, mask, name in zip(images, masks, names):
        h, w = image.shape[:2]
        size = (tile_width, max(int(round(h * tile_width / w)), 1))
        pair = np.concatenate([cv2.resize(image, size, interpolation=cv2.INTER_AREA),
                               cv2.resize(class_map.colorize(mask), size, interpolation=cv2.INTER_NEAREST)], axis=0)
        label = np.full((20, tile_width, 3), 255, np.uint8)
        put_text(label, name if text_width(name) <= tile_width - 4 else name[:24], 2, 15)
        tiles.append(np.pad(stack([label, pair]), ((0, 6), (0, 6), (0, 0)), constant_values=255))
    th, tw = tiles[0].shape[:2]
    rows = []
    for r in range(0, len(tiles), columns):
        row = tiles[r:r + columns]
        row += [np.full((th, tw, 3), 255, np.uint8)] * (columns - len(row))
        rows.append(np.concatenate(row, axis=1))
    grid = np.concatenate(rows, axis=0)
    entries = [(n, tuple(int(v) for v in class_map.colors[k])) for k, n in enumerate(class_map.names)]
    if any((np.asarray(m) < 0).any() for m in masks):
        entries.append(("unlabelled", (0, 0, 0)))
    legend = legend_band(entries, grid.shape[1])
    return stack([text_band(title, grid.shape[1]), grid, legend])


def stage_table(metrics: Mapping[str, Mapping], class_names: Sequence[str], *, classes: Sequence[int]) -> str:
    """Text table: one row per stage, per-class IoU and the mean precision / recall / accuracy / IoU.

    Examples
    --------
    >>> scores = {"raw": {"per_class": {"ground": {"iou": 0.5}, "pole": {"iou": None}}, "miou": 0.5,
    ...                   "mean": {"precision": 0.9, "recall": 0.8, "accuracy": 0.7}, "coverage": 1.0}}
    >>> print(stage_table(scores, ["ground", "pole"], classes=[0, 1]).splitlines()[2])
    raw                        0.500       nan   0.900   0.800   0.700   0.500   1.000
    """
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


def orbit_view(points: np.ndarray, *, yaw_deg: float = 30.0, pitch_deg: float = 20.0) -> Rigid3:
    """``view_from_cam``: a viewpoint that circles the cloud's median point, for a 3D-looking render.

    The sensor at the origin is rotated about the median point by ``yaw_deg`` about the
    camera's vertical (y) axis and ``pitch_deg`` about its horizontal (x) axis, and looks at
    the median point with the image's up kept up.

    Examples
    --------
    >>> pts = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 2.0]])
    >>> orbit_view(pts, yaw_deg=0.0, pitch_deg=0.0).allclose(Rigid3.identity())
    True
    """

    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValidationError(f"points: expected a non-empty (N, 3) array, got shape {p.shape}")
    target = np.median(p, axis=0)
    turn = Rigid3.from_euler_zyx(0.0, np.deg2rad(yaw_deg), np.deg2rad(-pitch_deg)).rotation
    eye = target + turn @ (-target)
    return look_at(eye, target, up=turn @ np.array([0.0, -1.0, 0.0]))


def render_labels_png(path: str | os.PathLike, cloud: PointCloud, labels: np.ndarray, class_map: ClassMap,
                      camera: PinholeCamera, *, view_from_cam: Rigid3 | None = None, radius_px: int = 1) -> Path:
    """Write a PNG of the cloud coloured by class (``class_map.colorize``; unlabelled black).

    Parameters
    ----------
    path : ``.png`` file to write (atomically).
    cloud : points in the camera frame.
    labels : (N,) int labels, -1 unlabelled.
    class_map : palette of the classes.
    camera : intrinsics of the render.
    view_from_cam : viewpoint (identity: the sensor's own; :func:`orbit_view` for a 3D look).
    radius_px : splat half-width of the points.

    Returns
    -------
    The path written.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.io.images import read_image
    >>> cam = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
    >>> png = render_labels_png(Path(tempfile.mkdtemp()) / "labels.png", PointCloud([[-1.0, 0.0, 2.0]]), [0],
    ...                         ClassMap(("ground", "pole")), cam, radius_px=0)
    >>> read_image(png)[1, :2].tolist()
    [[255, 255, 255], [80, 80, 80]]
    """
    from crossdomain.geometry.render import render_colors
    from crossdomain.io.images import write_image

    labels = np.asarray(labels)
    if labels.shape != (len(cloud),):
        raise ValidationError(f"labels: expected shape ({len(cloud)},), got {labels.shape}")
    pose = Rigid3.identity() if view_from_cam is None else view_from_cam
    image = render_colors(camera, pose, cloud.xyz, class_map.colorize(labels), radius_px=radius_px,
                          background=(255, 255, 255))
    return write_image(path, image)


# instance maps -----------------------------------------------------------------------------------
#: 20 distinct colours (matplotlib's tab20), instance id modulo 20.
INSTANCE_PALETTE = np.array([[31, 119, 180], [174, 199, 232], [255, 127, 14], [255, 187, 120], [44, 160, 44],
                    [152, 223, 138], [214, 39, 40], [255, 152, 150], [148, 103, 189], [197, 176, 213],
                    [140, 86, 75], [196, 156, 148], [227, 119, 194], [247, 182, 210], [127, 127, 127],
                    [199, 199, 199], [188, 189, 34], [219, 219, 141], [23, 190, 207], [158, 218, 229]], np.uint8)
NO_INSTANCE_COLOR = np.array([70, 70, 70], np.uint8)


def render_instances_top(points_in_world: np.ndarray, instance_ids: np.ndarray, *, max_side_px: int = 1600,
                         min_m_per_px: float = 0.1) -> np.ndarray:
    """(H, W, 3) uint8 top view (x right, y up): per pixel the highest point's instance colour.

    Parameters
    ----------
    points_in_world : (N, 3) float64 map points, metres.
    instance_ids : (N,) int, -1 for none (grey).
    max_side_px : the longer side of the image at most; min_m_per_px : the finest scale.

    Examples
    --------
    >>> img = render_instances_top(np.array([[0.0, 0, 0], [1, 1, 0]]), np.array([3, -1]))
    >>> img.shape, img[-1, 0].tolist(), img[0, -1].tolist()
    ((11, 11, 3), [255, 187, 120], [70, 70, 70])
    """
    xyz = np.asarray(points_in_world, np.float64)
    if not len(xyz):
        return np.zeros((1, 1, 3), np.uint8)
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    scale = max(min_m_per_px, float((hi - lo).max()) / (max_side_px - 1))
    w, h = (np.floor((hi - lo) / scale).astype(int) + 1).tolist()
    col = np.floor((xyz[:, 0] - lo[0]) / scale).astype(np.int64)
    row = h - 1 - np.floor((xyz[:, 1] - lo[1]) / scale).astype(np.int64)
    pix = row * w + col
    order = np.argsort(-xyz[:, 2], kind="stable")  # highest first: its pixel keeps it
    _, first = np.unique(pix[order], return_index=True)
    top = order[first]
    ids = np.asarray(instance_ids)[top]
    colours = np.where((ids >= 0)[:, None], INSTANCE_PALETTE[np.maximum(ids, 0) % len(INSTANCE_PALETTE)], NO_INSTANCE_COLOR)
    img = np.zeros((h * w, 3), np.uint8)
    img[pix[top]] = colours
    return img.reshape(h, w, 3)

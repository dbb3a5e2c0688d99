"""The run's pictures say what they show: titles, colour keys, every photo, no wide margins."""

import numpy as np

from crossdomain.core import ClassMap, PinholeCamera
from crossdomain.geometry.poses import look_at
from crossdomain.io.figures import confusion_image, labelled_figure, photos_figure

CM = ClassMap(("background", "deck", "railing"), colors=[[110, 110, 110], [31, 119, 180], [255, 127, 14]])


def _has_color(image, rgb) -> bool:
    return bool(np.all(image == np.asarray(rgb, np.uint8), axis=2).any())


def _white_rows_at_top(image) -> int:
    rows = np.all(image == 255, axis=(1, 2))
    return int(np.argmin(rows)) if not rows.all() else len(rows)


def test_confusion_image_has_title_and_colour_key():
    img = confusion_image([[50, 0, 0, 50], [0, 100, 0, 0], [10, 0, 90, 0]], CM.names, stage="filtered")
    assert _white_rows_at_top(img) < 12  # the title starts at the top
    # the key ramps reach the full colours of correct (green) and confused (red) cells
    assert _has_color(img, (44, 160, 44)) and _has_color(img, (214, 39, 40))
    # a 50 % cell of each kind: half-way colours
    assert _has_color(img, (150, 208, 150)) and _has_color(img, (234, 147, 148))


def test_labelled_figure_is_cropped_titled_and_has_a_legend():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (3000, 3)) * [1.0, 1.0, 0.05]
    labels = np.where(pts[:, 0] > 0, 1, 2).astype(np.int32)
    labels[:300] = -1
    cam = PinholeCamera(width=400, height=300, fx=300.0, fy=300.0, cx=199.5, cy=149.5)
    img = labelled_figure(pts, labels, CM, cam, look_at(np.array([0.0, -0.1, 8.0]), np.zeros(3)),
                          colors=np.full((3000, 3), 200, np.uint8), title="Final labels, top view")
    for rgb in CM.colors:  # a swatch per class, background included
        assert _has_color(img, rgb)
    assert _has_color(img, (205, 205, 205))  # the unlabelled swatch
    assert img.shape[1] == 420 and img.shape[0] < 220  # cut to the cloud (~75 x 75 px): no 400 x 300 frame


def test_photos_figure_shows_every_photo():
    images = [np.full((30, 40, 3), 10 * k, np.uint8) for k in range(7)]
    masks = [np.full((30, 40), k % 3, np.int32) for k in range(7)]
    img = photos_figure(images, masks, [f"p{k}" for k in range(7)], CM, title="All 7 photos", columns=4, tile_width=80)
    assert img.shape[1] == 4 * (80 + 6)
    for k in range(7):  # every photo's flat colour is in the grid
        assert _has_color(img, (10 * k,) * 3)

"""Captions for the toolkit's PNGs, drawn with OpenCV: title bands, colour legends, cropping.

matplotlib is not a dependency; a figure here is an RGB uint8 array with its explanation drawn
into it (what it shows, the colour key, the units), so a picture read on its own says what it is.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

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
    """Draw ``text`` with its baseline at pixel row ``y`` starting at column ``x`` (in place)."""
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

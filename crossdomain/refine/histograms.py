"""Feature histograms as a PNG (the bridge paper's Fig. 8), drawn with OpenCV.

matplotlib is not a dependency of the toolkit; a histogram is a handful of rectangles and
labels, which ``cv2.rectangle`` / ``cv2.putText`` draw.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import positive_int
from crossdomain.io.atomic import write_atomic

#: Value ranges of the panels, where the feature has a natural one.
_RANGES = {"verticality": (0.0, 90.0), "planarity": (0.0, 1.0), "linearity": (0.0, 1.0), "sphericity": (0.0, 1.0),
           "anisotropy": (0.0, 1.0), "curvature": (0.0, 1.0), "surface_variation": (0.0, 1.0 / 3.0)}


#: x-axis label (with units) of the panels.
AXIS_LABELS = {"verticality": "degrees (0 horizontal, 90 vertical)", "planarity": "(l2 - l3) / l1, no unit",
               "linearity": "(l1 - l2) / l1, no unit", "sphericity": "l3 / l1, no unit",
               "anisotropy": "(l1 - l3) / l1, no unit", "curvature": "l1 / (l1 + l2 + l3), no unit",
               "surface_variation": "l3 / (l1 + l2 + l3), no unit"}
_BAR = (31, 119, 180)
_LINE = (214, 39, 40)


def histogram_image(features: Mapping[str, np.ndarray], *,
                    names: Sequence[str] = ("verticality", "planarity", "surface_variation"), bins: int = 64,
                    panel_width: int = 360, panel_height: int = 240,
                    quantiles: Sequence[float] = (0.75,)) -> np.ndarray:
    """(H, W, 3) uint8 RGB image: a title band over one histogram panel per feature, side by side.

    Each panel (``panel_width`` x ``panel_height``) shows the counts of the finite values in
    ``bins`` bins over the feature's natural range (data range otherwise), with the y axis in
    points per bin (0 and the peak marked), the x axis's range and unit, and a red line at each
    quantile in ``quantiles`` over the whole cloud (the filter rules' thresholds) with its value.

    Examples
    --------
    >>> img = histogram_image({"planarity": np.linspace(0, 1, 50)}, names=("planarity",))
    >>> img.shape[1:], img.dtype
    ((360, 3), dtype('uint8'))
    """
    import cv2

    from crossdomain.io.figures import put_text, stack, text_band, text_width

    bins = positive_int(bins, name="bins")
    if not names:
        raise ValidationError("names: expected at least one feature name")
    pw, ph = positive_int(panel_width, name="panel_width"), positive_int(panel_height, name="panel_height")
    panels = []
    counted = 0
    for name in names:
        if name not in features:
            raise ValidationError(f"names: feature {name!r} not in the features (have {sorted(features)})")
        v = np.asarray(features[name], dtype=np.float64)
        if v.ndim != 1:
            raise ValidationError(f"features[{name!r}]: expected an (N,) array, got shape {v.shape}")
        counted = max(counted, v.size)
        v = v[np.isfinite(v)]
        lo, hi = _RANGES.get(name, (float(v.min()), float(v.max())) if v.size else (0.0, 1.0))
        if hi <= lo:
            hi = lo + 1.0
        counts, _ = np.histogram(np.clip(v, lo, hi), bins=bins, range=(lo, hi))
        panel = np.full((ph, pw, 3), 255, np.uint8)
        peak = max(int(counts.max()), 1)
        peak_label = f"{peak:,}"
        left, right, top, bottom = text_width(peak_label, 0.38) + 10, pw - 8, 40, ph - 34
        cv2.rectangle(panel, (left, top), (right, bottom), (200, 200, 200), 1)
        width = (right - left) / bins
        for b, cnt in enumerate(counts):
            if cnt:
                x0 = int(round(left + b * width))
                x1 = max(int(round(left + (b + 1) * width)) - 1, x0)
                y0 = int(round(bottom - (bottom - top) * cnt / peak))
                cv2.rectangle(panel, (x0, y0), (x1, bottom), _BAR, -1)
        put_text(panel, peak_label, 4, top + 8, scale=0.38)
        put_text(panel, "0", left - 12, bottom, scale=0.38)
        for q in quantiles:
            if v.size:
                t = float(np.quantile(v, q))
                xq = int(round(left + (t - lo) / (hi - lo) * (right - left)))
                cv2.line(panel, (xq, top), (xq, bottom), _LINE, 1)
                label = f"q{q:g} = {t:.3g}"
                xl = xq + 3 if xq + 3 + text_width(label, 0.38) <= right else xq - 3 - text_width(label, 0.38)
                put_text(panel, label, xl, top + 12, scale=0.38, color=_LINE)
        put_text(panel, f"{name} ({v.size:,} points)", left, 18)
        put_text(panel, f"{lo:g}", left, bottom + 14, scale=0.38)
        hi_label = f"{hi:.3g}"
        put_text(panel, hi_label, right - text_width(hi_label, 0.38), bottom + 14, scale=0.38)
        unit = AXIS_LABELS.get(name, "no unit")
        put_text(panel, unit, left + (right - left - text_width(unit, 0.38)) // 2, ph - 6, scale=0.38)
        panels.append(panel)
    row = np.concatenate(panels, axis=1)
    qs = ", ".join(f"{q:g}" for q in quantiles)
    title = (f"Feature histograms of {counted:,} points (PCA of each point's k nearest neighbours). "
             f"Bars: points per bin ({bins} bins; y axis 0 to the peak count). "
             f"Red line: the {qs} quantile of the feature over the whole cloud, the threshold of the quantile "
             "filter rules (a rule keeps its classes' labels above or below it).")
    return stack([text_band(title, row.shape[1]), row])


def write_feature_histograms(features: Mapping[str, np.ndarray], path: str | os.PathLike, *,
                             names: Sequence[str] = ("verticality", "planarity", "surface_variation"),
                             bins: int = 64) -> Path:
    """Write :func:`histogram_image` to a PNG file, atomically.

    Examples
    --------
    >>> import tempfile
    >>> p = write_feature_histograms({"planarity": np.random.default_rng(0).random(100)},
    ...                              Path(tempfile.mkdtemp()) / "hist.png", names=("planarity",))
    >>> p.suffix, p.stat().st_size > 0
    ('.png', True)
    """
    import cv2
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValidationError(f"path: expected a .png file, got {path.name!r}")
    image = histogram_image(features, names=names, bins=bins)

    def write(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{path}: OpenCV could not write the PNG")

    return write_atomic(path, write)

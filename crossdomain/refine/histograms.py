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


def histogram_image(features: Mapping[str, np.ndarray], *,
                    names: Sequence[str] = ("verticality", "planarity", "surface_variation"), bins: int = 64,
                    panel_width: int = 360, panel_height: int = 240,
                    quantiles: Sequence[float] = (0.75,)) -> np.ndarray:
    """(H, W, 3) uint8 RGB image: one histogram panel per feature, side by side.

    Each panel shows the counts of the finite values in ``bins`` bins over the feature's
    natural range (data range otherwise), a red line at each global quantile in
    ``quantiles`` (the filter thresholds), the name, the range and the number of points.

    Examples
    --------
    >>> img = histogram_image({"planarity": np.linspace(0, 1, 50)}, names=("planarity",))
    >>> img.shape, img.dtype
    ((240, 360, 3), dtype('uint8'))
    """
    import cv2
    bins = positive_int(bins, name="bins")
    if not names:
        raise ValidationError("names: expected at least one feature name")
    pw, ph = positive_int(panel_width, name="panel_width"), positive_int(panel_height, name="panel_height")
    panels = []
    for name in names:
        if name not in features:
            raise ValidationError(f"names: feature {name!r} not in the features (have {sorted(features)})")
        v = np.asarray(features[name], dtype=np.float64)
        if v.ndim != 1:
            raise ValidationError(f"features[{name!r}]: expected an (N,) array, got shape {v.shape}")
        v = v[np.isfinite(v)]
        lo, hi = _RANGES.get(name, (float(v.min()), float(v.max())) if v.size else (0.0, 1.0))
        if hi <= lo:
            hi = lo + 1.0
        counts, _ = np.histogram(np.clip(v, lo, hi), bins=bins, range=(lo, hi))
        panel = np.full((ph, pw, 3), 255, np.uint8)
        left, right, top, bottom = 8, pw - 8, 28, ph - 22
        cv2.rectangle(panel, (left, top), (right, bottom), (200, 200, 200), 1)
        peak = max(int(counts.max()), 1)
        width = (right - left) / bins
        for b, cnt in enumerate(counts):
            if cnt:
                x0 = int(round(left + b * width))
                x1 = max(int(round(left + (b + 1) * width)) - 1, x0)
                y0 = int(round(bottom - (bottom - top) * cnt / peak))
                cv2.rectangle(panel, (x0, y0), (x1, bottom), (31, 119, 180), -1)
        for q in quantiles:
            if v.size:
                xq = int(round(left + (np.quantile(v, q) - lo) / (hi - lo) * (right - left)))
                cv2.line(panel, (xq, top), (xq, bottom), (214, 39, 40), 1)
        cv2.putText(panel, f"{name}  n={v.size:,}", (left, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                    cv2.LINE_AA)
        cv2.putText(panel, f"{lo:g}", (left, ph - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        label = f"{hi:.3g}"
        (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        cv2.putText(panel, label, (right - tw, ph - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(panel)
    return np.concatenate(panels, axis=1)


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

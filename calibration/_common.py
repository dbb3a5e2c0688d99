"""Pieces the calibration modules share: the warning category, quiet image reading, listings."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

#: How many names an error message or warning lists before it says "and N more".
MAX_LISTED = 5


class CalibrationWarning(UserWarning):
    """Input the calibration skipped (an unreadable image, a pattern not found, a view without a pose)."""


def listing(names: Sequence[str]) -> str:
    """``'a.png', 'b.png' and 3 more``."""
    shown = ", ".join(repr(str(n)) for n in names[:MAX_LISTED])
    return shown + (f" and {len(names) - MAX_LISTED} more" if len(names) > MAX_LISTED else "")


@contextlib.contextmanager
def quiet_opencv() -> Iterator[None]:
    """Silence OpenCV's own log lines (decoder complaints) while reading user files."""
    import cv2
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


def read_gray(path: str | os.PathLike) -> np.ndarray | None:
    """(H, W) uint8 grey image, or None when the file is not a readable image."""
    import cv2

    from crossdomain.core.errors import FileFormatError
    from crossdomain.io.images import read_image

    with quiet_opencv():
        try:
            rgb = read_image(Path(path))
        except (FileFormatError, FileNotFoundError, IsADirectoryError, PermissionError):
            return None
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)

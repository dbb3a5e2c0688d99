"""Atomic file writes: a crash leaves the old file or no file, never half of one."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable


def write_atomic(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it over ``path``.

    The temporary name keeps the real suffix (``.name.partial.las``) so that libraries which pick
    a format from the extension still see it.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = write_atomic(d / "a.txt", lambda p: p.write_text("hello"))
    >>> (d / "a.txt").read_text(), sorted(x.name for x in d.iterdir())
    ('hello', ['a.txt'])
    """
    path = Path(path)
    if not path.parent.exists():
        from crossdomain.core.errors import ValidationError
        raise ValidationError(f"{path}: folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path

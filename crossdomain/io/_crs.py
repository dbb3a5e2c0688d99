"""Coordinate reference systems as the files carry them (pyproj imported only when one is present)."""

from __future__ import annotations

import warnings
from typing import Any

from crossdomain.core.errors import ValidationError


def parse(crs: Any, *, name: str = "crs") -> Any:
    """A ``pyproj.CRS`` from anything ``pyproj.CRS.from_user_input`` accepts; None stays None."""
    if crs is None:
        return None
    import pyproj

    try:
        return pyproj.CRS.from_user_input(crs)
    except pyproj.exceptions.CRSError as exc:
        raise ValidationError(f"{name}: not a coordinate reference system pyproj understands ({exc})") from None


def wkt(crs: Any, *, name: str = "crs") -> str | None:
    """One-line WKT of ``crs`` (None stays None), for file headers and comments."""
    parsed = parse(crs, name=name)
    return None if parsed is None else parsed.to_wkt()


def from_file(text: str | None, *, source: str) -> str | None:
    """The CRS string a file holds, kept when pyproj understands it (a warning and None otherwise)."""
    if text is None or not text.strip():
        return None
    try:
        parse(text)
    except ValidationError as exc:
        warnings.warn(f"{source}: ignoring its coordinate reference system: {exc}", stacklevel=3)
        return None
    return text.strip()


def label(crs: str | None) -> str | None:
    """Short form of a CRS for people and scripts: ``"EPSG:32632"`` when it has an authority code,
    else its WKT.

    Examples
    --------
    >>> label("EPSG:32632")
    'EPSG:32632'
    >>> label(None) is None
    True
    """
    parsed = parse(crs)
    if parsed is None:
        return None
    authority = parsed.to_authority(min_confidence=90)
    return ":".join(authority) if authority else parsed.to_wkt()


def describe(crs: str | None) -> str:
    """``"EPSG:32632 (WGS 84 / UTM zone 32N)"``, the name alone without a code, or ``"none"``."""
    parsed = parse(crs)
    if parsed is None:
        return "none"
    authority = parsed.to_authority(min_confidence=90)
    return f"{':'.join(authority)} ({parsed.name})" if authority else parsed.name

"""Input checks used at the public boundary, once.

Each helper names the argument, what was expected and what was given, so an error message can
be read without the source.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError


def describe(array: Any) -> str:
    """Short 'shape dtype' description of an array-like, for error messages.

    Examples
    --------
    >>> describe(np.zeros((2, 3), dtype=np.float32))
    'shape (2, 3) float32'
    """
    a = np.asarray(array)
    return f"shape {a.shape} {a.dtype}"


def as_points(points: Any, *, name: str = "points", dtype: Any = np.float64,
              allow_empty: bool = True, finite: bool = True) -> np.ndarray:
    """Return ``points`` as a C-contiguous (N, 3) array of finite values.

    Parameters
    ----------
    points : array-like (N, 3)
    name : argument name used in the error message.
    dtype : output dtype (float64 unless a kernel asks otherwise).
    allow_empty : whether N == 0 is accepted.
    finite : check for NaN / inf here (kernels that find them in their own pass set False).

    Raises
    ------
    ValidationError
        Wrong shape, non-numeric values, NaN or inf.

    Examples
    --------
    >>> as_points([[0, 1, 2]]).dtype
    dtype('float64')
    >>> as_points([[0, float("nan"), 2]], name="points_in_world")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: points_in_world: 1 of 1 points have NaN or inf coordinates (first at row 0)
    """
    try:
        a = np.asarray(points)
    except Exception as exc:  # ragged lists and the like
        raise ValidationError(f"{name}: expected an (N, 3) array, got {type(points).__name__} ({exc})") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValidationError(f"{name}: expected shape (N, 3), got {describe(a)}")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValidationError(f"{name}: expected numeric coordinates, got dtype {a.dtype}")
    if not allow_empty and a.shape[0] == 0:
        raise ValidationError(f"{name}: expected at least one point, got 0")
    a = np.ascontiguousarray(a, dtype=dtype)
    if not finite or np.isfinite(a).all():  # one flat pass; a per-row reduction is 5x slower
        return a
    ok = np.isfinite(a).all(axis=1)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        raise ValidationError(
            f"{name}: {bad.size:,} of {a.shape[0]:,} points have NaN or inf coordinates "
            f"(first at row {bad[0]})")
    return a


def as_array(value: Any, *, name: str, shape: tuple[int | None, ...], dtype: Any = np.float64,
             finite: bool = True) -> np.ndarray:
    """Return ``value`` as an array of ``shape`` (None = any length along that axis).

    Examples
    --------
    >>> as_array([1, 2, 3], name="translation", shape=(3,)).tolist()
    [1.0, 2.0, 3.0]
    >>> as_array([1, 2], name="translation", shape=(3,))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: translation: expected shape (3,), got shape (2,) int64
    """
    try:
        a = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name}: cannot convert to {np.dtype(dtype)} array ({exc})") from None
    expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        raise ValidationError(f"{name}: expected shape {expected}, got {describe(value)}")
    if finite and np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
        raise ValidationError(f"{name}: contains NaN or inf")
    return a


def positive(value: Any, *, name: str, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, checking that it is finite and > 0 (or >= 0).

    Examples
    --------
    >>> positive(2, name="fx")
    2.0
    >>> positive(0, name="fx")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: fx: expected a finite value > 0, got 0
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{name}: expected a number, got {value!r}") from None
    ok = np.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ValidationError(f"{name}: expected a finite value {'>=' if allow_zero else '>'} 0, got {value!r}")
    return v


def positive_int(value: Any, *, name: str, allow_zero: bool = False) -> int:
    """Return ``value`` as an int, checking that it is > 0 (or >= 0).

    Examples
    --------
    >>> positive_int(3.0, name="radius_px"), positive_int(0, name="radius_px", allow_zero=True)
    (3, 0)
    >>> positive_int(0, name="radius_px")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: radius_px: expected an integer > 0, got 0
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise ValidationError(f"{name}: expected an integer, got {value!r}")
    v = int(value)
    if v < 0 or (v == 0 and not allow_zero):
        raise ValidationError(f"{name}: expected an integer {'>=' if allow_zero else '>'} 0, got {v}")
    return v

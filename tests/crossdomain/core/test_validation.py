"""The boundary checks: as_points, as_array, positive, positive_int, describe; the error types."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.errors import CrossdomainError, FileFormatError, UnsupportedFormatError, ValidationError
from crossdomain.core.validation import as_array, as_points, describe, positive, positive_int


def test_error_types_are_value_errors():
    for cls in (ValidationError, FileFormatError, UnsupportedFormatError):
        assert issubclass(cls, CrossdomainError) and issubclass(cls, ValueError)
    import crossdomain.errors
    assert crossdomain.errors.ValidationError is ValidationError


def test_describe():
    assert describe(np.zeros((2, 3), np.float32)) == "shape (2, 3) float32"


def test_as_points_converts_and_keeps_rows():
    a = as_points([[1, 2, 3], [4, 5, 6]])
    assert a.dtype == np.float64 and a.flags["C_CONTIGUOUS"] and a.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert as_points(np.zeros((3, 3)), dtype=np.float32).dtype == np.float32
    f = np.asfortranarray(np.ones((4, 3)))
    assert as_points(f).flags["C_CONTIGUOUS"]
    assert as_points(np.zeros((0, 3))).shape == (0, 3)


@pytest.mark.parametrize("value, kw, match", [
    (np.zeros((2, 2)), {}, r"pts: expected shape \(N, 3\), got shape \(2, 2\) float64"),
    (np.zeros(3), {}, r"pts: expected shape \(N, 3\), got shape \(3,\)"),
    (np.array([[1, 2, 3]], dtype=object), {}, "pts: expected numeric coordinates, got dtype object"),
    (np.array([[True, False, True]]), {}, "pts: expected numeric coordinates, got dtype bool"),
    ([[0, 0, 0], [np.inf, 0, 0], [0, np.nan, 0]], {}, r"pts: 2 of 3 points have NaN or inf coordinates \(first at row 1\)"),
    (np.zeros((0, 3)), {"allow_empty": False}, "pts: expected at least one point, got 0"),
    ([[1, 2, 3], [1, 2]], {}, r"pts: expected an \(N, 3\) array"),
])
def test_as_points_rejects(value, kw, match):
    with pytest.raises(ValidationError, match=match):
        as_points(value, name="pts", **kw)


def test_as_array_shapes_and_finiteness():
    assert as_array([[1, 2], [3, 4], [5, 6]], name="uv", shape=(None, 2)).shape == (3, 2)
    with pytest.raises(ValidationError, match=r"uv: expected shape \(N, 2\), got shape \(3,\) int64"):
        as_array([1, 2, 3], name="uv", shape=(None, 2))
    with pytest.raises(ValidationError, match=r"K: expected shape \(3, 3\), got shape \(3, 4\)"):
        as_array(np.zeros((3, 4)), name="K", shape=(3, 3))
    with pytest.raises(ValidationError, match="depth: contains NaN or inf"):
        as_array([1.0, np.nan], name="depth", shape=(2,))
    assert np.isnan(as_array([1.0, np.nan], name="depth", shape=(2,), finite=False)[1])
    with pytest.raises(ValidationError, match="t: cannot convert to float64 array"):
        as_array(["x", "y", "z"], name="t", shape=(3,))


def test_positive():
    assert positive(0, name="r", allow_zero=True) == 0.0
    assert positive(np.float32(2.5), name="r") == 2.5
    for bad, match in ((-1, "got -1"), (np.inf, "got inf"), (np.nan, "got nan"), (0, "> 0, got 0")):
        with pytest.raises(ValidationError, match=f"r: expected a finite value .*{match}"):
            positive(bad, name="r")
    with pytest.raises(ValidationError, match="r: expected a number, got 'x'"):
        positive("x", name="r")


def test_positive_int():
    assert positive_int(3, name="n") == 3
    assert positive_int(np.int64(3), name="n") == 3
    assert positive_int(4.0, name="n") == 4
    assert positive_int(0, name="n", allow_zero=True) == 0
    with pytest.raises(ValidationError, match="n: expected an integer > 0, got 0"):
        positive_int(0, name="n")
    with pytest.raises(ValidationError, match="n: expected an integer >= 0, got -1"):
        positive_int(-1, name="n", allow_zero=True)
    with pytest.raises(ValidationError, match="n: expected an integer, got 2.5"):
        positive_int(2.5, name="n")
    with pytest.raises(ValidationError, match="n: expected an integer, got True"):
        positive_int(True, name="n")
    with pytest.raises(ValidationError, match="n: expected an integer, got '3'"):
        positive_int("3", name="n")

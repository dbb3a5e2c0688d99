"""Clouds with every kind of field, for the cloud-format tests."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core import PointCloud

#: Offset of survey-sized coordinates: a UTM easting, a 5.6e6 m northing, a height.
UTM_OFFSET = np.array([350_000.0, 5_600_000.0, 100.0])


def full_cloud(n: int, *, seed: int = 0, utm: bool = False, crs: str | None = None) -> PointCloud:
    """``n`` points with colours, normals, intensity, labels, instance, confidence, scan index,
    row / column index, a uint16 ``ring`` and a (N, 2) float64 ``uv``.

    Coordinates are whole millimetres; with ``utm`` they sit at :data:`UTM_OFFSET`, without it
    they are exact float32 values (so a float32 format keeps them exactly too).
    """
    rng = np.random.default_rng(seed)
    if utm:
        xyz = np.round(rng.uniform(0, 500, (n, 3)), 3) + UTM_OFFSET
    else:
        xyz = rng.uniform(-40, 40, (n, 3)).astype(np.float32).astype(np.float64)
    normals = rng.normal(size=(n, 3))
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
    fields = {
        "colors": rng.integers(0, 256, (n, 3)).astype(np.uint8),
        "normals": normals.astype(np.float32),
        "intensity": rng.random(n).astype(np.float32),
        "labels": rng.integers(-1, 4, n).astype(np.int32),
        "instance": rng.integers(0, 50, n).astype(np.int32),
        "confidence": rng.random(n).astype(np.float32),
        "scan_index": (np.arange(n) * 3 // max(n, 1)).astype(np.int32),
        "row_index": rng.integers(0, 1000, n).astype(np.int32),
        "column_index": rng.integers(0, 1000, n).astype(np.int32),
        "ring": rng.integers(0, 64, n).astype(np.uint16),
        "uv": rng.random((n, 2)),
    }
    return PointCloud(xyz, fields, crs)


@pytest.fixture
def make_cloud():
    return full_cloud


def assert_fields_equal(got: PointCloud, want: PointCloud, names) -> None:
    """Same values (and, for the well-known fields, the same dtype) in every field of ``names``."""
    from crossdomain.core.pointcloud import FIELD_DTYPES

    assert set(names) <= set(got.fields), f"missing {sorted(set(names) - set(got.fields))}"
    for name in names:
        a, b = got.fields[name], want.fields[name]
        assert a.shape == b.shape, name
        if name in FIELD_DTYPES or name == "scan_index":
            assert a.dtype == b.dtype, (name, a.dtype, b.dtype)
        np.testing.assert_array_equal(a.astype(np.float64), b.astype(np.float64), err_msg=name)


@pytest.fixture
def fields_equal():
    return assert_fields_equal

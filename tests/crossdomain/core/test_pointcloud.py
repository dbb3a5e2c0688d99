"""PointCloud: coordinates, fields, subsets, concatenation."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud, field_summary


def test_coordinates_are_float64_and_large_values_survive():
    utm = [[512345.678, 5412345.123, 101.25]]
    pc = PointCloud(np.array(utm, dtype=np.float64))
    assert pc.xyz.dtype == np.float64 and pc.xyz.flags["C_CONTIGUOUS"]
    assert pc.xyz[0].tolist() == utm[0]  # float32 would round the northing to 0.5 m steps
    assert float(np.float32(5412345.123)) != 5412345.123


def test_known_fields_get_their_dtypes_and_others_keep_theirs():
    pc = PointCloud(np.zeros((2, 3)), {"labels": [1, 2], "colors": [[1, 2, 3], [4, 5, 6]],
                                       "intensity": np.array([1, 2]), "gps_time": np.array([1.5, 2.5])})
    assert pc.fields["labels"].dtype == np.int32
    assert pc.fields["colors"].dtype == np.uint8
    assert pc.fields["intensity"].dtype == np.float32
    assert pc.fields["gps_time"].dtype == np.float64
    assert field_summary(pc.fields) == {"labels": "int32", "colors": "uint8[3]", "intensity": "float32",
                                        "gps_time": "float64"}


def test_subset_by_mask_index_and_slice_keeps_fields_aligned():
    pc = PointCloud(np.arange(12.0).reshape(4, 3), {"labels": [0, 1, 2, 3]})
    assert pc[np.array([True, False, True, False])].fields["labels"].tolist() == [0, 2]
    sub = pc[np.array([3, 1])]
    assert sub.xyz[:, 0].tolist() == [9.0, 3.0] and sub.fields["labels"].tolist() == [3, 1]
    assert len(pc[1:3]) == 2


def test_copy_is_independent():
    pc = PointCloud(np.zeros((1, 3)), {"labels": [5]})
    c = pc.copy()
    c.xyz[0, 0] = 1.0
    c.fields["labels"][0] = 7
    assert pc.xyz[0, 0] == 0.0 and pc.fields["labels"][0] == 5


def test_bounds():
    pc = PointCloud([[0, 5, -1], [2, 1, 3]])
    assert pc.bounds().tolist() == [[0.0, 1.0, -1.0], [2.0, 5.0, 3.0]]
    assert np.isnan(PointCloud(np.zeros((0, 3))).bounds()).all()


def test_concatenate_keeps_common_fields():
    a = PointCloud(np.zeros((2, 3)), {"labels": [1, 2], "intensity": [0.1, 0.2]})
    b = PointCloud(np.ones((1, 3)), {"labels": [3]})
    c = PointCloud.concatenate([a, b])
    assert len(c) == 3 and list(c.fields) == ["labels"] and c.fields["labels"].tolist() == [1, 2, 3]
    assert len(PointCloud.concatenate([])) == 0


def test_repr():
    assert repr(PointCloud(np.zeros((1234, 3)), {"labels": np.zeros(1234)})) == "PointCloud(1,234 points; labels: int32)"


@pytest.mark.parametrize("xyz, match", [
    (np.zeros((3, 2)), r"xyz: expected shape \(N, 3\), got shape \(3, 2\)"),
    ([[0.0, np.nan, 0.0]], "xyz: 1 of 1 points have NaN or inf coordinates"),
    ([["a", "b", "c"]], "xyz: expected numeric coordinates"),
])
def test_bad_coordinates(xyz, match):
    with pytest.raises(ValidationError, match=match):
        PointCloud(xyz)


@pytest.mark.parametrize("name, values, match", [
    ("labels", [1, 2, 3], r"field 'labels': expected 2 rows \(one per point\), got shape \(3,\)"),
    ("colors", [1, 2], r"field 'colors': expected shape \(2, 3\), got \(2,\)"),
    ("normals", np.zeros((2, 2)), r"field 'normals': expected shape \(2, 3\)"),
    ("feature", np.zeros((2, 2, 2)), r"field 'feature': expected \(N,\) or \(N, K\)"),
    ("", [1, 2], "field name: expected a non-empty string"),
    ("labels", 5, r"field 'labels': expected 2 rows"),
])
def test_bad_fields(name, values, match):
    pc = PointCloud(np.zeros((2, 3)))
    with pytest.raises(ValidationError, match=match):
        pc.set_field(name, values)


def test_crs_follows_subsets_copies_and_concatenation():
    pc = PointCloud(np.zeros((3, 3)), {"labels": [0, 1, 2]}, crs="EPSG:32632")
    assert pc[np.array([0, 2])].crs == "EPSG:32632" and pc.copy().crs == "EPSG:32632"
    local = PointCloud(np.ones((1, 3)), {"labels": [5]})
    assert PointCloud.concatenate([local, pc]).crs == "EPSG:32632"  # clouds without a CRS do not count
    assert repr(pc) == "PointCloud(3 points; labels: int32; crs 'EPSG:32632')"
    with pytest.raises(ValidationError, match="clouds: expected one CRS, got 2 different ones"):
        PointCloud.concatenate([pc, PointCloud(np.zeros((1, 3)), crs="EPSG:25832")])
    for bad in ("", "  ", 32632):
        with pytest.raises(ValidationError, match="crs: expected None or a non-empty CRS string"):
            PointCloud(np.zeros((1, 3)), crs=bad)

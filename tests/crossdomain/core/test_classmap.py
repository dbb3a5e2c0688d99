"""ClassMap: names, colours, ASPRS LAS codes."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.classmap import BACKGROUND, UNLABELLED, UNLABELLED_COLOR, ClassMap, default_palette
from crossdomain.core.errors import ValidationError

# ASPRS LAS 1.4 standard codes: 2 ground, 6 building, 17 bridge deck, 64+ user-definable
BRIDGE = ClassMap(("background", "deck", "railing", "pier"), asprs_codes=(1, 17, 64, 65))


def test_asprs_round_trip_keeps_unlabelled_and_background_apart():
    labels = np.array([UNLABELLED, BACKGROUND, 1, 2, 3, 3, -1], dtype=np.int32)
    codes = BRIDGE.to_asprs(labels)
    assert codes.dtype == np.uint8
    assert codes.tolist() == [0, 1, 17, 64, 65, 65, 0]
    back = BRIDGE.from_asprs(codes)
    assert back.dtype == np.int32
    np.testing.assert_array_equal(back, labels)


def test_unknown_codes_become_unlabelled():
    assert BRIDGE.from_asprs(np.array([2, 6, 255, 17])).tolist() == [-1, -1, -1, 1]


def test_without_codes_class_i_is_code_i():
    cm = ClassMap(("background", "a", "b"))
    assert cm.to_asprs(np.array([-1, 0, 1, 2])).tolist() == [0, 0, 1, 2]
    # background and unlabelled share code 0: the way back gives background
    assert cm.from_asprs(np.array([0, 1, 2, 3])).tolist() == [0, 1, 2, -1]


def test_labels_out_of_range_are_rejected():
    with pytest.raises(ValidationError, match=r"labels: expected values in -1..3, got -1..4"):
        BRIDGE.to_asprs(np.array([-1, 4]))
    with pytest.raises(ValidationError, match=r"labels: expected values in -1..3, got -2..0"):
        BRIDGE.to_asprs(np.array([-2, 0]))
    assert BRIDGE.to_asprs(np.array([], dtype=np.int32)).tolist() == []


def test_index_and_colors():
    assert BRIDGE.index("railing") == 2
    with pytest.raises(ValidationError, match=r"class 'roof': expected one of \['background', 'deck'"):
        BRIDGE.index("roof")
    rgb = BRIDGE.colorize(np.array([[-1, 0], [3, 1]]))
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == UNLABELLED_COLOR.tolist()
    assert rgb[1, 0].tolist() == BRIDGE.colors[3].tolist()
    assert len(np.unique(default_palette(20), axis=0)) == 20
    assert not BRIDGE.colors.flags.writeable


def test_dict_round_trip():
    assert ClassMap.from_dict(BRIDGE.to_dict()) == BRIDGE
    plain = ClassMap.from_names(["background", "x"])
    assert ClassMap.from_dict(plain.to_dict()) == plain and plain.asprs_codes is None
    with pytest.raises(ValidationError, match="class map: expected a mapping with 'names'"):
        ClassMap.from_dict({"colors": []})


@pytest.mark.parametrize("kw, match", [
    ({"names": ()}, "names: expected at least one class"),
    ({"names": ("a", "a")}, "names: class names must be unique"),
    ({"names": ("a", "b"), "colors": [[0, 0, 0]]}, r"colors: expected shape \(2, 3\), got \(1, 3\)"),
    ({"names": ("a", "b"), "asprs_codes": (1,)}, "asprs_codes: expected 2 codes, got 1"),
    ({"names": ("a", "b"), "asprs_codes": (1, 1)}, "asprs_codes: expected distinct codes in 0..255"),
    ({"names": ("a", "b"), "asprs_codes": (1, 256)}, "asprs_codes: expected distinct codes in 0..255"),
    ({"names": ("a", "b"), "asprs_codes": (0, 2)}, "asprs_codes: code 0 .* reserved for unlabelled"),
])
def test_bad_class_maps(kw, match):
    with pytest.raises(ValidationError, match=match):
        ClassMap(**kw)


def test_equality_and_hash_compare_colours_by_value():
    a = ClassMap(("background", "x"), colors=[[0, 0, 0], [1, 2, 3]])
    b = ClassMap(("background", "x"), colors=np.array([[0, 0, 0], [1, 2, 3]]))
    c = ClassMap(("background", "x"), colors=[[0, 0, 0], [1, 2, 4]])
    assert a == b and hash(a) == hash(b) and a != c
    assert len({a, b, c}) == 2
    assert a != "background"

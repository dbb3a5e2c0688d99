from __future__ import annotations

import numpy as np
import pytest

from calibration.presets import PRESETS, get_preset, kinect_v2_depth, list_presets, nyu_depth_v2_rgb, primesense
from crossdomain.core.errors import ValidationError
from crossdomain.io.cameras import read_camera


def test_kinect_v2_values_of_the_issue():
    cam = kinect_v2_depth()
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (512, 424, 365.456, 365.456, 254.878, 205.395)
    assert cam.distortion is None


def test_nyu_rgb_values_of_the_toolbox():
    cam = nyu_depth_v2_rgb()
    np.testing.assert_allclose([cam.fx, cam.fy, cam.cx, cam.cy],
                               [518.857901, 519.469611, 325.582449, 253.736166], atol=1e-6)
    np.testing.assert_allclose(cam.distortion, [0.207966153, -0.586138252, 0.000722314, 0.001047963, 0.498569867],
                               atol=1e-9)


def test_every_preset_is_a_valid_camera_with_its_source_documented():
    assert list_presets() == sorted(PRESETS)
    for name in list_presets():
        cam = get_preset(name)
        assert 0 < cam.cx < cam.width and 0 < cam.cy < cam.height
        doc = PRESETS[name].__doc__
        assert doc and any(word in doc for word in ("From", "issue", "Open3D")), name
    with pytest.raises(ValidationError, match="expected one of"):
        get_preset("azure_kinect_nfov")


def test_primesense_matches_open3d_test_data(real_data):
    assert read_camera(real_data / "open3d_rgbd_testdata" / "camera_primesense.json") == primesense()

"""The synthetic road: markings where the truth says, dashes, slope, density fall-off, lat/lon rows."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crossdomain.core.errors import ValidationError
from crossdomain.io.local_frame import LocalFrame
from crossdomain.synthetic.road import RoadConfig, make_road, road_rows


def test_paint_lies_on_its_marking_and_reads_brighter():
    scene = make_road(RoadConfig(n_markings=3, length_m=20.0, curvature_per_m=0.01, clutter=False, seed=1))
    inten = scene.cloud.fields["intensity"]
    for k in range(3):
        pts = scene.cloud.xyz[scene.marking == k, :2]
        d = cKDTree(scene.markings[k][:, :2]).query(pts)[0]
        assert len(pts) > 100 and d.max() < 0.075 + 0.06  # half a marking + half a 0.1 m truth step
    paint, asphalt = inten[scene.marking >= 0], inten[scene.marking < 0]
    assert 0.55 < np.median(paint) < 0.7 and 0.15 < np.median(asphalt) < 0.3
    assert 0.1 < (paint <= 0.5).mean() < 0.3  # realistic overlap with the asphalt
    np.testing.assert_allclose(np.diff(scene.offsets_m), 3.5)


def test_dashes_and_gaps():
    scene = make_road(RoadConfig(n_markings=2, length_m=52.0, heading_deg=0.0, dashed=(1,), dash_m=3.0, gap_m=10.0,
                                 clutter=False, range_falloff_m=None, seed=2))
    x = np.sort(scene.cloud.xyz[scene.marking == 1, 0])  # heading 0: along the road is x
    gaps = np.diff(x)[np.diff(x) > 1.0]
    assert len(gaps) == 3 and np.allclose(gaps, 10.0, atol=0.5)
    assert np.diff(np.sort(scene.cloud.xyz[scene.marking == 0, 0])).max() < 1.0


def test_slope_cross_fall_and_density_falloff():
    cfg = RoadConfig(n_markings=2, length_m=40.0, heading_deg=0.0, slope=0.05, cross_fall=0.02, clutter=False,
                     noise_m=0.0, range_falloff_m=10.0, seed=3)
    scene = make_road(cfg)
    road = np.abs(scene.cloud.xyz[:, 1]) < cfg.half_width_m - 0.01
    x, y, z = scene.cloud.xyz[road].T
    np.testing.assert_allclose(z, 0.05 * x + 0.02 * y, atol=1e-9)
    near, far = np.abs(x - 20) < 5, np.abs(x - 20) > 15
    assert (near.sum() / 10) > 3 * (far.sum() / 10)


def test_rows_are_lat_lon_alt_intensity_of_the_enu_frame():
    scene = make_road(RoadConfig(n_markings=2, length_m=10.0, seed=4))
    rows = road_rows(scene, lat_deg=-33.4, lon_deg=-70.6, height_m=500.0)
    frame = LocalFrame(np.array([-70.6, -33.4, 500.0]), geographic=True)
    back = frame.to_local(rows[:, [1, 0, 2]])
    np.testing.assert_allclose(back, scene.cloud.xyz, atol=1e-6)
    np.testing.assert_allclose(rows[:, 3], scene.cloud.fields["intensity"] * 100, rtol=1e-6)


def test_bad_config():
    with pytest.raises(ValidationError, match="dashed"):
        RoadConfig(n_markings=2, dashed=(2,))
    with pytest.raises(ValidationError, match="length_m"):
        RoadConfig(length_m=0.0)

"""The lane pipeline on synthetic roads with known markings, its steps, and the real KITTI scan."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io.local_frame import LocalFrame
from crossdomain.pipelines.lanes import LaneConfig, detect_lanes, lanes_geojson, read_lane_input, write_lane_outputs
from crossdomain.pipelines.lanes import stages
from crossdomain.synthetic.road import RoadConfig, make_road, write_road_rows
from crossdomain.testing.lanes import densify, lane_errors as _lane_errors

KITTI = Path(__file__).resolve().parents[4] / "shared" / "data" / "real" / "kitti_object_000008" / "000008.bin"
if not KITTI.exists():
    KITTI = Path("/work/shared/data/real/kitti_object_000008/000008.bin")


@pytest.fixture(scope="module")
def straight():
    scene = make_road(RoadConfig(n_markings=8, length_m=40.0, heading_deg=20.0, density_per_m2=110.0, seed=3))
    return scene, detect_lanes(scene.cloud)


def test_straight_road_gives_the_papers_eight_lanes(straight):
    scene, result = straight
    assert len(result.lanes) == 8
    assert [lane.model for lane in result.lanes] == ["line"] * 8
    assert all(not lane.dashed for lane in result.lanes)
    assert max(_lane_errors(scene, result)) < 0.05
    for lane in result.lanes:
        d = lane.polyline_local[-1, :2] - lane.polyline_local[0, :2]
        heading = np.rad2deg(np.arctan2(d[1], d[0])) % 180
        assert abs(heading - 20.0) < 0.5
        assert 35.0 < lane.length_m <= 40.5
    # each lane's voxels are paint of that marking (truth through the input points)
    on = result.point_lane >= 0
    assert (scene.marking[on] == result.point_lane[on]).mean() > 0.98
    assert (result.point_lane[scene.marking >= 0] >= 0).mean() > 0.6


def test_curved_road_quadratics_follow_the_truth():
    scene = make_road(RoadConfig(n_markings=4, length_m=40.0, curvature_per_m=1 / 120, density_per_m2=110.0,
                                 clutter=False, seed=4))
    result = detect_lanes(scene.cloud)
    assert len(result.lanes) == 4
    assert [lane.model for lane in result.lanes] == ["quadratic"] * 4
    assert max(_lane_errors(scene, result)) < 0.05


def test_clothoid_road_is_fitted_as_well_as_a_quadratic_can():
    """A clothoid (curvature 0 -> 0.01 /m over 40 m) is a cubic: the best quadratic misses it by
    ~10 cm at worst; ours must stay within 3 cm of that."""
    from crossdomain.pipelines.lanes.fit import road_coordinates

    scene = make_road(RoadConfig(n_markings=3, length_m=40.0, curvature_rate_per_m2=1 / 4000, density_per_m2=110.0,
                                 clutter=False, seed=5))
    result = detect_lanes(scene.cloud)
    assert len(result.lanes) == 3
    errors = _lane_errors(scene, result)
    for lane, err in zip(result.lanes, errors):
        xy = lane.polyline_local[:, :2] + result.frame.origin[:2]
        k = int(np.argmin([cKDTree(densify(scene.markings[m])).query(xy)[0].mean() for m in range(3)]))
        truth = scene.markings[k][:, :2] - result.frame.origin[:2]
        s, t = road_coordinates(truth, result.heading_rad, result.center_local)
        best = np.abs(np.polynomial.polynomial.Polynomial.fit(s, t, 2)(s) - t).max()
        assert lane.model == "quadratic"
        assert err < best + 0.03


def test_dashed_markings_with_ten_metre_gaps_are_one_lane_each():
    scene = make_road(RoadConfig(n_markings=4, length_m=60.0, dashed=(1, 2), dash_m=3.0, gap_m=10.0,
                                 density_per_m2=100.0, seed=6))
    result = detect_lanes(scene.cloud)
    assert len(result.lanes) == 4
    assert [lane.dashed for lane in result.lanes] == [False, True, True, False]
    assert max(_lane_errors(scene, result)) < 0.05


def test_sloped_cross_fallen_road_keeps_the_count():
    scene = make_road(RoadConfig(n_markings=6, length_m=40.0, slope=0.06, cross_fall=0.03, density_per_m2=110.0,
                                 seed=7))
    result = detect_lanes(scene.cloud)
    assert len(result.lanes) == 6
    assert max(_lane_errors(scene, result)) < 0.05
    one_plane = detect_lanes(scene.cloud, config=LaneConfig(road_tile_m=0.0))
    assert len(one_plane.lanes) == 6


def test_no_paint_gives_zero_lanes_and_an_empty_valid_geojson(tmp_path):
    scene = make_road(RoadConfig(n_markings=4, length_m=30.0, paint=False, density_per_m2=100.0, seed=8))
    result = detect_lanes(scene.cloud)
    assert result.lanes == []
    assert "threshold" in result.message
    assert (result.point_lane == -1).all()
    paths = write_lane_outputs(result, scene.cloud, tmp_path / "out", input_path="road.ply")
    doc = json.loads(paths["geojson"].read_text())
    assert doc == {"type": "FeatureCollection", "features": []}
    assert json.loads(paths["json"].read_text())["count"] == 0


def test_latlon_rows_give_the_lanes_of_their_metric_twin(tmp_path):
    scene = make_road(RoadConfig(n_markings=4, length_m=40.0, heading_deg=-35.0, density_per_m2=100.0, seed=9))
    metric = detect_lanes(scene.cloud)
    path = write_road_rows(scene, tmp_path / "road.csv", lat_deg=48.1, lon_deg=11.5, height_m=520.0)
    cloud = read_lane_input(path)
    assert cloud.crs == "EPSG:4326"
    geo = detect_lanes(cloud)
    assert geo.frame.geographic
    assert len(geo.lanes) == len(metric.lanes) == 4
    doc = lanes_geojson(geo)
    scene_frame = LocalFrame(np.array([11.5, 48.1, 520.0]), geographic=True, crs="EPSG:4326")
    for feature, lane in zip(doc["features"], metric.lanes):
        lonlat = np.array(feature["geometry"]["coordinates"])
        assert 11.49 < lonlat[0, 0] < 11.51 and 48.09 < lonlat[0, 1] < 48.11  # lon, lat order
        back = scene_frame.to_local(lonlat)[:, :2]
        twin = lane.polyline_local[:, :2] + metric.frame.origin[:2]
        d = cKDTree(densify(twin)).query(back[1:-1])[0]
        assert d.max() < 0.01
        assert feature["properties"]["model"] == lane.model
        assert feature["properties"]["dashed"] == lane.dashed
        assert abs(feature["properties"]["length_m"] - lane.length_m) < 1.0  # end voxels differ (the two frames cut different voxels)
    assert max(_lane_errors(scene, metric)) < 0.05


def test_outputs_cloud_png_config(tmp_path, straight):
    scene, result = straight
    from crossdomain.io import read_cloud
    from crossdomain.io.images import read_image

    paths = write_lane_outputs(result, scene.cloud, tmp_path / "out", input_path="scan.ply")
    back = read_cloud(paths["cloud"])
    np.testing.assert_array_equal(back.fields["lane"], result.point_lane)
    image = read_image(paths["png"])
    assert image.ndim == 3 and image.shape[2] == 3 and image.shape[0] > 100
    assert LaneConfig.load(paths["config"]) == LaneConfig()
    doc = json.loads(paths["geojson"].read_text())
    assert "crs" not in doc and len(doc["features"]) == 8
    props = doc["features"][0]["properties"]
    assert set(props) == {"id", "model", "points", "dashed", "length_m"}
    info = json.loads(paths["json"].read_text())
    assert info["count"] == 8 and len(info["lanes"][0]["coefficients"]) == 3


def test_projected_crs_is_named_in_the_geojson(straight):
    scene, _ = straight
    cloud = PointCloud(scene.cloud.xyz + [350000.0, 5600000.0, 100.0], scene.cloud.fields, "EPSG:32632")
    result = detect_lanes(cloud)
    doc = lanes_geojson(result)
    assert doc["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::32632"
    first = np.array(doc["features"][0]["geometry"]["coordinates"])
    assert 340000 < first[:, 0].min() and first[:, 1].max() < 5610000


@pytest.mark.skipif(not KITTI.exists(), reason="KITTI sample not present")
def test_kitti_scan_runs_and_renders(tmp_path):
    cloud = read_lane_input(KITTI)
    result = detect_lanes(cloud)
    assert result.road.sum() > 1000  # the street under the car is found
    assert result.threshold_mode == "relative" and result.intensity_scale == 1.0
    paths = write_lane_outputs(result, cloud, tmp_path / "kitti", input_path=KITTI)
    assert paths["cloud"].suffix == ".ply" and paths["png"].stat().st_size > 1000
    assert len(json.loads(paths["geojson"].read_text())["features"]) == len(result.lanes)


# --- steps -----------------------------------------------------------------------------------------

def test_radius_outliers_match_open3d():
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(1)
    xyz = np.vstack([rng.uniform(0, 2, (3000, 3)) * [1, 1, 0.05], rng.uniform(-5, 5, (50, 3))])
    ours = stages.radius_outlier_inliers(xyz, radius_m=0.1, min_neighbors=3)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    _, kept = pc.remove_radius_outlier(nb_points=3, radius=0.1)
    want = np.zeros(len(xyz), bool)
    want[np.asarray(kept)] = True
    np.testing.assert_array_equal(ours, want)


def test_ransac_plane_finds_a_tilted_plane_among_clutter():
    rng = np.random.default_rng(2)
    xy = rng.uniform(-10, 10, (4000, 2))
    z = 0.05 * xy[:, 0] - 0.02 * xy[:, 1] + 3.0 + rng.normal(0, 0.01, 4000)
    pts = np.vstack([np.column_stack([xy, z]), rng.uniform(-10, 10, (2000, 3)) + [0, 0, 5]])
    plane, inliers = stages.ransac_plane(pts, distance_m=0.05, rng=rng)
    normal = np.array([-0.05, 0.02, 1.0]) / np.linalg.norm([-0.05, 0.02, 1.0])
    assert np.degrees(np.arccos(abs(plane[:3] @ normal))) < 0.2
    assert inliers[:4000].mean() > 0.99 and inliers[4000:].mean() < 0.05
    steep, none = stages.ransac_plane(np.column_stack([xy[:, 0], np.zeros(4000), xy[:, 1]]), max_tilt_deg=15.0)
    assert np.isnan(steep).all() and not none.any()  # a wall is no road


def test_intensity_scale_and_otsu():
    assert stages.intensity_full_scale(np.linspace(0, 87, 100)) == 100.0
    assert stages.intensity_full_scale(np.linspace(0, 0.9, 100)) == 1.0
    values = np.concatenate([np.full(900, 0.2), np.full(100, 0.8)])
    assert 0.2 <= stages.otsu_threshold(values) < 0.8
    assert stages.otsu_threshold(np.full(10, 0.3)) == 1.0


def test_otsu_mode_finds_the_lanes(straight):
    scene, _ = straight
    result = detect_lanes(scene.cloud, config=LaneConfig(intensity_threshold="otsu", direction="pca"))
    assert len(result.lanes) == 8 and 0.3 < result.threshold < 0.6


def test_local_frame_round_trip_and_metric_shift():
    frame = LocalFrame(np.array([-70.6, -33.4, 500.0]), geographic=True, crs="EPSG:4326")
    lonlat = np.array([[-70.6005, -33.4003, 510.0], [-70.5995, -33.3998, 495.0]])
    enu = frame.to_local(lonlat)
    np.testing.assert_allclose(frame.from_local(enu), lonlat, atol=1e-9)
    assert enu[0, 0] < 0 and enu[0, 1] < 0 and enu[1, 0] > 0  # west/south negative
    shift = LocalFrame(np.array([1e5, 5e6, 10.0]))
    np.testing.assert_array_equal(shift.from_local(shift.to_local([[1e5 + 1, 5e6 - 2, 11.0]])), [[1e5 + 1, 5e6 - 2, 11.0]])


@pytest.mark.parametrize("kwargs, word", [({"voxel_size_m": 0}, "voxel_size_m"),
                                          ({"intensity_threshold": 1.5}, "intensity_threshold"),
                                          ({"intensity_threshold": "auto"}, "intensity_threshold"),
                                          ({"direction": "radon"}, "direction"),
                                          ({"plane_iterations": 0}, "plane_iterations"),
                                          ({"intensity_scale": -1.0}, "intensity_scale")])
def test_config_refuses_bad_values(kwargs, word):
    with pytest.raises(ValidationError, match=word):
        LaneConfig(**kwargs)


def test_cloud_without_intensity_is_refused():
    with pytest.raises(ValidationError, match="intensity"):
        detect_lanes(PointCloud(np.zeros((3, 3))))
    with pytest.raises(ValidationError, match="PointCloud"):
        detect_lanes(np.zeros((3, 3)))


def test_config_round_trip(tmp_path):
    cfg = LaneConfig(intensity_threshold="otsu", road_tile_m=0.0, direction="pca")
    assert LaneConfig.load(cfg.save(tmp_path / "c.json")) == cfg
    assert LaneConfig.load(cfg.save(tmp_path / "c.yaml")) == cfg


def test_cluster_offsets_is_dbscan():
    from sklearn.cluster import DBSCAN

    from crossdomain.pipelines.lanes.fit import cluster_offsets

    rng = np.random.default_rng(5)
    x = np.concatenate([rng.normal(c, 0.05, 300) for c in (-3.5, 0.0, 0.35, 3.5)] + [rng.uniform(-6, 6, 200)])
    ours = cluster_offsets(x, eps_m=0.1, min_points=10)
    ref = DBSCAN(eps=0.1, min_samples=10).fit_predict(x.reshape(-1, 1))
    xs = np.sort(x)
    counts = np.searchsorted(xs, x + 0.1, side="right") - np.searchsorted(xs, x - 0.1, side="left")
    core = counts >= 10
    assert ((ours == -1) == (ref == -1)).all()
    pairs = np.unique(np.column_stack([ours[core], ref[core]]), axis=0)  # one to one on the core points
    assert len(pairs) == len(np.unique(ref[core])) == len(np.unique(ours[core]))
    assert (np.diff([x[ours == k].mean() for k in range(ours.max() + 1)]) > 0).all()  # numbered by offset
    # a border point goes to a cluster one of whose cores is within eps
    for i in np.flatnonzero(~core & (ours >= 0)):
        assert (np.abs(x[core & (ours == ours[i])] - x[i]) <= 0.1).any()


@pytest.mark.parametrize("eps", [0.1, 0.2, 0.3, 0.7])
def test_cluster_offsets_matches_sklearn_on_offsets_exactly_eps_apart(eps):
    """Offsets on a grid of step eps: every neighbour pair is a tie, where rounding x + eps used to
    miss (or add) a neighbour; the core points and the clusters of the cores are scikit-learn's."""
    from sklearn.cluster import DBSCAN

    from crossdomain.pipelines.lanes.fit import cluster_offsets

    rng = np.random.default_rng(7)
    x = rng.integers(0, 300, 1500) * eps + rng.choice([0.0, 0.7, 1.3], 1500)
    db = DBSCAN(eps=eps, min_samples=12).fit(x.reshape(-1, 1))
    core = np.zeros(len(x), bool)
    core[db.core_sample_indices_] = True
    ours = cluster_offsets(x, eps_m=eps, min_points=12)
    xs = np.sort(x)
    counts = np.abs(x[:, None] - xs[None, :]) <= eps
    assert ((counts.sum(axis=1) >= 12) == core).all()  # the oracle's core points are scikit-learn's
    assert ((ours == -1) == (db.labels_ == -1)).all()
    pairs = np.unique(np.column_stack([ours[core], db.labels_[core]]), axis=0)
    assert len(pairs) == len(np.unique(db.labels_[core])) == len(np.unique(ours[core]))

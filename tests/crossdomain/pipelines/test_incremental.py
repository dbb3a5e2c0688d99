"""Incremental instance segmentation (crossdomain.pipelines.incremental.map)."""

from __future__ import annotations

import numpy as np
import pytest

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.rigid import Rigid3
from crossdomain.metrics import clustering_scores
from crossdomain.pipelines.incremental import IncrementalConfig, InstanceMap
from crossdomain.synthetic.corridor import GROUND, WALL, corridor_sequence


def wall(x0, x1, y, *, spacing=0.05, height=2.0, seed=0, noise=0.005):
    """Random points on the vertical plane y = const between x0 and x1 (irregular sampling)."""
    rng = np.random.default_rng(seed)
    n = int((x1 - x0) * height / spacing ** 2)
    return np.column_stack([rng.uniform(x0, x1, n), y + rng.normal(0, noise, n), rng.uniform(0, height, n)])


@pytest.fixture(scope="module")
def corridor():
    return corridor_sequence(n_scans=14, azimuth_step_deg=0.4, seed=3)


def feed(m, seq, scans):
    return [m.add_scan(seq.points_in_scan[i], seq.labels[i], seq.world_from_scan[i], name=str(i)) for i in scans]


def same_map(a: InstanceMap, b: InstanceMap) -> None:
    np.testing.assert_array_equal(a.points_in_world, b.points_in_world)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.instance_ids, b.instance_ids)
    np.testing.assert_array_equal(a.normals, b.normals)  # NaN where undefined, in the same places
    ia, ib = a.instances(), b.instances()
    for k in ia:
        np.testing.assert_array_equal(ia[k], ib[k])


def test_two_separate_walls_of_one_class_are_two_instances():
    a, b = wall(0, 3, 2.0, seed=1), wall(4, 7, 2.0, seed=2)  # 1 m apart, coplanar
    c = wall(0, 7, -2.0, seed=3)  # the opposite side, parallel
    points = np.concatenate([a, b, c])
    m = InstanceMap()
    r = m.add_scan(points, np.full(len(points), WALL), Rigid3.identity())
    ids = m.instance_ids
    xyz = m.points_in_world
    side_a, side_b, side_c = (xyz[:, 1] > 0) & (xyz[:, 0] < 3.5), (xyz[:, 1] > 0) & (xyz[:, 0] > 3.5), xyz[:, 1] < 0
    assert len(np.unique(ids)) == 3 == len(r.opened)
    for side in (side_a, side_b, side_c):
        assert len(np.unique(ids[side])) == 1
    assert len({ids[side_a][0], ids[side_b][0], ids[side_c][0]}) == 3
    inst = m.instances()
    assert inst["points"].sum() == len(m) and set(inst["label"].tolist()) == {WALL}


def test_a_wall_seen_over_ten_scans_stays_one_instance():
    long_wall = wall(0, 20, 2.0, seed=4)
    m = InstanceMap()
    opened, merges = [], []
    for k in range(10):
        sensor = np.array([2.0 * k, 0.0, 1.0])
        yaw = 0.05 * np.sin(k)
        world_from_scan = Rigid3.from_euler_zyx(yaw, 0.0, 0.0, translation=sensor)
        seen = long_wall[np.abs(long_wall[:, 0] - sensor[0] - 1.0) < 2.5]  # a window sliding along the wall
        r = m.add_scan(world_from_scan.inverse().apply(seen), np.full(len(seen), WALL), world_from_scan)
        opened += r.opened
        merges += r.merges
    assert len(np.unique(m.instance_ids)) == 1
    inst = m.instances()
    assert inst["id"].tolist() == [0] and inst["points"].tolist() == [len(m)]
    assert (inst["first_scan"][0], inst["last_scan"][0]) == (0, 9)
    np.testing.assert_allclose(inst["bbox_min"][0][[0, 2]], [0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(inst["bbox_max"][0][[0, 2]], [20.0, 2.0], atol=0.05)
    assert opened == [0] and merges == []


def test_corridor_instances_match_ground_truth(corridor):
    m = InstanceMap()
    reports = feed(m, corridor, range(len(corridor)))
    truth = np.concatenate([t[r.new_rows] for t, r in zip(corridor.instance, reports)])
    labels_truth = np.concatenate([t[r.new_rows] for t, r in zip(corridor.labels, reports)])
    np.testing.assert_array_equal(m.labels, labels_truth)  # each map point keeps its scan point's class
    scores = clustering_scores(m.instance_ids, truth)
    # the robust rule's class smoothing moves a few rim points of small objects (0.990 measured)
    assert scores["nmi"] > 0.95 and scores["ari"] > 0.95 and scores["homogeneity"] > 0.985
    ids = m.instance_ids
    # the ground, seen in pieces around the sensor's blind circle, ends as one instance
    ground = labels_truth == GROUND
    assert np.unique(ids[ground], return_counts=True)[1].max() >= 0.98 * ground.sum()  # 98.2 % (robust rule)
    # no instance holds two wall segments (they stand 1 m apart)
    for i in np.unique(ids[(labels_truth == WALL) & (ids >= 0)]):
        counts = np.unique(truth[(ids == i) & (labels_truth == WALL)], return_counts=True)[1]
        assert counts.max() >= 0.99 * counts.sum()
    assert any(r.merges for r in reports)  # far walls come in pieces that later scans join


def test_refeeding_a_scan_changes_nothing(corridor):
    m = InstanceMap()
    feed(m, corridor, range(5))
    before = (m.points_in_world, m.labels, m.instance_ids, m.normals, m.instances())
    r = feed(m, corridor, [4])[0]
    assert r.points_new == 0 and r.points_touched == 0 and r.opened == r.joined == r.merges == ()
    assert r.points_cropped == r.points_in - int((np.abs(corridor.points_in_scan[4]) > 15).any(axis=1).sum())
    np.testing.assert_array_equal(before[0], m.points_in_world)
    np.testing.assert_array_equal(before[2], m.instance_ids)
    np.testing.assert_array_equal(before[3], m.normals)
    for k in before[4]:
        np.testing.assert_array_equal(before[4][k], m.instances()[k])


def test_save_load_mid_sequence_equals_uninterrupted_run(corridor, tmp_path):
    full = InstanceMap()
    reports_full = feed(full, corridor, range(len(corridor)))
    half = InstanceMap()
    feed(half, corridor, range(4))
    half.save(tmp_path / "map.npz")
    resumed = InstanceMap.load(tmp_path / "map.npz")
    assert resumed.scans == 4 and resumed.names == ["0", "1", "2", "3"]
    reports_resumed = feed(resumed, corridor, range(4, len(corridor)))
    same_map(full, resumed)
    for a, b in zip(reports_full[4:], reports_resumed):
        assert {k: v for k, v in a.row().items() if k != "seconds"} == {k: v for k, v in b.row().items() if k != "seconds"}


def test_journal_replays_to_the_same_map(corridor):
    m = InstanceMap()
    deltas = []
    for i in range(6):
        first = len(m)
        feed(m, corridor, [i])
        deltas.append(m.last_scan_delta(first))
    assert sum(len(d["updated_rows"]) for d in deltas) > 0  # older normals completed by later scans
    same_map(m, InstanceMap.from_journal(m.to_arrays(first_point=len(m)), deltas))


def test_work_is_bounded_by_new_points_not_map_size(corridor):
    """A scan costs the same points touched whether the map is empty or holds a large region
    elsewhere: only the new points, their neighbours and their neighbours' neighbours."""
    plain = InstanceMap()
    loaded = InstanceMap()
    rng = np.random.default_rng(0)
    for x in (300.0, 330.0):  # labelled ground 300 m away, 28 x 28 m at a point every ~0.1 m
        far = rng.uniform([-14, -14, 0], [14, 14, 0.02], (90_000, 3))
        loaded.add_scan(far, np.full(len(far), GROUND), Rigid3.from_euler_zyx(0, 0, 0, translation=[x, 0, 0]))
    grown = len(loaded)
    a = feed(plain, corridor, range(6))
    b = feed(loaded, corridor, range(6))
    assert grown > 100_000
    for ra, rb in zip(a, b):
        assert (ra.points_new, ra.points_neighbors, ra.points_touched, ra.edges) == \
            (rb.points_new, rb.points_neighbors, rb.points_touched, rb.edges)
    np.testing.assert_array_equal(plain.labels, loaded.labels[grown:])
    # and what it touches lies within two neighbour radii of its new points
    from scipy.spatial import cKDTree
    xyz, first = plain.points_in_world, plain.first_scan
    for ra in a[1:]:
        tree = cKDTree(xyz[first <= ra.scan])
        near = tree.query_ball_point(xyz[first == ra.scan], r=2 * plain.config.radius_m + 1e-9)
        assert ra.points_new < ra.points_touched <= len(set(np.concatenate(near).tolist()))


def test_crop_and_voxel_downsampling():
    pts = np.array([[0.01, 0.01, 0.01], [0.02, 0.03, 0.04], [0.5, 0, 0], [16.0, 0, 0], [0, -15.5, 0]])
    m = InstanceMap()
    r = m.add_scan(pts, np.array([1, 2, 1, 1, 1]), Rigid3.identity())
    assert (r.points_in, r.points_cropped, r.points_new) == (5, 3, 2)
    assert r.new_rows.tolist() == [0, 2]  # the first point of a voxel wins
    assert m.labels.tolist() == [1, 1]
    m2 = InstanceMap(IncrementalConfig(crop_m=None, voxel_size_m=0.01))
    assert m2.add_scan(pts, np.zeros(5, int), Rigid3.identity()).points_new == 5


def test_unlabelled_and_ignored_points_get_no_instance():
    pts = np.concatenate([wall(0, 2, 1.0, seed=5), wall(0, 2, -1.0, seed=6)])
    labels = np.r_[np.full(len(pts) // 2, -1), np.full(len(pts) - len(pts) // 2, 3)]
    m = InstanceMap(IncrementalConfig(ignore_labels=(3,)))
    r = m.add_scan(pts, labels, Rigid3.identity())
    assert r.opened == () and (m.instance_ids == -1).all() and len(m) > 0


@pytest.mark.parametrize("kwargs, match", [
    (dict(points_in_scan=np.zeros((3, 2))), "points_in_scan"),
    (dict(labels=np.zeros(2, int)), "labels"),
    (dict(labels=np.zeros(3)), "labels"),
    (dict(world_from_scan=np.eye(3)), "world_from_scan"),
    (dict(points_in_scan=np.array([[0, 0, np.nan], [0, 0, 0], [1, 1, 1]])), "points_in_scan"),
])
def test_bad_input_names_the_argument(kwargs, match):
    args = dict(points_in_scan=np.zeros((3, 3)), labels=np.zeros(3, int), world_from_scan=Rigid3.identity())
    args.update(kwargs)
    with pytest.raises(ValidationError, match=match):
        InstanceMap().add_scan(**args)


def test_bad_config_and_files(tmp_path):
    with pytest.raises(ValidationError, match="normal_angle_deg"):
        IncrementalConfig(normal_angle_deg=120)
    with pytest.raises(ValidationError, match="radius_m"):
        IncrementalConfig(radius_m=0)
    with pytest.raises(FileNotFoundError):
        InstanceMap.load(tmp_path / "none.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match="bad.npz"):
        InstanceMap.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(FileFormatError, match="not an instance map"):
        InstanceMap.load(tmp_path / "other.npz")


def test_far_points_outside_the_hash_are_refused():
    m = InstanceMap(IncrementalConfig(crop_m=None))
    with pytest.raises(ValidationError, match="origin"):
        m.add_scan(np.array([[0.0, 0, 0], [2e5, 0, 0]]), np.zeros(2, int), Rigid3.identity())
    assert (m.scans, len(m), m.origin) == (0, 0, None)  # a refused scan leaves no trace

import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io.rgbd import RGBDFrame
from crossdomain.pipelines.depthcam.cluster import (DepthCamConfig, cluster_cloud, crf_smooth_segments, evaluate_clusters,
                                            organized_statistical_inliers, voxelize, window_offsets)
from crossdomain.refine.neighbors import knn_graph, statistical_inliers
from crossdomain.synthetic.room import ROOM_CLASSES, RoomConfig, make_room_scene


@pytest.fixture(scope="module")
def room():
    scene = make_room_scene()
    return scene, scene.views[0].cloud()


@pytest.fixture(scope="module")
def noisy_room():
    scene = make_room_scene(RoomConfig(depth_noise_scale=1.0, flying_pixel_fraction=0.01, seed=3))
    return scene, scene.views[0].cloud()


def _ramp_cloud(far_depth=2.0):
    """An organised cloud: a plane at 1 m, a ramp, a plane at ``far_depth`` m, one colour."""
    cam = PinholeCamera(width=80, height=24, fx=60.0, fy=60.0, cx=39.5, cy=11.5)
    cols = np.arange(80)
    z = np.interp(cols, [0, 29, 50, 79], [1.0, 1.0, far_depth, far_depth])
    depth = np.broadcast_to(z, (24, 80)).astype(np.float32).copy()
    frame = RGBDFrame(np.full((24, 80, 3), 150, np.uint8), depth, cam)
    return frame.to_cloud()


def test_touching_boxes_at_different_depths_never_share_a_cluster(room):
    scene, cloud = room
    res = cluster_cloud(cloud)
    inst = cloud.fields["instance"]
    box0, box1 = scene.instance_names.index("box_0"), scene.instance_names.index("box_1")
    for c in np.unique(res.clusters):
        members = inst[res.clusters == c]
        n0, n1 = (members == box0).sum(), (members == box1).sum()
        assert min(n0, n1) <= 0.01 * len(members), f"cluster {c} mixes box_0 ({n0}) and box_1 ({n1})"
    # and each box is made of clusters of its own: at most 10 % of its points sit in clusters it
    # does not dominate (boundary pixels shared with the floor)
    for b in (box0, box1):
        mine = res.clusters[inst == b]
        share = {c: (inst[res.clusters == c] == b).mean() for c in np.unique(mine)}
        assert np.mean([share[c] < 0.5 for c in mine]) < 0.1


def test_the_depth_cut_splits_a_connected_surface():
    cloud = _ramp_cloud()
    near, far = cloud.fields["col"] < 25, cloud.fields["col"] >= 55
    one_seed = dict(seed_spacing_m=50.0, min_segment_voxels=1, crf_iterations=0)
    cut = cluster_cloud(cloud, config=DepthCamConfig(depth_threshold_m=0.3, **one_seed)).clusters
    assert (cut >= 0).all()
    assert len(np.unique(cut[near])) == 1 and len(np.unique(cut[far])) == 1
    assert np.unique(cut[near])[0] != np.unique(cut[far])[0]
    # |depth(p) - depth(seed)| < T: no segment spans more than 2 T in depth
    depth = cloud.xyz[:, 2]
    for c in np.unique(cut):
        d = depth[cut == c]
        assert d.max() - d.min() < 2 * 0.3 + 0.05
    uncut = cluster_cloud(cloud, config=DepthCamConfig(depth_threshold_m=100.0, **one_seed)).clusters
    assert len(np.unique(uncut)) == 1


def test_room_scores_by_majority_vote(room, noisy_room):
    for _, cloud in (room, noisy_room):
        res = cluster_cloud(cloud)
        scores = evaluate_clusters(res.clusters, cloud.fields["labels"], num_classes=len(ROOM_CLASSES),
                                   class_names=ROOM_CLASSES.names, instances=cloud.fields["instance"])
        assert scores["oa"] > 0.97 and scores["mca"] > 0.9 and scores["miou"] > 0.9
        assert 10 <= scores["n_clusters"] <= 120
        assert scores["clustering"]["homogeneity"] > 0.9
        np.testing.assert_array_equal(scores["predicted"] >= 0, res.clusters >= 0)


def test_outliers_are_removed_and_labelled_back(noisy_room):
    scene, cloud = noisy_room
    clean = make_room_scene(RoomConfig(seed=3)).views[0].frame.depth
    flying = np.abs(scene.views[0].frame.depth - clean) > 0.05 * clean
    flying = flying[cloud.fields["row"], cloud.fields["col"]]
    res = cluster_cloud(cloud)
    assert (~res.inliers[flying]).mean() > 0.8          # most flying pixels go
    assert res.inliers[~flying].mean() > 0.97           # and few others
    assert (res.clusters >= 0).all() and (res.voxel_of_point[~res.inliers] == -1).all()
    dropped = cluster_cloud(cloud, config=DepthCamConfig(label_outliers=False))
    np.testing.assert_array_equal(dropped.clusters < 0, ~dropped.inliers)


def test_organized_outlier_removal_equals_knn_on_a_regular_grid():
    rows, cols = np.divmod(np.arange(30 * 40), 40)
    xyz = np.c_[cols * 0.01, rows * 0.01, np.full(rows.size, 2.0)]
    rng = np.random.default_rng(0)
    xyz[:, 2] += rng.normal(0, 0.0005, rows.size)
    bad = rng.choice(rows.size, 12, replace=False)
    xyz[bad, 2] += rng.uniform(0.05, 0.3, 12)
    # on a grid the 8 nearest points of a point are its 3x3 pixel neighbours: both searches agree
    ours = organized_statistical_inliers(xyz, rows, cols, k=9, std_ratio=2.0, window_px=2)
    interior = (rows > 1) & (rows < 28) & (cols > 1) & (cols < 38)
    ref = statistical_inliers(knn_graph(xyz, k=9), std_ratio=2.0)
    assert (ours[interior] == ref[interior]).mean() > 0.99
    assert not ours[bad].any() and not ref[bad].any()


def test_organized_outlier_removal_agrees_with_open3d(noisy_room):
    import open3d as o3d

    _, cloud = noisy_room
    ours = organized_statistical_inliers(cloud.xyz, cloud.fields["row"], cloud.fields["col"], k=9, window_px=2)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.xyz))
    _, kept = pcd.remove_statistical_outlier(nb_neighbors=9, std_ratio=2.0)
    ref = np.zeros(len(cloud), bool)
    ref[np.asarray(kept)] = True
    assert (ours == ref).mean() > 0.98


def test_knn_neighbours_for_unorganised_clouds(room):
    _, cloud = room
    shuffled = cloud[np.random.default_rng(1).permutation(len(cloud))]
    unorganised = PointCloud(shuffled.xyz, {"colors": shuffled.fields["colors"]})
    res = cluster_cloud(unorganised)
    scores = evaluate_clusters(res.clusters, shuffled.fields["labels"], num_classes=len(ROOM_CLASSES))
    assert scores["oa"] > 0.95
    with pytest.raises(ValidationError, match="organized"):
        cluster_cloud(unorganised, config=DepthCamConfig(neighbors="organized"))


def test_clouds_without_colours(room):
    _, cloud = room
    plain = PointCloud(cloud.xyz, {"row": cloud.fields["row"], "col": cloud.fields["col"]})
    res = cluster_cloud(plain)
    scores = evaluate_clusters(res.clusters, cloud.fields["labels"], num_classes=len(ROOM_CLASSES))
    assert scores["oa"] > 0.9 and (res.clusters >= 0).all()


def test_world_frame_cloud_with_camera_pose(room):
    scene, cloud = room
    view = scene.views[0]
    world = PointCloud(view.cam_from_world.inverse().apply(cloud.xyz), dict(cloud.fields))
    res = cluster_cloud(world, cam_from_cloud=view.cam_from_world)
    scores = evaluate_clusters(res.clusters, cloud.fields["labels"], num_classes=len(ROOM_CLASSES))
    assert scores["oa"] > 0.95
    with pytest.raises(ValidationError, match="behind the camera"):
        cluster_cloud(world)  # world z is height: the floor is at z = 0


def test_voxelize_partitions_like_a_sort():
    rng = np.random.default_rng(2)
    xyz = rng.uniform(-1, 1, (5000, 3))
    ids, n = voxelize(xyz, 0.25)
    cells = np.floor((xyz - xyz.min(0)) / 0.25).astype(np.int64)
    _, ref = np.unique(cells, axis=0, return_inverse=True)
    assert n == ref.max() + 1
    # the same partition: one id per cell and one cell per id
    pairs = np.unique(np.c_[ids, ref.ravel()], axis=0)
    assert len(pairs) == n


def test_crf_keeps_thin_structures_of_their_own_colour():
    # a one-voxel-wide line of another colour through a plane survives; a same-coloured one does not
    g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0), [0.0]), -1).reshape(-1, 3)
    graph = knn_graph(g, k=9)
    segments = np.where(g[:, 0] == 10, 1, 0)
    colors = np.where((g[:, 0] == 10)[:, None], [0.9, 0.1, 0.1], [0.2, 0.2, 0.8])
    cfg = DepthCamConfig()
    kw = dict(pairwise_weight=cfg.crf_pairwise_weight, iterations=cfg.crf_iterations,
              unary_smoothing=cfg.crf_unary_smoothing, color_sigma=cfg.color_threshold / 2)
    np.testing.assert_array_equal(crf_smooth_segments(segments, graph, voxel_colors=colors, **kw), segments)
    same = crf_smooth_segments(segments, graph, voxel_colors=np.full((len(g), 3), 0.5), **kw)
    assert (same == 0).all()
    # no colours: one-hot unary; the line survives the default weight and goes under a strong one
    np.testing.assert_array_equal(crf_smooth_segments(segments, graph, **kw), segments)
    assert (crf_smooth_segments(segments, graph, **(kw | {"pairwise_weight": 4.0})) == 0).all()


def test_stages_and_config(tmp_path, room):
    _, cloud = room
    cfg = DepthCamConfig(min_segment_voxels=40)
    res = cluster_cloud(cloud, config=cfg)
    merged = res.voxel_segments["merged"]
    sizes = np.bincount(merged)
    # a segment left smaller than the minimum has no neighbouring segment to join
    from crossdomain.refine.merge import segment_adjacency
    graph = knn_graph(res.voxel_centroids, k=cfg.graph_k)
    pairs = segment_adjacency(merged, graph)
    for s in np.flatnonzero(sizes < 40):
        assert not (pairs == s).any()
    assert len(np.unique(res.voxel_segments["grown"])) >= len(sizes)
    assert set(res.timings) >= {"outlier_removal", "voxel_grid", "growth", "merge", "crf", "total"}
    assert DepthCamConfig.load(cfg.save(tmp_path / "depthcam.json")) == cfg
    assert window_offsets(2).shape == (24, 2)
    with pytest.raises(ValidationError, match="voxel_size_m"):
        DepthCamConfig(voxel_size_m=0.0)
    with pytest.raises(ValidationError, match="neighbors"):
        DepthCamConfig(neighbors="octree")
    with pytest.raises(ValidationError, match="at least sor_k"):
        cluster_cloud(PointCloud(np.ones((3, 3))))
    with pytest.raises(ValidationError, match="PointCloud"):
        cluster_cloud(np.ones((30, 3)))


def test_method_beats_the_one_metre_cube_baseline_on_object_level_scores(room, noisy_room):
    from crossdomain.pipelines.depthcam.cluster import cube_clusters

    for scene, cloud in (room, noisy_room):
        truth, inst = cloud.fields["labels"], cloud.fields["instance"]
        ours = evaluate_clusters(cluster_cloud(cloud).clusters, truth, num_classes=len(ROOM_CLASSES), instances=inst)
        cubes = evaluate_clusters(cube_clusters(cloud.xyz), truth, num_classes=len(ROOM_CLASSES), instances=inst)
        assert ours["ari"] > cubes["ari"] + 0.1, (ours["ari"], cubes["ari"])
        assert ours["completeness"] > cubes["completeness"]
        assert ours["miou"] > cubes["miou"]
        # fewer pieces per object, counted over every object of the room
        assert sum(ours["clusters_per_object"].values()) < sum(cubes["clusters_per_object"].values())


def test_noise_points_score_as_singletons():
    from crossdomain.metrics import clustering_scores

    truth = np.array([0, 0, 0, 1, 1, 1])
    noise = clustering_scores(np.array([0, 0, 0, -1, -1, -1]), truth)
    assert noise["completeness"] < 0.7 and noise["homogeneity"] == pytest.approx(1.0)
    assert clustering_scores(np.array([0, 0, 0, -1, -1, -1]), truth, noise="cluster")["ari"] == pytest.approx(1.0)
    dropped = clustering_scores(np.array([0, 0, 0, -1, -1, -1]), truth, noise="drop")
    assert dropped["ari"] == pytest.approx(1.0)


def test_occlusion_completion_fills_dropouts_and_shadows_without_joining_objects():
    from crossdomain.pipelines.depthcam.cluster import complete_depth

    depth = np.full((40, 60), 2.0, np.float32)
    depth[:, 30:] = 3.5                                  # a near object (left) before a wall (right)
    truth = depth.copy()
    depth[10:14, 5:9] = 0                                # a dropout inside the near surface
    depth[20:26, 28:33] = 0                              # the sensor's shadow at the depth jump
    depth[0:5, 40:45] = 0                                # touches the border: not a gap
    color = np.full((40, 60, 3), 120, np.uint8)
    out, col, filled = complete_depth(depth, color, max_hole_px=100, max_depth_step_m=0.1)
    assert filled[10:14, 5:9].all() and np.abs(out[10:14, 5:9] - 2.0).max() < 1e-5
    assert filled[20:26, 28:33].all() and np.allclose(out[20:26, 28:33], 3.5)   # the wall continues behind
    assert not filled[0:5, 40:45].any() and (out[0:5, 40:45] == 0).all()
    np.testing.assert_array_equal(out[~filled], depth[~filled])
    assert col.shape == color.shape and np.abs(col[filled].astype(int) - 120).max() <= 3
    assert np.abs(out[filled] - truth[filled]).max() < 1.6  # nothing outside the two depths
    nothing, _, none = complete_depth(depth, max_hole_px=0)
    assert not none.any() and np.array_equal(nothing, depth)


def test_cluster_frame_completes_and_self_supervised_costs_run(room):
    from crossdomain.pipelines.depthcam.cluster import cluster_frame, cube_clusters

    scene, _ = room
    view = scene.views[0]
    frame = view.frame
    holey = type(frame)(frame.color, frame.depth.copy(), frame.camera)
    holey.depth[40:46, 60:66] = 0
    cloud, res = cluster_frame(holey)
    assert int(cloud.fields["completed"].sum()) == 36 and len(cloud) == int((frame.depth > 0).sum())
    inst = view.instances[cloud.fields["row"], cloud.fields["col"]]
    truth = view.labels[cloud.fields["row"], cloud.fields["col"]]
    cfg = DepthCamConfig(edge_cost="self_supervised")
    learnt = cluster_cloud(cloud, config=cfg)
    assert learnt.edge_model is not None and res.edge_model is None
    s = evaluate_clusters(learnt.clusters, truth, num_classes=len(ROOM_CLASSES), instances=inst)
    base = evaluate_clusters(cube_clusters(cloud.xyz), truth, num_classes=len(ROOM_CLASSES), instances=inst)
    assert s["ari"] > base["ari"] + 0.1 and s["miou"] > 0.9
    again = cluster_cloud(cloud, config=cfg, edge_model=learnt.edge_model)
    np.testing.assert_array_equal(again.clusters, learnt.clusters)

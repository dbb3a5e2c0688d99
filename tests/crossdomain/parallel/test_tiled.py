"""Out-of-core tiles: the votes of the in-memory run bit for bit, resumable, in bounded memory."""

import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.parallel.tiled import merged_zbuffer, result_chunks, transfer_tiled
from crossdomain.parallel.tiles import TileSet, tile_las, tile_points
from crossdomain.pipelines.bridge.demo import small_demo_config
from crossdomain.synthetic.bridge import make_bridge_scene
from crossdomain.transfer.labels import PrecomputedSegmentations, TransferConfig, transfer_labels


@pytest.fixture(scope="module")
def scene():
    return make_bridge_scene(small_demo_config().scene)


def _segmentations(scene, confidence=False):
    from crossdomain.core.segmentation import Segmentation

    rng = np.random.default_rng(3)
    return PrecomputedSegmentations(scene.class_map, {
        v.name: Segmentation(labels=v.mask.astype(np.int32),
                             confidence=rng.uniform(0.3, 1.0, v.mask.shape).astype(np.float32) if confidence else None)
        for v in scene.views})


def _tiled(scene, tmp_path, seg, config, normals, tile_size_m=3.0, **kw):
    ts = tile_points(scene.cloud.xyz, tmp_path / "tiles", tile_size_m=tile_size_m, normals=normals, chunk_points=7000)
    reports = transfer_tiled(ts, scene.views, seg, None, work=tmp_path / "work", config=config, progress=False, **kw)
    return ts, np.concatenate(list(result_chunks(ts, tmp_path / "work"))), reports


@pytest.mark.parametrize("config, with_normals, scheduler", [
    (TransferConfig(), True, "sync"),                                   # coverage rule + slope allowance
    (TransferConfig(), False, "threads"),                                # coverage rule without normals
    (TransferConfig(radius_px=2), False, "sync"),                        # fixed splat radius
    (TransferConfig(weighting="confidence", min_votes=2), True, "threads"),
])
def test_tiled_votes_equal_the_in_memory_run_bit_for_bit(scene, tmp_path, config, with_normals, scheduler):
    seg = _segmentations(scene, confidence=config.weighting == "confidence")
    cloud = scene.cloud.copy()
    normals = cloud.fields["normals"] if with_normals else None
    if not with_normals:
        del cloud.fields["normals"]
    ref = transfer_labels(cloud, scene.views, seg, config=config, progress=False)
    ts, res, reports = _tiled(scene, tmp_path, seg, config, normals, scheduler=scheduler, workers=2, batch_size=4)
    assert len(ts.tiles) > 50          # many tiles, and points hidden by points of other tiles
    for name in ("labels", "confidence", "votes", "views"):
        assert np.array_equal(res[name], ref.cloud.fields[name]), name
    assert [r.describe() for r in reports] == [r.describe() for r in ref.views]


def test_the_merged_zbuffer_is_the_zbuffer_of_the_whole_cloud(scene, tmp_path):
    from crossdomain.geometry import zbuffer

    ts = tile_points(scene.cloud.xyz, tmp_path / "tiles", tile_size_m=2.0)
    view = scene.views[0]
    for radius in (0, 3):
        whole = zbuffer(view.camera, view.cam_from_world, scene.cloud.xyz, radius_px=radius)
        merged = merged_zbuffer(view.camera, view.cam_from_world, ts, ts.tiles, radius_px=radius)
        assert np.array_equal(merged.index, whole.index) and np.array_equal(merged.depth, whole.depth)


def test_tiles_partition_the_cloud_and_las_tiles_match_the_file(scene, tmp_path):
    from crossdomain.io import read_cloud, write_cloud

    write_cloud(scene.cloud, tmp_path / "c.laz")
    ts = tile_las(tmp_path / "c.laz", tmp_path / "tiles", tile_size_m=5.0, chunk_points=10_000)
    xyz = read_cloud(tmp_path / "c.laz").xyz
    rows = np.concatenate([ts.index(t) for t in ts.tiles])
    assert np.array_equal(np.sort(rows), np.arange(len(xyz)))
    for t in ts.tiles:
        pts = ts.xyz(t)
        assert np.array_equal(pts, xyz[ts.index(t)])
        assert (pts.min(axis=0) == t.lower).all() and (pts.max(axis=0) == t.upper).all()
        assert t.chunk_starts[-1] == t.count and ts.has_normals
    again = tile_las(tmp_path / "c.laz", tmp_path / "tiles", tile_size_m=5.0, chunk_points=10_000)
    assert again == TileSet.load(tmp_path / "tiles") == ts          # reused, not redone


def test_resumes_from_any_state_of_the_work_folder(scene, tmp_path):
    seg = _segmentations(scene)
    _, full, _ = _tiled(scene, tmp_path / "a", seg, TransferConfig(), None, batch_size=2)
    # a run that did two batches, then was killed after merging a few tiles of the third
    b = tmp_path / "b"
    ts = tile_points(scene.cloud.xyz, b / "tiles", tile_size_m=3.0, chunk_points=7000)
    transfer_tiled(ts, scene.views[:4], seg, None, work=b / "w4", batch_size=2, progress=False)
    with pytest.raises(ValidationError, match="views differ"):
        transfer_tiled(ts, scene.views, seg, None, work=b / "w4", batch_size=2, progress=False)
    from crossdomain.parallel import tiled

    calls = []
    real = tiled._merge_task

    def dying(*args):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(args)
        return real(*args)
    tiled._merge_task = dying
    try:
        with pytest.raises(KeyboardInterrupt):
            transfer_tiled(ts, scene.views, seg, None, work=b / "w", batch_size=4, progress=False)
    finally:
        tiled._merge_task = real
    # as a kill -9 may leave it: a view of the batch half written (votes of another run in a tile
    # file, no report.json): recomputed, not trusted
    import json

    half = b / "w" / "views" / f"{1:06d}"
    voted = json.loads((half / "report.json").read_text())["tiles"]
    (half / "report.json").unlink()
    by_batch = {n for k in (0, 2, 3) for n in json.loads((half.parent / f"{k:06d}" / "report.json").read_text())["tiles"]}
    other = next(t for t in ts.tiles if t.name in by_batch and t.name not in voted)   # merged, without view 1
    np.savez(half / f"{other.name}.npz", rows=np.arange(other.count), labels=np.zeros(other.count, np.int32),
             weights=np.ones(other.count, np.float32))
    transfer_tiled(ts, scene.views, seg, None, work=b / "w", batch_size=4, progress=False)
    res = np.concatenate(list(result_chunks(ts, b / "w")))
    assert np.array_equal(res, full)
    # killed after writing state.json, before deleting the merged views' folders: deleted on resume
    stale = b / "w" / "views" / f"{0:06d}"
    stale.mkdir(parents=True)
    transfer_tiled(ts, scene.views, seg, None, work=b / "w", batch_size=4, progress=False)
    assert not stale.exists() and np.array_equal(np.concatenate(list(result_chunks(ts, b / "w"))), full)


@pytest.mark.parametrize("tile_size_m, halo_m", [(4.0, None), (8.0, 0.05)])   # 0.05 m: far too small, grown
def test_tiled_refinement_gives_the_untiled_stages_regions_and_features(scene, tmp_path, tile_size_m, halo_m):
    import warnings

    from crossdomain.parallel.tiled_refine import refine_tiled
    from crossdomain.pipelines.bridge.workflow import refine_labels

    seg = _segmentations(scene)
    ref = transfer_labels(scene.cloud, scene.views, seg, progress=False)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        untiled = refine_labels(ref.cloud, scene.class_map)
        ts, _, _ = _tiled(scene, tmp_path, seg, TransferConfig(), scene.cloud.fields["normals"], tile_size_m=tile_size_m)
        first = len(said)
        info = refine_tiled(ts, tmp_path / "work", scene.class_map, halo_m=halo_m, progress=False)
    # the filter's quantiles and class shares are streamed over the tiles: the same rules skip the same classes
    assert [str(w.message) for w in said[first:]] == [str(w.message) for w in said[:first]] == info["warnings"]
    assert any("more than max_class_share" in m for m in info["warnings"])
    got = np.concatenate(list(result_chunks(ts, tmp_path / "work", "refined")))
    for stage in ("outlier_removal", "region_growing", "filtered"):
        assert np.array_equal(got[stage], untiled.stages[stage]), stage
    assert np.array_equal(got["region"], untiled.regions) and info["regions"] == untiled.regions.max() + 1
    assert info["halo_m"] > (halo_m or 0) and (got["region_growing"] != got["outlier_removal"]).sum() > 100
    for tile in ts.tiles:   # the features of every tile's own points are the whole cloud's, bit for bit
        with np.load(tmp_path / "work" / "refine" / f"{tile.name}.npz") as part:
            for name in ("surface_variation", "verticality"):
                assert np.array_equal(part[f"feature_{name}"], untiled.features[name][ts.index(tile)]), name


@pytest.mark.filterwarnings("ignore::crossdomain.refine.filters.FilterRuleWarning")
@pytest.mark.parametrize("step_m", [0.01, 0.05])
def test_tiled_refinement_on_rounded_coordinates_gives_the_untiled_labels(scene, tmp_path, step_m):
    """A LAS scale of 1 cm (or 5 cm) puts many neighbours at equal distances: a tile lists the
    whole cloud's neighbours (ties by input row in both), so every stage's labels are the same."""
    import types

    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.parallel.tiled_refine import refine_tiled
    from crossdomain.pipelines.bridge import refine_labels

    xyz = np.round(scene.cloud.xyz / step_m) * step_m
    rounded = types.SimpleNamespace(cloud=PointCloud(xyz, dict(scene.cloud.fields)), views=scene.views,
                                    class_map=scene.class_map)
    seg = _segmentations(scene)
    ref = transfer_labels(rounded.cloud, scene.views, seg, progress=False)
    untiled = refine_labels(ref.cloud, scene.class_map)
    ts, _, _ = _tiled(rounded, tmp_path, seg, TransferConfig(), scene.cloud.fields["normals"], tile_size_m=4.0)
    refine_tiled(ts, tmp_path / "work", scene.class_map, progress=False)
    got = np.concatenate(list(result_chunks(ts, tmp_path / "work", "refined")))
    for stage in ("outlier_removal", "region_growing", "filtered"):
        assert np.array_equal(got[stage], untiled.stages[stage]), (stage, int((got[stage] != untiled.stages[stage]).sum()))
    assert np.array_equal(got["region"], untiled.regions)


def test_a_real_lidar_scan_tiled_gives_the_untiled_labels_and_refinement(real_data, tmp_path):
    """KITTI object 000008 (scan lines, 17k points in the camera's view), a mask painted from its 2D boxes."""
    import json
    import warnings

    from crossdomain.core import PointCloud, Rigid3
    from crossdomain.core.classmap import ClassMap
    from crossdomain.geometry.convert import camera_from_projection
    from crossdomain.io.cameras import RigView
    from crossdomain.parallel.tiled_refine import refine_tiled
    from crossdomain.pipelines.bridge.workflow import refine_labels

    folder = real_data / "kitti_object_000008"
    info = json.loads((folder / "000008_info.json").read_text())["data_list"][0]
    velo = np.fromfile(folder / "000008.bin", dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
    cam2 = info["images"]["CAM2"]
    camera, cam2_from_rect = camera_from_projection(cam2["cam2img"], width=cam2["width"], height=cam2["height"])
    pose = cam2_from_rect @ Rigid3.from_matrix(info["images"]["R0_rect"]) @ Rigid3.from_matrix(
        info["lidar_points"]["Tr_velo_to_cam"])
    mask = np.zeros((camera.height, camera.width), np.int32)
    for inst in sorted([i for i in info["instances"] if i["bbox_label_3d"] >= 0], key=lambda i: -i["depth"]):
        x0, y0, x1, y1 = (int(np.floor(v + 0.5)) for v in inst["bbox"])
        mask[max(y0, 0):y1 + 1, max(x0, 0):x1 + 1] = inst["bbox_label"] + 1
    classes = ClassMap(("background", "pedestrian", "cyclist", "car"))
    view = RigView("000008.png", camera, pose)
    seg = PrecomputedSegmentations(classes, {view.name: mask})
    ref = transfer_labels(PointCloud(velo), [view], seg, progress=False)
    ts = tile_points(velo, tmp_path / "tiles", tile_size_m=10.0, chunk_points=5000)
    transfer_tiled(ts, [view], seg, None, work=tmp_path / "work", progress=False)
    got = np.concatenate(list(result_chunks(ts, tmp_path / "work")))
    assert np.array_equal(got["labels"], ref.cloud.fields["labels"]) and (got["labels"] == 3).sum() > 1000
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        untiled = refine_labels(ref.cloud, classes)
        refine_tiled(ts, tmp_path / "work", classes, progress=False)
    refined = np.concatenate(list(result_chunks(ts, tmp_path / "work", "refined")))
    assert np.array_equal(refined["labels"], untiled.labels) and np.array_equal(refined["region"], untiled.regions)

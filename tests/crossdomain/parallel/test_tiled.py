"""Out-of-core tiles: the votes of the in-memory run bit for bit, resumable, in bounded memory."""

import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.parallel.tiled import merged_zbuffer, result_chunks, transfer_tiled
from crossdomain.parallel.tiles import TileSet, tile_las, tile_points
from crossdomain.pipelines.demo import small_demo_config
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
    transfer_tiled(ts, scene.views, seg, None, work=b / "w", batch_size=4, progress=False)
    res = np.concatenate(list(result_chunks(ts, b / "w")))
    assert np.array_equal(res, full)


@pytest.mark.parametrize("tile_size_m, halo_m", [(4.0, None), (8.0, 0.05)])   # 0.05 m: far too small, grown
def test_tiled_refinement_gives_the_untiled_stages_regions_and_features(scene, tmp_path, tile_size_m, halo_m):
    import warnings

    from crossdomain.parallel.tiled_refine import refine_tiled
    from crossdomain.pipelines.bridge import refine_labels

    seg = _segmentations(scene)
    ref = transfer_labels(scene.cloud, scene.views, seg, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        untiled = refine_labels(ref.cloud, scene.class_map)
        ts, _, _ = _tiled(scene, tmp_path, seg, TransferConfig(), scene.cloud.fields["normals"], tile_size_m=tile_size_m)
        info = refine_tiled(ts, tmp_path / "work", scene.class_map, halo_m=halo_m, progress=False)
    got = np.concatenate(list(result_chunks(ts, tmp_path / "work", "refined")))
    for stage in ("outlier_removal", "region_growing", "filtered"):
        assert np.array_equal(got[stage], untiled.stages[stage]), stage
    assert np.array_equal(got["region"], untiled.regions) and info["regions"] == untiled.regions.max() + 1
    assert info["halo_m"] > (halo_m or 0) and (got["region_growing"] != got["outlier_removal"]).sum() > 100
    for tile in ts.tiles:   # the features of every tile's own points are the whole cloud's, bit for bit
        with np.load(tmp_path / "work" / "refine" / f"{tile.name}.npz") as part:
            for name in ("surface_variation", "verticality"):
                assert np.array_equal(part[f"feature_{name}"], untiled.features[name][ts.index(tile)]), name

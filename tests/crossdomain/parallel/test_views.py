"""Views over Dask tasks: the same table as one process, whatever the scheduler; checkpoints resume."""

import numpy as np
import pytest

from crossdomain.core.errors import ValidationError
from crossdomain.parallel.views import SegmenterSpec, transfer_votes_parallel
from crossdomain.pipelines.bridge.demo import small_demo_config
from crossdomain.synthetic.bridge import make_bridge_scene
from crossdomain.transfer.labels import PrecomputedSegmentations, TransferConfig, transfer_labels


@pytest.fixture(scope="module")
def scene():
    return make_bridge_scene(small_demo_config().scene)


@pytest.fixture(scope="module")
def reference(scene):
    seg = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    return transfer_labels(scene.cloud, scene.views, seg, progress=False).table


def _run(scene, views, seg, images, **kw):
    return transfer_votes_parallel(None, scene.cloud.xyz, views, seg, images, normals=scene.cloud.fields["normals"], **kw)


def _noisy(scene):
    """Segmentations with non-integer confidences, so that summation order would show in the bits."""
    from crossdomain.core.segmentation import Segmentation

    rng = np.random.default_rng(3)
    return PrecomputedSegmentations(scene.class_map, {
        v.name: Segmentation(labels=v.mask.astype(np.int32),
                             confidence=rng.uniform(0.3, 1.0, v.mask.shape).astype(np.float32))
        for v in scene.views})


@pytest.mark.parametrize("scheduler, batch", [("sync", 1), ("threads", 4), ("threads", 100)])
def test_threads_and_sync_give_the_single_process_table_bit_for_bit(scene, reference, scheduler, batch):
    seg = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    table, reports = _run(scene, scene.views, seg, None, scheduler=scheduler,
                                             workers=2, batch_size=batch, progress=False)
    np.testing.assert_array_equal(table.votes, reference.votes)
    np.testing.assert_array_equal(table.views, reference.views)
    np.testing.assert_array_equal(table.voters, reference.voters)
    assert table.view_fingerprints == reference.view_fingerprints
    assert table.views_done == [v.name for v in scene.views] and len(reports) == len(scene.views)


def test_confidence_weights_are_summed_in_view_order(scene):
    cfg = TransferConfig(weighting="confidence")
    seg = _noisy(scene)
    ref = transfer_labels(scene.cloud, scene.views, seg, config=cfg, progress=False).table
    table, _ = _run(scene, scene.views, seg, None, config=cfg,
                                       scheduler="threads", workers=2, batch_size=3, progress=False)
    assert np.array_equal(table.votes, ref.votes)   # bitwise, not allclose


def _threads_of_this_worker(_):
    from crossdomain._threads import kernel_threads

    return kernel_threads()


def test_local_cluster_workers_share_the_cores_and_a_thread_pool_pins_its_tasks():
    from crossdomain._threads import available_cores, kernel_threads
    from crossdomain.parallel.views import _runner
    from crossdomain.parallel.workers import share

    cores = available_cores()
    with _runner("local", 2) as run:
        assert run([(0,), (1,)], fn=_threads_of_this_worker) == [share(cores, 2)] * 2
    unpinned = kernel_threads()
    with _runner("threads", 2) as run:
        assert run([(0,), (1,)], fn=_threads_of_this_worker) == [min(unpinned, share(cores, 2))] * 2
    assert kernel_threads() == unpinned


def test_a_local_cluster_gives_the_same_table(scene, reference):
    pytest.importorskip("distributed")
    seg = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    table, _ = _run(scene, scene.views, seg, None, scheduler="local", workers=2,
                                       batch_size=3, progress=False)
    np.testing.assert_array_equal(table.votes, reference.votes)


def test_checkpoint_resumes_after_the_last_batch_and_refuses_other_inputs(scene, reference, tmp_path):
    seg = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    ck = tmp_path / "ck"
    # a run that stopped after its first two batches of two views
    _run(scene, scene.views[:4], seg, None, batch_size=2, checkpoint=ck,
                            progress=False)
    with pytest.raises(ValidationError, match="views differ"):
        _run(scene, scene.views, seg, None, batch_size=2, checkpoint=ck,
                                progress=False)
    ck2 = tmp_path / "ck2"
    _run(scene, scene.views, seg, None, batch_size=2, checkpoint=ck2,
                            progress=False)
    saved = (ck2 / "votes.npz").read_bytes()
    # restarting a finished run computes nothing and keeps the table
    table, reports = _run(scene, scene.views, seg, None, batch_size=2,
                                             checkpoint=ck2, progress=False)
    assert reports == [] and (ck2 / "votes.npz").read_bytes() == saved
    np.testing.assert_array_equal(table.votes, reference.votes)
    moved = scene.cloud.xyz[::-1].copy()
    with pytest.raises(ValidationError, match="cloud"):
        transfer_votes_parallel(None, moved, scene.views, seg, None, checkpoint=ck2, progress=False)


def test_bad_scheduler_and_batch_size_are_named(scene):
    seg = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    with pytest.raises(ValidationError, match="--scheduler"):
        _run(scene, scene.views, seg, None, scheduler="mpi", progress=False)
    with pytest.raises(ValidationError, match="batch_size"):
        _run(scene, scene.views, seg, None, batch_size=0, progress=False)


def test_segmenter_spec_is_built_once_per_process(tmp_path):
    from crossdomain.io import write_mask

    (tmp_path / "m").mkdir()
    write_mask(tmp_path / "m" / "a.png", np.zeros((2, 2), np.int32))
    spec = SegmenterSpec(f"masks:{tmp_path / 'm'}", class_names=("background", "x"))
    assert spec.build() is spec.build() and spec.build().class_map.names == ("background", "x")


@pytest.mark.parametrize("visibility", ["tracks", "both"])
def test_observations_travel_with_the_tasks(scene, visibility):
    from crossdomain.core.observations import Observations

    rng = np.random.default_rng(5)
    names = [v.name for v in scene.views]
    lists = [list(np.flatnonzero(rng.random(len(names)) < 0.3)) for _ in range(len(scene.cloud))]
    obs = Observations.from_lists(names, lists, kind="tracks")
    seg = PrecomputedSegmentations(scene.class_map, {v.name: v.mask for v in scene.views})
    cfg = TransferConfig(visibility=visibility)
    ref = transfer_labels(scene.cloud, scene.views, seg, config=cfg, observations=obs, progress=False).table
    table, _ = transfer_votes_parallel(None, scene.cloud.xyz, scene.views, seg, None, config=cfg, observations=obs,
                                       normals=scene.cloud.fields["normals"], scheduler="threads", workers=2,
                                       batch_size=4, progress=False)
    assert np.array_equal(table.votes, ref.votes) and np.array_equal(table.views, ref.views)

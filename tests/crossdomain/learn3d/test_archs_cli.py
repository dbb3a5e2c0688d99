"""Every ``--arch`` learns through the CLI: a height task from geometry, and paint stripes that only
``--features intensity`` can see; ``predict3d`` refuses a cloud without the model's features."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.cli.main import main  # noqa: E402
from crossdomain.core.pointcloud import PointCloud  # noqa: E402
from crossdomain.io import read_cloud, write_cloud  # noqa: E402
from crossdomain.learn3d.weights import load_model  # noqa: E402
from crossdomain.metrics import segmentation_scores  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")
ARCHS = ["dgpointnet", "pointnet", "pointnet2", "dgcnn", "contextual"]
TINY = ["--width", "0.125", "--k", "8", "--points", "64", "--block-size", "4", "--batch-size", "4", "--lr", "0.01",
        "--no-progress"]


def height_cloud(seed: int, n: int = 1200) -> PointCloud:
    """Random points in a 10 x 10 x 2 m box, class 1 above 1 m."""
    rng = np.random.default_rng(seed)
    xyz = rng.uniform([0, 0, 0], [10, 10, 2], (n, 3))
    return PointCloud(xyz, {"labels": (xyz[:, 2] > 1.0).astype(np.int32)})


def stripe_road(seed: int, n: int = 1500, side_m: float = 10.0) -> PointCloud:
    """A flat road (random samples) with four paint stripes 0.5 m wide at random offsets, bright on
    a 0-255 intensity scale; labels 1 on paint. Geometry says nothing about where the paint is."""
    rng = np.random.default_rng(seed)
    xyz = np.c_[rng.uniform(0, side_m, (n, 2)), rng.normal(0, 0.01, n)]
    offsets = rng.uniform(0, side_m, 4)
    paint = (np.abs(xyz[:, :1] - offsets[None]) < 0.25).any(axis=1)
    intensity = np.clip(np.where(paint, rng.normal(160, 20, n), rng.normal(55, 20, n)), 0, 255)
    return PointCloud(xyz, {"labels": paint.astype(np.int32), "intensity": intensity.astype(np.float32)})


def _train_and_score(d, name, train, test, extra, capsys, steps=60):
    write_cloud(train, d / f"{name}_train.ply")
    write_cloud(test, d / f"{name}_test.ply")
    assert main(["train3d", str(d / f"{name}_train.ply"), "--out", str(d / f"{name}.pt"), "--epochs", "1",
                 "--steps-per-epoch", str(steps), *TINY, *extra]) == 0, capsys.readouterr().err
    assert main(["predict3d", str(d / f"{name}_test.ply"), "--model", str(d / f"{name}.pt"), "--out",
                 str(d / f"{name}_out.ply"), "--no-progress"]) == 0, capsys.readouterr().err
    out = read_cloud(d / f"{name}_out.ply")
    scores = segmentation_scores(out.fields["labels"].astype(np.int64), test.fields["labels"].astype(np.int64),
                                 num_classes=2)
    return scores["per_class"]["1"]["iou"]


@pytest.mark.parametrize("arch", ARCHS)
def test_each_arch_learns_the_height_task_and_records_its_name(arch, tmp_path, capsys):
    iou = _train_and_score(tmp_path, arch, height_cloud(0), height_cloud(1), ["--arch", arch], capsys)
    assert iou >= 0.8, (arch, iou)
    net, info = load_model(tmp_path / f"{arch}.pt")
    assert info.arch == arch and info.features == () and net.config.in_channels == 4
    assert type(net).__name__ == {"dgpointnet": "DGPointNet", "pointnet": "PointNetSeg", "pointnet2": "PointNet2Seg",
                                  "dgcnn": "DGCNNSeg", "contextual": "ContextualNet"}[arch]


@pytest.mark.parametrize("arch", ["dgpointnet", "contextual"])
def test_paint_stripes_need_the_intensity_feature(arch, tmp_path, capsys):
    blind = _train_and_score(tmp_path, "blind", stripe_road(0), stripe_road(1), ["--arch", arch], capsys, steps=100)
    seeing = _train_and_score(tmp_path, "seeing", stripe_road(0), stripe_road(1),
                              ["--arch", arch, "--features", "intensity"], capsys, steps=100)
    assert blind < 0.4 and seeing >= 0.8, (blind, seeing)
    _, info = load_model(tmp_path / "seeing.pt")
    assert [(f.name, f.channels) for f in info.features] == [("intensity", 1)] and info.net.in_channels == 5

    # the same road on a 16-bit scale reads the same: labels unchanged
    road = stripe_road(1)
    road16 = PointCloud(road.xyz, {"intensity": road.fields["intensity"] * 257.0})
    write_cloud(road16, tmp_path / "road16.ply")
    assert main(["predict3d", str(tmp_path / "road16.ply"), "--model", str(tmp_path / "seeing.pt"), "--out",
                 str(tmp_path / "out16.ply"), "--no-progress"]) == 0
    same = read_cloud(tmp_path / "out16.ply").fields["labels"]
    assert (same == read_cloud(tmp_path / "seeing_out.ply").fields["labels"]).mean() > 0.99


def test_predict3d_refuses_a_cloud_without_the_models_features(tmp_path, capsys):
    write_cloud(stripe_road(0, n=300), tmp_path / "train.ply")
    assert main(["train3d", str(tmp_path / "train.ply"), "--out", str(tmp_path / "m.pt"), "--epochs", "1",
                 "--steps-per-epoch", "1", *TINY, "--features", "intensity", "--arch", "pointnet"]) == 0
    write_cloud(PointCloud(np.random.default_rng(0).uniform(0, 5, (200, 3))), tmp_path / "bare.ply")
    capsys.readouterr()
    code = main(["predict3d", str(tmp_path / "bare.ply"), "--model", str(tmp_path / "m.pt"), "--out",
                 str(tmp_path / "o.ply"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "reads the field 'intensity'" in err and "--features intensity" in err and "bare.ply" in err
    assert not (tmp_path / "o.ply").exists()
    code = main(["train3d", str(tmp_path / "train.ply"), "--out", str(tmp_path / "n.pt"), "--features", "colors"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "no field 'colors'" in err and len(err.splitlines()) == 1

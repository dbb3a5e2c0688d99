"""Bagging without replacement: disjoint random cells per member, members that differ, an average
that is the prediction, one file that round-trips and that predict3d / PointLabeller use as is."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.cli.main import main  # noqa: E402
from crossdomain.core.pointcloud import PointCloud  # noqa: E402
from crossdomain.io import read_cloud, write_cloud  # noqa: E402
from crossdomain.learn3d.blocks import LabelledCloud  # noqa: E402
from crossdomain.learn3d.ensemble import Ensemble, member_clouds, member_of_points  # noqa: E402
from crossdomain.learn3d.predict import PointLabeller, predict_labels  # noqa: E402
from crossdomain.learn3d.weights import load_model  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def road(seed: int, n: int = 1500) -> PointCloud:
    rng = np.random.default_rng(seed)
    xyz = np.c_[rng.uniform(0, 12, (n, 2)), rng.normal(0, 0.01, n)]
    paint = (np.abs(xyz[:, :1] - rng.uniform(0, 12, 3)[None]) < 0.3).any(axis=1)
    intensity = np.clip(np.where(paint, rng.normal(0.65, 0.08, n), rng.normal(0.2, 0.08, n)), 0, 1)
    return PointCloud(xyz, {"labels": paint.astype(np.int32), "intensity": intensity.astype(np.float32)})


def test_members_get_disjoint_random_cells_covering_every_label():
    xyz = np.random.default_rng(0).uniform(0, 40, (5000, 3))
    member = member_of_points(xyz, cell_m=4.0, members=3, seed=0)
    cells = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / 4.0).astype(int)   # the grid of the cloud's corner
    for c in np.unique(cells, axis=0):   # a cell belongs to one member
        assert len(set(member[(cells == c).all(axis=1)].tolist())) == 1
    counts = np.bincount([member[(cells == c).all(axis=1)][0] for c in np.unique(cells, axis=0)])
    assert counts.tolist() == [34, 33, 33]   # 100 cells dealt in turn
    assert not np.array_equal(member, member_of_points(xyz, cell_m=4.0, members=3, seed=1))   # random per seed

    labels = np.random.default_rng(1).integers(-1, 2, 5000)
    lc = LabelledCloud("c", xyz, labels, np.ones(5000, np.float32))
    parts = [member_clouds([lc], m, members=3, cell_m=4.0, seed=0)[0].labels for m in range(3)]
    labelled = np.stack([p >= 0 for p in parts])
    assert (labelled.sum(axis=0) <= 1).all()                                   # no labelled point twice
    assert np.array_equal(np.where(labelled.any(axis=0), np.max(parts, axis=0), -1), labels)  # none lost


def test_ensemble_of_3_through_the_cli(tmp_path, capsys):
    write_cloud(road(0), tmp_path / "train.ply")
    write_cloud(road(1), tmp_path / "test.ply")
    code = main(["train3d", str(tmp_path / "train.ply"), "--out", str(tmp_path / "ens.pt"), "--ensemble", "3",
                 "--arch", "dgcnn", "--features", "intensity", "--epochs", "1", "--steps-per-epoch", "6",
                 "--width", "0.125", "--k", "8", "--points", "64", "--block-size", "4", "--batch-size", "4",
                 "--lr", "0.01", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0 and "member 3/3" in out and "3 members" in out, out
    members = [load_model(tmp_path / f"ens.member{m}.pt")[0] for m in (1, 2, 3)]
    net, info = load_model(tmp_path / "ens.pt")
    assert isinstance(net, Ensemble) and len(net.members) == 3 and info.arch == "dgcnn"
    assert info.meta["ensemble"] == 3
    for m, mine in zip(net.members, members):   # the file holds each member's parameters
        assert all(torch.equal(a, b) for a, b in zip(m.state_dict().values(), mine.state_dict().values()))
    w = [m.classifier.weight for m in members]
    assert not torch.equal(w[0], w[1]) and not torch.equal(w[1], w[2])          # members differ

    x = torch.cat([torch.rand(2, 64, 4) * torch.tensor([4.0, 4.0, 0.05, 1.0]), torch.rand(2, 64, 1)], dim=-1)
    with torch.no_grad():
        mean = sum(torch.softmax(m(x), -1) for m in members) / 3
        assert torch.allclose(torch.softmax(net(x), -1), mean, atol=1e-6)   # the prediction is the average

    test = read_cloud(tmp_path / "test.ply")
    labeller = PointLabeller(tmp_path / "ens.pt", crop_m=None, voxel_m=None)  # the whole cloud, as predict3d
    by_labeller = labeller.predict(test)
    feats = test.fields["intensity"][:, None].astype(np.float32)
    assert np.array_equal(by_labeller.labels, predict_labels(test.xyz, net, blocks=info.blocks, features=feats).labels)
    with pytest.raises(ValueError, match=r"reads the fields \['intensity'\]; pass a PointCloud"):
        labeller(test.xyz)
    assert main(["predict3d", str(tmp_path / "test.ply"), "--model", str(tmp_path / "ens.pt"), "--out",
                 str(tmp_path / "out.ply"), "--no-progress"]) == 0
    assert np.array_equal(read_cloud(tmp_path / "out.ply").fields["labels"], by_labeller.labels)

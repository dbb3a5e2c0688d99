"""``crossdomain train3d`` / ``predict3d``: a tiny learnable task end to end, and bad weights files."""

from __future__ import annotations

import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.cli.main import main  # noqa: E402
from crossdomain.core.pointcloud import PointCloud  # noqa: E402
from crossdomain.io import read_cloud, write_cloud  # noqa: E402
from crossdomain.metrics import segmentation_scores  # noqa: E402


def height_scene(seed: int, n: int = 3000) -> PointCloud:
    """Ground (class 0, z ~ 0) and walls and box tops between 0.8 and 3 m (class 1), sampled at
    random, with 10 % of the points unlabelled and confidences in 0.5..1."""
    rng = np.random.default_rng(seed)
    n_ground = n // 2
    ground = np.c_[rng.uniform(0, 24, (n_ground, 2)), rng.normal(0, 0.03, n_ground)]
    parts = []
    for _ in range(6):
        x0, y0 = rng.uniform(2, 20, 2)
        m = (n - n_ground) // 6
        along = rng.uniform(0, 4, m)
        z = rng.uniform(0.8, 3.0, m)
        wall = np.c_[x0 + along, np.full(m, y0) + rng.normal(0, 0.01, m), z] if rng.random() < 0.5 else \
            np.c_[np.full(m, x0) + rng.normal(0, 0.01, m), y0 + along, z]
        parts.append(wall)
    objects = np.concatenate(parts)
    xyz = np.concatenate([ground, objects])
    labels = np.r_[np.zeros(len(ground), np.int32), np.ones(len(objects), np.int32)]
    truth = labels.copy()
    labels[rng.random(len(labels)) < 0.1] = -1
    return PointCloud(xyz, {"labels": labels, "confidence": rng.uniform(0.5, 1.0, len(xyz)).astype(np.float32),
                            "truth": truth})


TINY = ["--width", "0.125", "--k", "8", "--points", "256", "--block-size", "8", "--batch-size", "8", "--lr", "0.01",
        "--no-progress"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("learn3d")
    write_cloud(height_scene(0), d / "train.ply")
    write_cloud(height_scene(1), d / "val.las")
    return d


def test_train3d_learns_height_classes_and_predict3d_labels_every_point(trained, capsys):
    d = trained
    code = main(["train3d", str(d / "train.ply"), "--val", str(d / "val.las"), "--out", str(d / "model.pt"),
                 "--classes", "ground,object", "--epochs", "4", "--steps-per-epoch", "8", *TINY])
    out = capsys.readouterr().out
    assert code == 0, out
    rows = re.findall(r"epoch (\d)/4  loss ([0-9.]+)  val mIoU ([0-9.]+)", out)
    assert [int(r[0]) for r in rows] == [1, 2, 3, 4]
    losses = [float(r[1]) for r in rows]
    assert losses[-1] < 0.8 * losses[0]
    assert float(rows[-1][2]) > 0.9
    assert (d / "model.ckpt.pt").is_file() and (d / "model.history.json").is_file()

    assert main(["predict3d", str(d / "val.las"), "--model", str(d / "model.pt"), "--out", str(d / "pred.ply"),
                 "--truth-field", "truth", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "against truth: OA" in out
    pred = read_cloud(d / "pred.ply")
    truth = read_cloud(d / "val.las").fields["truth"]
    assert pred.fields["labels"].min() >= 0 and len(pred) == len(truth)
    assert set(pred.fields) >= {"labels", "score", "labels_input", "confidence"}
    assert ((pred.fields["score"] >= 0.5) & (pred.fields["score"] <= 1.0)).all()
    assert segmentation_scores(pred.fields["labels"], truth, num_classes=2)["miou"] > 0.9


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("crossdomain: error: ")
    return err


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    d = tmp_path_factory.mktemp("learn3d_bad")
    write_cloud(height_scene(2, n=600), d / "c.ply")
    assert main(["train3d", str(d / "c.ply"), "--out", str(d / "m.pt"), "--epochs", "1", "--steps-per-epoch", "1",
                 *TINY]) == 0
    return d


def test_weights_of_another_architecture_or_class_count_are_one_line_exit_2(small_model, capsys):
    d = small_model
    capsys.readouterr()
    data = torch.load(d / "m.pt", weights_only=True)
    cmd = ["predict3d", str(d / "c.ply"), "--out", str(d / "p.ply"), "--no-progress", "--model"]

    torch.save({"backbone.conv1.weight": torch.zeros(3, 3)}, d / "other.pt")  # another model's state dict
    assert "not a crossdomain 3D network weights file" in _one_line_error(capsys, [*cmd, str(d / "other.pt")])

    from crossdomain.learn3d.config import NetConfig
    from crossdomain.learn3d.net import DGPointNet
    wider = DGPointNet(NetConfig(num_classes=2, k=8).scaled(0.25)).state_dict()
    torch.save({**data, "state_dict": wider}, d / "wider.pt")  # parameters of another width
    assert "weights do not fit the 3D network" in _one_line_error(capsys, [*cmd, str(d / "wider.pt")])

    three = DGPointNet(NetConfig(num_classes=3, **{k: v for k, v in data["net"].items() if k != "num_classes"})).state_dict()
    torch.save({**data, "state_dict": three}, d / "three.pt")  # a head of 3 classes for a 2-class map
    assert "size mismatch" in _one_line_error(capsys, [*cmd, str(d / "three.pt")])

    torch.save({**data, "class_map": {"names": ["a", "b", "c"], "colors": None, "asprs_codes": None}}, d / "names.pt")
    assert "class map of 3 classes" in _one_line_error(capsys, [*cmd, str(d / "names.pt")])

    (d / "junk.pt").write_bytes(b"not a torch file")
    assert "weights_only=True" in _one_line_error(capsys, [*cmd, str(d / "junk.pt")])

    err = _one_line_error(capsys, ["train3d", str(d / "c.ply"), "--out", str(d / "n.pt"), "--classes", "a,b,c",
                                   "--init", str(d / "m.pt"), "--no-progress"])
    assert "has 2 classes" in err and "the training data 3" in err


def test_train3d_bad_clouds_are_one_line_exit_2(small_model, capsys):
    d = small_model
    write_cloud(PointCloud(np.zeros((5, 3))), d / "nolabels.ply")
    assert "no 'labels' field" in _one_line_error(capsys, ["train3d", str(d / "nolabels.ply"), "--out", str(d / "x.pt")])
    write_cloud(PointCloud(np.zeros((5, 3)), {"labels": np.full(5, -1)}), d / "unlabelled.ply")
    assert "no labelled point" in _one_line_error(capsys, ["train3d", str(d / "unlabelled.ply"), "--out", str(d / "x.pt")])
    write_cloud(PointCloud(np.zeros((5, 3)), {"labels": np.arange(5)}), d / "five.ply")
    assert "label 4 outside the 2 classes" in _one_line_error(
        capsys, ["train3d", str(d / "c.ply"), "--classes", "a,b", "--out", str(d / "x.pt"), "--val", str(d / "five.ply")])
    assert "--batch-size: expected at least 2" in _one_line_error(capsys, ["train3d", str(d / "c.ply"), "--out", str(d / "x.pt"), "--batch-size", "1"])


def test_incremental_labels_scans_with_a_trained_network(small_model, tmp_path, capsys):
    """``crossdomain incremental --model``: scans without labels, labelled by the 3D network (the
    per-scan labeller of the incremental map): the map's labels are the network's."""
    from scipy.spatial import cKDTree

    from crossdomain.learn3d import PointLabeller
    from crossdomain.synthetic.corridor import corridor_sequence

    seq = corridor_sequence(n_scans=3, azimuth_step_deg=2.0, seed=1)
    (tmp_path / "scans").mkdir()
    for i, p in enumerate(seq.points_in_scan):
        write_cloud(PointCloud(p), tmp_path / "scans" / f"{i:06d}.ply")  # x y z only
    (tmp_path / "poses.txt").write_text("".join(" ".join(f"{v:.17g}" for v in t.matrix()[:3].ravel()) + "\n"
                                                for t in seq.world_from_scan))
    model = small_model / "m.pt"
    base = ["incremental", str(tmp_path / "scans"), "--poses", str(tmp_path / "poses.txt"), "--no-progress",
            "--no-report"]
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "out"), "--model", str(model)]) == 0
    labeller = PointLabeller(model)
    world = np.concatenate([t.apply(p) for t, p in zip(seq.world_from_scan, seq.points_in_scan)])
    expect = np.concatenate([labeller(p) for p in seq.points_in_scan])
    m = read_cloud(tmp_path / "out" / "map.ply")
    dist, nearest = cKDTree(world).query(m.xyz)
    same = dist < 1e-6
    assert same.mean() > 0.5
    np.testing.assert_array_equal(m.fields["labels"][same], expect[nearest[same]])

    err = _one_line_error(capsys, [*base, "--out", str(tmp_path / "o2"), "--model", str(model), "--segmenter", "masks:x"])
    assert "--model, --segmenter" in err
    (tmp_path / "junk.pt").write_bytes(b"junk")
    assert "weights_only=True" in _one_line_error(capsys, [*base, "--out", str(tmp_path / "o3"), "--model",
                                                           str(tmp_path / "junk.pt")])

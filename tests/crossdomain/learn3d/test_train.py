"""Training: resume repeats the uninterrupted run, the loss ignores -1 and weighs confidence."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.core.errors import ValidationError  # noqa: E402
from crossdomain.core.pointcloud import PointCloud  # noqa: E402
from crossdomain.learn3d.config import BlockConfig, NetConfig, TrainConfig  # noqa: E402
from crossdomain.learn3d.train import point_loss, train_network  # noqa: E402


def scene(n=1500, seed=0):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform([0, 0, 0], [16, 16, 3], (n, 3))
    labels = (xyz[:, 2] > 1.5).astype(np.int32)
    labels[rng.random(n) < 0.2] = -1
    return PointCloud(xyz, {"labels": labels, "confidence": rng.uniform(0.3, 1, n).astype(np.float32)})


CFG = TrainConfig(net=NetConfig(k=6).scaled(0.125), blocks=BlockConfig(block_size_m=8.0, num_points=96), epochs=2,
                  steps_per_epoch=2, batch_size=2, precise_bn_batches=2, seed=3)


def test_resume_makes_the_same_next_steps_as_an_uninterrupted_run(tmp_path):
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    full = train_network([scene()], tmp_path / "a" / "m.pt", config=CFG, progress=False)

    class Crash(Exception):
        pass

    def crash(stats):
        raise Crash  # the run dies after its first epoch's checkpoint

    with pytest.raises(Crash):
        train_network([scene()], tmp_path / "b" / "m.pt", config=CFG, progress=False, on_epoch=crash)
    rest = train_network([scene()], tmp_path / "b" / "m.pt", config=CFG, resume=True, progress=False)
    assert len(full.step_losses) == 4 and rest.step_losses == full.step_losses[2:]
    assert [e.epoch for e in rest.epochs] == [1, 2]
    a = torch.load(full.weights_path, weights_only=True)["state_dict"]
    b = torch.load(rest.weights_path, weights_only=True)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValidationError, match=r"other settings \(lr differ\)"):
        train_network([scene()], tmp_path / "b" / "m.pt", config=TrainConfig(**{**CFG.__dict__, "lr": 0.5}),
                      resume=True, progress=False)


def test_point_loss_ignores_unlabelled_and_weighs_confidence_and_class():
    torch.manual_seed(0)
    logits = torch.randn(2, 5, 3)
    labels = torch.tensor([[0, 1, 2, -1, -1], [2, 2, 1, 0, -1]])
    conf = torch.rand(2, 5)
    w_class = torch.tensor([1.0, 2.0, 0.5])
    loss = point_loss(logits, labels, conf, w_class)
    ce = -torch.log_softmax(logits, -1)
    terms, weights = [], []
    for b in range(2):
        for i in range(5):
            if labels[b, i] >= 0:
                w = conf[b, i] * w_class[labels[b, i]]
                terms.append(w * ce[b, i, labels[b, i]])
                weights.append(w)
    assert torch.allclose(loss, sum(terms) / sum(weights))
    changed = logits.clone()
    changed[labels < 0] = 100.0  # what the network says at unlabelled points does not count
    assert torch.equal(point_loss(changed, labels, conf, w_class), loss)
    zero = conf.clone()
    zero[0, 0] = 0.0  # confidence 0 is as good as unlabelled
    unl = labels.clone()
    unl[0, 0] = -1
    assert torch.allclose(point_loss(logits, labels, zero, w_class), point_loss(logits, unl, conf, w_class))


def test_train_config_bad_values():
    with pytest.raises(ValidationError, match="batch_size: expected at least 2"):
        TrainConfig(batch_size=1)
    with pytest.raises(ValidationError, match="scale_range"):
        TrainConfig(scale_range=(1.2, 0.8))
    with pytest.raises(ValidationError, match="device"):
        TrainConfig(device="gpu")
    assert TrainConfig.from_dict(TrainConfig().to_dict()) == TrainConfig()


def poles_scene(seed, n=12_000):
    """Ground (70 %), two walls (27 %) and ten thin poles (3 % of the points), irregularly sampled."""
    rng = np.random.default_rng(seed)
    n_pole, n_wall = int(0.03 * n), int(0.27 * n)
    n_ground = n - n_pole - n_wall
    ground = np.c_[rng.uniform(0, 20, (n_ground, 2)), rng.normal(0, 0.02, n_ground)]
    side = rng.integers(0, 2, n_wall)
    wall = np.c_[np.where(side, rng.uniform(0, 20, n_wall), rng.normal(1.0, 0.02, n_wall)),
                 np.where(side, rng.normal(19.0, 0.02, n_wall), rng.uniform(0, 20, n_wall)), rng.uniform(0, 3, n_wall)]
    a, centre = rng.uniform(0, 2 * np.pi, n_pole), rng.uniform(3, 17, (10, 2))[rng.integers(0, 10, n_pole)]
    pole = np.c_[centre + 0.12 * np.c_[np.cos(a), np.sin(a)], rng.uniform(0, 2.0, n_pole)]
    return np.concatenate([ground, wall, pole]), np.repeat(np.arange(3, dtype=np.int32), [n_ground, n_wall, n_pole])


def test_a_class_of_3_percent_of_the_points_is_learnt(tmp_path):
    """Class-balanced block centres and 1 / sqrt(share) loss weights: the poles are learnt
    (IoU 0.87 on a scene of other poles, 0.79-0.91 over three seeds; uniform centres with ENet's weights: 0.66)."""
    from crossdomain.learn3d.predict import predict_labels
    from crossdomain.learn3d.weights import load_model
    from crossdomain.metrics import segmentation_scores

    xyz, labels = poles_scene(0)
    cfg = TrainConfig(net=NetConfig(k=10).scaled(0.25), blocks=BlockConfig(block_size_m=5.0, num_points=256), epochs=1,
                      steps_per_epoch=120, batch_size=4, lr=2e-3, precise_bn_batches=4)
    r = train_network([PointCloud(xyz, {"labels": labels})], tmp_path / "m.pt", config=cfg, progress=False)
    net, info = load_model(r.weights_path)
    held_xyz, held_labels = poles_scene(1)  # other pole positions, other sampling
    pred = predict_labels(held_xyz, net, blocks=info.blocks)
    iou = segmentation_scores(pred.labels, held_labels, num_classes=3)["per_class"]["2"]["iou"]
    assert iou > 0.7, iou

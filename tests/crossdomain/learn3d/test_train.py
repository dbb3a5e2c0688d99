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

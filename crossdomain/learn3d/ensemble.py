"""Bagging without replacement (the lane paper's ensembles, its Fig. 11): N networks, each trained
on its own share of the training data, their probabilities averaged (imports torch).

The training clouds are cut into square cells of one block side (``blocks.block_size_m``) on
each cloud's own grid; the cells are shuffled (seeded by ``seed`` and the cloud's position in
the list) and dealt to the N members in turn, so each member gets about 1 / N of the cells and
no cell goes to two members. A member keeps every point (its blocks see their whole
neighbourhood) but only the labels in its own cells: no labelled point supervises two members.
Member m (1..N) trains as :func:`~crossdomain.learn3d.train.train_network` trains one network,
with seed ``seed + m - 1``, into ``OUT.memberM.pt`` (with its checkpoint and history, so
``--resume`` resumes each member); then ``OUT`` holds all members
(:mod:`crossdomain.learn3d.weights`). :class:`~crossdomain.learn3d.ensemble_net.Ensemble`
(in its own module, below the weights file's) is the combined network:
its forward pass returns the logarithm of the members' mean softmax probabilities, so that a
softmax of it (what :func:`~crossdomain.learn3d.predict.predict_labels` takes) is that mean;
``crossdomain predict3d`` and :class:`~crossdomain.learn3d.predict.PointLabeller` use an
ensemble file as any other.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.learn3d.blocks import LabelledCloud
from crossdomain.learn3d.config import TrainConfig
from crossdomain.learn3d.ensemble_net import Ensemble
from crossdomain.learn3d.train import labelled_clouds, train_network, validation_miou
from crossdomain.learn3d.weights import load_model, save_weights

__all__ = ["Ensemble", "EnsembleResult", "member_clouds", "member_of_points", "member_path", "train_ensemble"]


def member_of_points(xyz: np.ndarray, *, cell_m: float, members: int, seed: int | list[int]) -> np.ndarray:
    """(N,) int member 0..members-1 of each point: square cells of ``cell_m`` dealt at random.

    Examples
    --------
    >>> xyz = np.array([[0.5, 0.5, 0], [0.6, 0.2, 0], [1.5, 0.5, 0], [2.5, 0.5, 0]])
    >>> m = member_of_points(xyz, cell_m=1.0, members=3, seed=0)
    >>> bool(m[0] == m[1]), sorted(set(m.tolist()))
    (True, [0, 1, 2])
    """
    cells = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / cell_m).astype(np.int64)
    _, inverse = np.unique(cells, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.random.default_rng(seed).permutation(int(inverse.max()) + 1 if len(inverse) else 0)
    return (order % members)[inverse]


def member_clouds(clouds: Sequence[LabelledCloud], member: int, *, members: int, cell_m: float,
                  seed: int) -> list[LabelledCloud]:
    """The clouds as member ``member`` (0-based) sees them: labels -1 outside its cells
    (clouds where it has no labelled point are left out).

    Examples
    --------
    >>> xyz = np.array([[0.5, 0.5, 0], [1.5, 0.5, 0], [2.5, 0.5, 0], [3.5, 0.5, 0]])
    >>> cloud = LabelledCloud("scan", xyz, np.array([0, 1, 0, 1]), np.ones(4, np.float32))
    >>> mine = [member_clouds([cloud], m, members=2, cell_m=1.0, seed=0)[0] for m in range(2)]
    >>> mine[0].name, [c.labels.tolist() for c in mine]
    ('scan (member 1/2)', [[0, 1, -1, -1], [-1, -1, 0, 1]])
    """
    out = []
    for k, c in enumerate(clouds):
        mine = member_of_points(c.xyz, cell_m=cell_m, members=members, seed=[int(seed), k])
        labels = np.where(mine == member, c.labels, -1)
        if (labels >= 0).any():
            out.append(replace(c, name=f"{c.name} (member {member + 1}/{members})", labels=labels))
    if not out:
        raise ValidationError(f"ensemble: member {member + 1} of {members} got no labelled point; "
                              "use fewer members or more training data")
    return out


@dataclass(frozen=True)
class EnsembleResult:
    """The ensemble file, each member's :class:`~crossdomain.learn3d.train.TrainResult` and the
    ensemble's validation mIoU (NaN without validation clouds).

    Examples
    --------
    >>> EnsembleResult(Path("model.pt"), [], float("nan")).weights_path.name
    'model.pt'
    """

    weights_path: Path
    members: list
    val_miou: float


def member_path(out: str | os.PathLike, member: int) -> Path:
    """``model.pt`` -> ``model.member2.pt`` for member 2 (1-based).

    Examples
    --------
    >>> member_path("runs/model.pt", 2).as_posix()
    'runs/model.member2.pt'
    """
    out = Path(out)
    return out.with_name(f"{out.stem}.member{member}.pt")


def train_ensemble(train: Sequence, out_path: str | os.PathLike, *, class_map: ClassMap | None = None,
                   config: TrainConfig = TrainConfig(ensemble=2), val: Sequence = (), resume: bool = False,
                   progress: bool = True, on_epoch: Callable | None = None,
                   on_member: Callable[[int, int], None] | None = None) -> EnsembleResult:
    """Train ``config.ensemble`` networks by bagging without replacement (module notes).

    Parameters
    ----------
    train, out_path, class_map, val, resume, progress, on_epoch : as
        :func:`~crossdomain.learn3d.train.train_network`.
    config : training settings; ``ensemble`` members, each with ``seed + m - 1``.
    on_member : called with (m, N) before member m (1-based) trains.

    Raises
    ------
    ValidationError
        As :func:`~crossdomain.learn3d.train.train_network`, or a member without labelled points.

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core.pointcloud import PointCloud
    >>> cloud = PointCloud(np.zeros((3, 3)), {"labels": np.array([0, 1, 2])})
    >>> train_ensemble([cloud], Path(tempfile.mkdtemp()) / "m.pt", class_map=ClassMap(("ground", "car")))
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: training cloud 0: label 2 outside the 2 classes 0..1
    """
    out = Path(out_path)
    n = config.ensemble
    clouds = labelled_clouds(train, what="training", num_classes=None if class_map is None else len(class_map),
                             config=config)
    if class_map is None:
        C = max(2, max(int(c.labels.max()) for c in clouds) + 1)
        class_map = ClassMap(tuple(str(i) for i in range(C)))
    val_clouds = labelled_clouds(val, what="validation", num_classes=len(class_map), config=config,
                                 features=clouds[0].feature_specs)
    results, nets, info = [], [], None
    for m in range(1, n + 1):
        if on_member is not None:
            on_member(m, n)
        mine = member_clouds(clouds, m - 1, members=n, cell_m=config.blocks.block_size_m, seed=config.seed)
        cfg = replace(config, ensemble=1, seed=config.seed + m - 1)
        r = train_network(mine, member_path(out, m), class_map=class_map, config=cfg, val=val_clouds, resume=resume,
                          progress=progress, on_epoch=on_epoch)
        results.append(r)
        net, info = load_model(r.weights_path)
        nets.append(net)
    ensemble = Ensemble(nets)
    miou = validation_miou(ensemble, val_clouds, config=config, num_classes=len(class_map)) if val_clouds else float("nan")
    meta = {"ensemble": n, "val_miou": None if np.isnan(miou) else miou, "train_clouds": [c.name for c in clouds],
            "members": [{"file": r.weights_path.name, "best_epoch": r.best_epoch} for r in results]}
    save_weights(out, ensemble, replace(info, meta=meta))
    return EnsembleResult(out, results, miou)

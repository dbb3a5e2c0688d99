"""The 3D point network trained on transferred labels (DGPointNet: PointNet + DGCNN), closing the
loop photos -> pseudo-labels on clouds -> a network that labels clouds without photos.

torch is imported by :mod:`crossdomain.learn3d.net` and inside functions only, and names load on
first use, so ``import crossdomain.learn3d`` stays light. See docs/learn3d.md.

>>> from crossdomain.learn3d import NetConfig
>>> NetConfig(num_classes=4).k
20
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "NetConfig": "crossdomain.learn3d.config",
    "BlockConfig": "crossdomain.learn3d.config",
    "TrainConfig": "crossdomain.learn3d.config",
    "DGPointNet": "crossdomain.learn3d.net",
    "train_network": "crossdomain.learn3d.train",
    "TrainResult": "crossdomain.learn3d.train",
    "EpochStats": "crossdomain.learn3d.train",
    "predict_labels": "crossdomain.learn3d.predict",
    "Prediction": "crossdomain.learn3d.predict",
    "PointLabeller": "crossdomain.learn3d.predict",
    "load_model": "crossdomain.learn3d.weights",
    "save_weights": "crossdomain.learn3d.weights",
    "ModelInfo": "crossdomain.learn3d.weights",
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

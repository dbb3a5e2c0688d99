"""Static names of ``crossdomain.learn3d`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .config import BlockConfig, NetConfig, TrainConfig
from .net import DGPointNet
from .train import EpochStats, TrainResult, train_network
from .predict import PointLabeller, Prediction, predict_labels
from .weights import ModelInfo, load_model, save_weights

__all__ = [
    "BlockConfig",
    "DGPointNet",
    "EpochStats",
    "ModelInfo",
    "NetConfig",
    "PointLabeller",
    "Prediction",
    "TrainConfig",
    "TrainResult",
    "load_model",
    "predict_labels",
    "save_weights",
    "train_network",
]

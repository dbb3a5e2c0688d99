"""Static names of ``crossdomain.learn3d`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .arch_configs import build_network
from .config import BlockConfig, ContextualConfig, NetConfig, PointNet2Config, TrainConfig
from .contextual import ContextualNet
from .ensemble import Ensemble, train_ensemble
from .features import FeatureSpec
from .net import DGPointNet
from .train import EpochStats, TrainResult, train_network
from .predict import PointLabeller, Prediction, predict_labels
from .weights import ModelInfo, load_model, save_weights

__all__ = [
    "BlockConfig",
    "ContextualConfig",
    "ContextualNet",
    "DGPointNet",
    "Ensemble",
    "EpochStats",
    "FeatureSpec",
    "ModelInfo",
    "NetConfig",
    "PointLabeller",
    "PointNet2Config",
    "Prediction",
    "TrainConfig",
    "TrainResult",
    "build_network",
    "load_model",
    "predict_labels",
    "save_weights",
    "train_ensemble",
    "train_network",
]

"""The CalibDNN network, its ResNet-18 trunk and the iterative-refinement cascade."""

from kcalib.models.calibdnn import CalibDNN, CalibDNNConfig
from kcalib.models.calibrator import Calibrator
from kcalib.models.cascade import Cascade
from kcalib.models.checkpoint import DEFAULT_MODEL, load_default_model, load_model
from kcalib.models.resnet import BasicBlock, ResNet18Trunk, read_torchvision_weights

__all__ = [
    "DEFAULT_MODEL",
    "BasicBlock",
    "CalibDNN",
    "CalibDNNConfig",
    "Calibrator",
    "Cascade",
    "ResNet18Trunk",
    "load_default_model",
    "load_model",
    "read_torchvision_weights",
]

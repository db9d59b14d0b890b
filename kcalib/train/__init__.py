"""Training CalibDNN: configuration, presets and the training loop."""

from kcalib.train.config import PRESETS, TrainConfig, apply_overrides, preset
from kcalib.train.state import TRAIN_STATE_FORMAT, TrainState
from kcalib.train.trainer import load_frames, train, train_step, validate

__all__ = [
    "PRESETS",
    "TRAIN_STATE_FORMAT",
    "TrainConfig",
    "TrainState",
    "apply_overrides",
    "load_frames",
    "preset",
    "train",
    "train_step",
    "validate",
]

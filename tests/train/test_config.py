import pytest

from kcalib.train import TrainConfig, apply_overrides, preset
from tests.train.test_trainer import tiny_config


def test_config_roundtrip():
    config = tiny_config(lr=3e-4)
    assert TrainConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")


def test_apply_overrides():
    config = apply_overrides(
        preset("cpu-small"), ["lambda_p=0", "chamfer_queries=null", "data=/tmp/x y", "model.image_size=[64, 192]"]
    )
    assert config.lambda_p == 0 and config.chamfer_queries is None and config.data == "/tmp/x y"
    assert config.model.image_size == (64, 192) and config.model.width == preset("cpu-small").model.width
    for bad, message in (
        ("epochs", "KEY=VALUE"),
        ("epoch=3", "unknown training setting 'epoch'"),
        ("model.fusion_stage=9", "fusion_stage must be 0..4"),
    ):
        with pytest.raises(ValueError, match=message):
            apply_overrides(preset("cpu-small"), [bad])

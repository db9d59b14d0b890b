import pytest
import torch

from kcalib.models import ResNet18Trunk


def test_trunk_parameter_names_match_torchvision():
    names = set(ResNet18Trunk(3).state_dict())
    for expected in (
        "conv1.weight",
        "bn1.running_mean",
        "layer1.0.conv1.weight",
        "layer2.0.downsample.0.weight",
        "layer4.1.bn2.weight",
        "layer3.0.downsample.1.running_var",
    ):
        assert expected in names
    assert sum(p.numel() for p in ResNet18Trunk(3).parameters()) == 11_176_512  # torchvision resnet18 minus fc


def test_trunk_stages():
    x = torch.rand(1, 3, 64, 128)
    assert ResNet18Trunk(3, 8)(x).shape == (1, 64, 2, 4) and ResNet18Trunk(3, 8).stride == 32
    assert ResNet18Trunk(3, 8, last_stage=1)(x).shape == (1, 8, 16, 32)
    stem = ResNet18Trunk(3, 8, last_stage=0)
    assert stem(x).shape == (1, 8, 16, 32) and stem.stride == 4
    with pytest.raises(ValueError, match="last_stage"):
        ResNet18Trunk(3, 8, last_stage=5)

"""ResNet-18 trunk with torchvision's parameter names, so ImageNet weights a user has on disk load directly."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with BatchNorm and a residual connection (torchvision's ``BasicBlock`` layout).

    Args:
        in_channels: input channels.
        out_channels: output channels.
        stride: stride of the first convolution (and of the 1x1 projection when shapes change).
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.downsample = None
        if stride != 1 or in_channels != out_channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride, bias=False), nn.BatchNorm2d(out_channels)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Map ``(B, C_in, H, W)`` to ``(B, C_out, H / stride, W / stride)``."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(out)) + identity)


def stage_channels(width: int, stage: int) -> int:
    """Output channels of ResNet-18 stage ``stage`` (0 = the stem) for first-stage width ``width``."""
    return width * 2 ** max(stage - 1, 0)


def resnet18_stage(width: int, stage: int, in_channels: int | None = None) -> nn.Sequential:
    """Stage ``stage`` (1..4) of a ResNet-18 of first-stage width ``width``: two basic blocks, stride 2 from stage 2.

    ``in_channels`` overrides the input channels (default: the previous stage's output).
    """
    in_channels = stage_channels(width, stage - 1) if in_channels is None else in_channels
    return nn.Sequential(
        BasicBlock(in_channels, stage_channels(width, stage), 1 if stage == 1 else 2),
        BasicBlock(stage_channels(width, stage), stage_channels(width, stage)),
    )


class ResNet18Trunk(nn.Module):
    """ResNet-18 without its classifier: ``(B, C, H, W) -> (B, 8 * width, H / 32, W / 32)``, or its first stages.

    Parameter names match ``torchvision.models.resnet18`` (``conv1``, ``bn1``, ``layer1.0.conv1``, ...), so its
    state dict loads with :meth:`load_torchvision_state_dict`. ``width`` scales every layer (64 is ResNet-18).

    Args:
        in_channels: 3 for RGB, 1 for a depth map.
        width: channels of the first stage (64 in torchvision).
        last_stage: build the stem and stages ``1..last_stage`` only (0: the stem alone).

    Example:
        >>> trunk = ResNet18Trunk(in_channels=1, width=8)
        >>> trunk(torch.zeros(2, 1, 64, 128)).shape
        torch.Size([2, 64, 2, 4])
    """

    def __init__(self, in_channels: int = 3, width: int = 64, last_stage: int = 4) -> None:
        super().__init__()
        if last_stage not in range(5):
            raise ValueError(f"last_stage must be 0..4, got {last_stage!r}")
        self.in_channels, self.width, self.last_stage = in_channels, width, last_stage
        self.stride = 4 * 2 ** max(last_stage - 1, 0)
        self.conv1 = nn.Conv2d(in_channels, width, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        for stage in range(1, last_stage + 1):
            self.add_module(f"layer{stage}", resnet18_stage(width, stage))
        self.out_channels = stage_channels(width, last_stage)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Features of shape ``(B, 8 * width, ceil(H / s), ceil(W / s))``, ``s = self.stride``."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for stage in range(1, self.last_stage + 1):
            x = getattr(self, f"layer{stage}")(x)
        return x

    def load_torchvision_state_dict(self, state_dict: dict[str, torch.Tensor]) -> None:
        """Load a torchvision ``resnet18`` state dict (its ``fc.*`` entries are ignored).

        For a trunk with ``in_channels != 3`` the first convolution takes the mean of the RGB filters over the input
        channels, repeated to ``in_channels`` (the paper's initialisation of the depth branch).

        Raises:
            ValueError: if a tensor is missing or has another shape (e.g. a trunk with ``width != 64``).
        """
        weights = {k: v for k, v in state_dict.items() if not k.startswith("fc.")}
        if "conv1.weight" in weights and self.in_channels != weights["conv1.weight"].shape[1]:
            mean = weights["conv1.weight"].mean(dim=1, keepdim=True)
            weights["conv1.weight"] = mean.repeat(1, self.in_channels, 1, 1)
        own = self.state_dict()
        missing = sorted(set(own) - set(weights))
        wrong = [k for k in own if k in weights and tuple(weights[k].shape) != tuple(own[k].shape)]
        if missing or wrong:
            raise ValueError(
                f"not a torchvision resnet18 state dict for this trunk (width {self.width}): "
                f"missing {missing[:5]}, wrong shapes {wrong[:5]}"
            )
        self.load_state_dict({k: weights[k] for k in own})


def read_torchvision_weights(path: str | Path) -> dict[str, torch.Tensor]:
    """Read a torchvision ResNet-18 checkpoint (``resnet18-f37072fd.pth`` or a saved ``state_dict``) from disk.

    Nothing is downloaded: the user passes a file they have.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"backbone weights not found: {path}")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    if not isinstance(state, dict) or "conv1.weight" not in state:
        raise ValueError(f"{path}: not a ResNet-18 state dict (no conv1.weight)")
    return state

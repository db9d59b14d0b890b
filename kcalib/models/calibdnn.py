"""CalibDNN: two ResNet-18 branches (RGB, depth), feature aggregation, separate rotation and translation heads."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from kcalib._checks import check_float_tensor, check_intrinsics, check_transform
from kcalib.data.resize import prepare_network_inputs
from kcalib.geometry import Camera, vec_to_transform
from kcalib.inputs import as_image
from kcalib.models.correlation import edge_alignment, local_correlation
from kcalib.models.resnet import BasicBlock, ResNet18Trunk, read_torchvision_weights, resnet18_stage, stage_channels

CHECKPOINT_FORMAT = "kcalib.CalibDNN"
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


# Options of dropped experiments that older checkpoints still name, with the only value they may hold.
_REMOVED_OPTIONS = {"depth_encoding": "linear", "near_depth": 2.0, "densify_mode": "max", "extra": {}}


@dataclass
class CalibDNNConfig:
    """Architecture and preprocessing of a :class:`CalibDNN`; saved with every checkpoint.

    Attributes:
        image_size: network input ``(H, W)``; ``calibrate()`` resizes other images to it (K scaled to match).
        width: channels of the first ResNet stage (64 = ResNet-18, the paper).
        fusion_stage: the two trunks are separate through this ResNet-18 stage and concatenated after it (4, the
            paper: after the last stage; 0: after the stem). The remaining stages are shared, at twice the width so
            they see both trunks' channels, and :meth:`CalibDNN.load_backbone_weights` leaves them He-initialised.
            Fusing earlier lets the first layers compare image and depth edges pixel by pixel, where late fusion
            must carry those positions through the whole trunk; translation needs that precision.
        correlation_radius: when > 0, the fused features also hold the cosine similarity of every image feature with
            the depth features up to this many cells away (:func:`~kcalib.models.correlation.local_correlation`,
            ``(2 r + 1)^2`` channels), so the shared stages see the local misalignment directly. 0: concatenation
            only (the paper).
        edge_alignment_radius: when > 0, the fused features also hold
            :func:`~kcalib.models.correlation.edge_alignment` of the input image and depth map, shifts up to this many
            input pixels, pooled to the fusion stride (``2 (2 r + 1)`` channels): a fixed cross-modal cost volume in
            which a near object's misalignment shows at input resolution. 0: none (the paper).
        aggregation_pool: average-pooling window after the two aggregation blocks (the paper adds pooling for large
            inputs); 1 disables it.
        matching_conv: the extra 3x3 "matching" convolution (the paper drops it for small inputs).
        head_grid: spatial grid the heads pool to before their fully connected layer. The paper flattens a
            fixed-size map; an adaptive pool to a fixed grid keeps that while allowing any input size.
        dropout: dropout before the fully connected layers (paper: 0.5).
        max_depth: depth normalisation: the network sees ``depth / max_depth``.
        densify_kernel: max-pool window that makes the semi-sparse depth map, as the paper does (1 disables).
        fit: how an image of another size reaches ``image_size``: ``"resize"`` or ``"pad"`` (the paper's treatment
            of KITTI 2011_09_30), the same in training and in :meth:`CalibDNN.calibrate`
            (:func:`kcalib.data.prepare_network_inputs`).
    """

    image_size: tuple[int, int] = (375, 1242)
    width: int = 64
    fusion_stage: int = 4
    correlation_radius: int = 0
    edge_alignment_radius: int = 0
    aggregation_pool: int = 2
    matching_conv: bool = True
    head_grid: tuple[int, int] = (2, 6)
    dropout: float = 0.5
    max_depth: float = 80.0
    densify_kernel: int = 5
    fit: str = "resize"

    def __post_init__(self) -> None:
        self.image_size = tuple(int(v) for v in self.image_size)  # type: ignore[assignment]
        self.head_grid = tuple(int(v) for v in self.head_grid)  # type: ignore[assignment]
        if self.width < 1 or self.aggregation_pool < 1 or not 0.0 <= self.dropout < 1.0 or self.max_depth <= 0:
            raise ValueError(f"invalid CalibDNNConfig: {self}")
        if self.fusion_stage not in range(5):
            raise ValueError(f"fusion_stage must be 0..4, got {self.fusion_stage!r}")
        for name in ("correlation_radius", "edge_alignment_radius"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ValueError(f"{name} must be an int >= 0, got {getattr(self, name)!r}")
        if self.fit not in ("resize", "pad"):
            raise ValueError(f'fit must be "resize" or "pad", got {self.fit!r}')

    @classmethod
    def from_dict(cls, data: dict) -> CalibDNNConfig:
        """Rebuild a configuration saved with a checkpoint, older ones included.

        Raises:
            ValueError: when it relies on an option of a dropped experiment with a value other than the default.
        """
        data = dict(data)
        for name, default in _REMOVED_OPTIONS.items():
            if name in data and data.pop(name) != default:
                raise ValueError(
                    f"this configuration uses the removed option {name}; kcalib supports only {name}={default!r}"
                )
        return cls(**data)


class _Head(nn.Module):
    """1x1 convolution + BN + ReLU, adaptive pooling to a grid, dropout, fully connected layer -> 3 values."""

    def __init__(self, channels: int, grid: tuple[int, int], dropout: float) -> None:
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(channels, channels, 1, bias=False), nn.BatchNorm2d(channels), nn.ReLU(True))
        self.pool = nn.AdaptiveAvgPool2d(grid)
        self.dropout = nn.Dropout(dropout)
        self.fc = nn.Linear(channels * grid[0] * grid[1], 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.dropout(self.pool(self.conv(x)).flatten(1)))


class CalibDNN(nn.Module):
    """The CalibDNN network (Zhao et al., SPIE 2021) and its one-shot ``calibrate()``.

    Two symmetric ResNet-18 trunks extract features of the RGB image and of the 1-channel miscalibrated depth map;
    the concatenated features (after the last stage as in the paper, or earlier with ``config.fusion_stage``; with
    ``config.correlation_radius`` and ``config.edge_alignment_radius`` also cost volumes of the two) go
    through two ResNet-style blocks (the second with half the channels), optional average pooling and a matching
    convolution, then two identical heads regress the rotation vector and the translation of the correction ``dT``
    such that ``dT @ T_init`` is the calibrated ``T_cam_lidar``. Choices the paper leaves open are documented on
    :class:`CalibDNNConfig`. Without pretrained weights every convolution is He-normal initialised.

    Args:
        config: architecture and preprocessing; the paper's configuration by default.
        backbone_weights: path of a torchvision ``resnet18`` checkpoint on disk (ImageNet weights) loaded into both
            trunks, the depth trunk's first convolution taking the mean of the RGB filters. Needs ``width=64``.

    Example:
        >>> model = CalibDNN(CalibDNNConfig(image_size=(64, 192), width=8))
        >>> rvec, tvec = model(torch.rand(2, 3, 64, 192), torch.rand(2, 1, 64, 192) * 40)
        >>> rvec.shape, tvec.shape
        (torch.Size([2, 3]), torch.Size([2, 3]))
    """

    def __init__(self, config: CalibDNNConfig | None = None, backbone_weights: str | Path | None = None) -> None:
        super().__init__()
        self.config = config or CalibDNNConfig()
        cfg = self.config
        self.rgb = ResNet18Trunk(3, cfg.width, cfg.fusion_stage)
        self.depth = ResNet18Trunk(1, cfg.width, cfg.fusion_stage)
        fused = 2 * stage_channels(cfg.width, cfg.fusion_stage)
        if cfg.correlation_radius > 0:
            fused += (2 * cfg.correlation_radius + 1) ** 2
        if cfg.edge_alignment_radius > 0:
            fused += 2 * (2 * cfg.edge_alignment_radius + 1)
        # Shared stages after an early fusion: those of a ResNet-18 of twice the width (identity for late fusion).
        first = cfg.fusion_stage + 1
        self.joint = nn.Sequential(
            *(resnet18_stage(2 * cfg.width, s, fused if s == first else None) for s in range(first, 5))
        )
        c = stage_channels(cfg.width, 4)
        layers: list[nn.Module] = [BasicBlock(fused if cfg.fusion_stage == 4 else 2 * c, c), BasicBlock(c, c // 2)]
        if cfg.aggregation_pool > 1:
            layers.append(nn.AvgPool2d(cfg.aggregation_pool, ceil_mode=True))
        if cfg.matching_conv:
            layers += [nn.Conv2d(c // 2, c // 4, 3, padding=1, bias=False), nn.BatchNorm2d(c // 4), nn.ReLU(True)]
        self.aggregate = nn.Sequential(*layers)
        head_channels = c // 4 if cfg.matching_conv else c // 2
        self.rotation_head = _Head(head_channels, cfg.head_grid, cfg.dropout)
        self.translation_head = _Head(head_channels, cfg.head_grid, cfg.dropout)
        self.register_buffer("image_mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("image_std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self._init_weights()
        if backbone_weights is not None:
            self.load_backbone_weights(backbone_weights)

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for head in (self.rotation_head, self.translation_head):
            nn.init.normal_(head.fc.weight, std=1e-3)  # start near the identity correction
            nn.init.zeros_(head.fc.bias)

    def load_backbone_weights(self, path_or_state: str | Path | dict) -> None:
        """Load torchvision ResNet-18 (ImageNet) weights into both trunks; see the class docstring."""
        state = read_torchvision_weights(path_or_state) if isinstance(path_or_state, (str, Path)) else path_or_state
        self.rgb.load_torchvision_state_dict(state)
        self.depth.load_torchvision_state_dict(state)

    def forward(self, image: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predict the correction from an image and a miscalibrated (densified) depth map.

        Args:
            image: RGB ``(B, 3, H, W)`` in ``[0, 1]``.
            depth: depth map ``(B, 1, H, W)`` in metres (0 = no return), rendered with ``T_init``.

        Returns:
            ``(rvec (B, 3), tvec (B, 3))``: axis-angle (rad) and translation (m) of ``dT``, with
            ``dT @ T_init = T_cam_lidar``.
        """
        check_float_tensor(image, "image")
        check_float_tensor(depth, "depth")
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"image must have shape (B, 3, H, W), got {tuple(image.shape)}")
        if (
            depth.dim() != 4
            or depth.shape[1] != 1
            or depth.shape[0] != image.shape[0]
            or depth.shape[2:] != image.shape[2:]
        ):
            raise ValueError(
                f"depth must have shape (B, 1, H, W) matching image {tuple(image.shape)}, got {tuple(depth.shape)}"
            )
        x = self.rgb((image - self.image_mean) / self.image_std)
        d = self.depth(self.encode_depth(depth))
        fused = [x, d]
        if self.config.correlation_radius > 0:  # cosine similarity: unit feature vectors, channel sum
            unit_x, unit_d = F.normalize(x, dim=1), F.normalize(d, dim=1)
            fused.append(local_correlation(unit_x, unit_d, self.config.correlation_radius) * x.shape[1])
        if self.config.edge_alignment_radius > 0:
            fused.append(edge_alignment(image, depth, self.config.edge_alignment_radius, pool=self.rgb.stride))
        features = self.aggregate(self.joint(torch.cat(fused, dim=1)))
        return self.rotation_head(features), self.translation_head(features)

    def encode_depth(self, depth: torch.Tensor) -> torch.Tensor:
        """Encode ``depth (B, 1, H, W)`` in metres as the depth branch sees it: ``depth / max_depth``."""
        return depth / self.config.max_depth

    def prepare_inputs(
        self,
        image: torch.Tensor,
        pts: torch.Tensor,
        K: torch.Tensor | Camera,
        T_init: torch.Tensor,
        lengths: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Network inputs exactly as in training: image resized to ``image_size``, depth z-buffered there and densified.

        Args:
            image: ``(B, 3, H, W)`` in ``[0, 1]``.
            pts: LiDAR points ``(B, N, 3|4)``.
            K: camera matrices ``(B, 3, 3)`` of the given image size, or a :class:`~kcalib.geometry.Camera`.
            T_init: extrinsics to render with, ``(B, 4, 4)`` (LiDAR -> camera).
            lengths: valid points per padded cloud ``(B,)``, or ``None``.

        Returns:
            ``(image (B, 3, h, w), depth (B, 1, h, w))`` at the network size ``(h, w)``.
        """
        inputs = prepare_network_inputs(
            image, pts, K, T_init, self.config.image_size, self.config.densify_kernel, lengths, self.config.fit
        )
        return inputs.image, inputs.depth_dense

    def calibrate(
        self,
        image: torch.Tensor,
        pts: torch.Tensor,
        K: torch.Tensor | Camera,
        T_init: torch.Tensor,
        lengths: torch.Tensor | None = None,
        grad: bool = False,
    ) -> torch.Tensor:
        """Calibrate in one forward pass: returns ``T_cam_lidar = dT @ T_init``.

        Runs in eval mode (restoring the previous mode after) and without gradients unless ``grad=True``, on the
        module's device and dtype.

        Args:
            image: RGB ``(B, 3, H, W)`` or ``(3, H, W)`` in ``[0, 1]``, any size (resized to ``config.image_size``);
                numpy and ``uint8`` ``(H, W, 3)`` images are converted (:func:`kcalib.inputs.as_image`).
            pts: LiDAR points ``(B, N, 3|4)`` or ``(N, 3|4)`` (torch or numpy).
            K: camera matrices ``(B, 3, 3)`` or ``(3, 3)`` of the given image, or a :class:`~kcalib.geometry.Camera`
                with lens distortion (the depth map is then drawn through the lens, aligned with the image).
            T_init: initial extrinsics ``T_cam_lidar`` (LiDAR -> camera), ``(B, 4, 4)`` or ``(4, 4)``.
            lengths: valid points per padded cloud ``(B,)``.
            grad: keep the autograd graph.

        Returns:
            Calibrated ``T_cam_lidar`` ``(B, 4, 4)`` (``(4, 4)`` for unbatched input).

        Example:
            >>> model = CalibDNN(CalibDNNConfig(image_size=(64, 192), width=8))
            >>> K = torch.tensor([[100.0, 0.0, 95.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
            >>> pts = torch.rand(500, 4) * torch.tensor([20.0, 10.0, 2.0, 1.0]) + torch.tensor([2.0, -5.0, -1.0, 0.0])
            >>> T_init = torch.tensor([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
            >>> model.calibrate(torch.rand(3, 64, 192), pts, K, T_init).shape
            torch.Size([4, 4])
        """
        image = as_image(image)
        lens = K if isinstance(K, Camera) else None
        K = lens.K if lens is not None else K
        pts, K, T_init = (x if isinstance(x, torch.Tensor) else torch.as_tensor(x) for x in (pts, K, T_init))
        unbatched = image.dim() == 3
        if unbatched:
            image, pts, K, T_init = image[None], pts[None], K[None], T_init[None]
            lengths = lengths[None] if isinstance(lengths, torch.Tensor) and lengths.dim() == 0 else lengths
        check_float_tensor(image, "image")
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"image must have shape (B, 3, H, W) or (3, H, W), got {tuple(image.shape)}")
        check_intrinsics(K, "K")
        check_transform(T_init, "T_init")
        param = next(self.parameters())
        image, pts, K, T_init = (x.to(device=param.device, dtype=param.dtype) for x in (image, pts, K, T_init))
        if lens is not None:
            D = None if lens.distortion is None else lens.distortion.to(device=param.device, dtype=param.dtype)
            K = Camera(K, D, lens.model, lens.image_size)
        was_training = self.training
        self.eval()
        try:
            with torch.set_grad_enabled(grad):
                net_image, net_depth = self.prepare_inputs(image, pts, K, T_init, lengths)
                rvec, tvec = self(net_image, net_depth)
                T = vec_to_transform(rvec, tvec) @ T_init
        finally:
            self.train(was_training)
        return T[0] if unbatched else T

    def checkpoint(self) -> dict:
        """Return the weights and the full configuration, as :meth:`save` writes them."""
        return {
            "format": CHECKPOINT_FORMAT,
            "version": 1,
            "config": asdict(self.config),
            "state_dict": self.state_dict(),
        }

    def save(self, path: str | Path, overwrite: bool = False) -> None:
        """Write one checkpoint file holding the weights and the configuration (refuses to overwrite by default)."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
        torch.save(self.checkpoint(), path)

    @classmethod
    def from_checkpoint(cls, checkpoint: dict) -> CalibDNN:
        """Rebuild a model from :meth:`checkpoint`'s dict."""
        if checkpoint.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"not a CalibDNN checkpoint (format {checkpoint.get('format')!r})")
        model = cls(CalibDNNConfig.from_dict(checkpoint["config"]))
        model.load_state_dict(checkpoint["state_dict"])
        return model

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> CalibDNN:
        """Rebuild a model saved with :meth:`save` (configuration included), or the model of a training ``last.pt``."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"checkpoint not found: {path}")
        checkpoint = torch.load(path, map_location=map_location, weights_only=False)
        nested = checkpoint.get("model") if isinstance(checkpoint, dict) else None
        if isinstance(nested, dict) and nested.get("format") == CHECKPOINT_FORMAT:
            checkpoint = nested  # a container of a model checkpoint, e.g. a training state (last.pt)
        return cls.from_checkpoint(checkpoint)

    @property
    def num_parameters(self) -> int:
        """Number of trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)


__all__ = ["CHECKPOINT_FORMAT", "CalibDNN", "CalibDNNConfig"]

"""Training configuration and the presets ``paper``, ``cpu-small``, ``cpu-small-fine`` and ``cpu-small-late``."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace

from kcalib.losses import CalibLoss
from kcalib.models.calibdnn import CalibDNNConfig


@dataclass
class TrainConfig:
    """Everything a training run depends on; saved in its checkpoints so that a resumed run is the same run.

    Attributes:
        model: network configuration (input size, width, depth normalisation, densification).
        data: ``"synthetic"`` (the simulator), a KITTI object split folder, or a folder for
            :class:`~kcalib.data.FolderFrames`.
        num_scenes: simulated scenes to generate for training (``data="synthetic"``); each is reused with fresh
            perturbations every epoch.
        val_scenes: simulated scenes held out for validation (other seeds, other rigs). With real data
            (``data`` a folder) validation uses fixed perturbations of the training frames themselves.
        samples_per_epoch: training pairs per epoch (the paper: 24,000).
        val_samples: fixed validation pairs.
        epochs, batch_size, lr, lr_step, lr_gamma, weight_decay: Adam (0.9, 0.999, 1e-8) and step decay.
        max_rot_deg, max_trans_m: miscalibration range (paper: 10 deg, 0.25 m).
        lambda_t, lambda_d, lambda_p, alpha, lambda_decay: loss weights and schedule (see :class:`CalibLoss`).
        chamfer_queries: query points per cloud and direction of the point-cloud loss (``None``: exact Chamfer); see
            :class:`~kcalib.losses.CalibLoss`.
        grad_clip: clip the gradient norm to this value (0: off).
        checkpoint_every: also checkpoint every this many steps (0: only at epoch ends).
        num_workers: DataLoader workers.
        seed: seed of everything random in the run.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
        amp: bfloat16 autocast on CUDA.
        init_from: checkpoint whose weights initialise the model (cascade stages start from the previous stage).
    """

    model: CalibDNNConfig = field(default_factory=CalibDNNConfig)
    data: str = "synthetic"
    num_scenes: int = 200
    val_scenes: int = 20
    samples_per_epoch: int = 24_000
    val_samples: int = 200
    epochs: int = 25
    batch_size: int = 8
    lr: float = 1e-3
    lr_step: int = 5
    lr_gamma: float = 0.5
    weight_decay: float = 0.0
    max_rot_deg: float = 10.0
    max_trans_m: float = 0.25
    lambda_t: float = 4.0
    lambda_d: float = 1.0
    lambda_p: float = 40.0
    alpha: float = 1.0
    lambda_decay: float = 0.9
    chamfer_queries: int | None = None
    grad_clip: float = 0.0
    checkpoint_every: int = 0
    num_workers: int = 0
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    init_from: str | None = None

    def make_loss(self) -> CalibLoss:
        """Build the run's :class:`~kcalib.losses.CalibLoss` (weights, schedule, depth scale, Chamfer queries)."""
        return CalibLoss(
            self.lambda_t,
            self.lambda_d,
            self.lambda_p,
            self.alpha,
            self.lambda_decay,
            max_depth=self.model.max_depth,
            chamfer_queries=self.chamfer_queries,
        )

    def to_dict(self) -> dict:
        """Plain-dict form (the model configuration nested), as stored in checkpoints."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["model"] = {f.name: getattr(self.model, f.name) for f in fields(self.model)}
        return out

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """Inverse of :meth:`to_dict`."""
        data = dict(data)
        data["model"] = CalibDNNConfig.from_dict(data["model"])
        return cls(**data)


# What the CPU presets share: the simulated data, batch, gradient clipping, and no AMP (CPU).
_CPU_COMMON = dict(
    num_scenes=150, val_scenes=10, val_samples=100, batch_size=8, grad_clip=10.0, num_workers=0, amp=False
)

# Small enough to train on simulated data on 2 CPU cores in <= 30 minutes. Each choice below was measured; see
# docs/experiments.md ("Why the shipped models are built as they are") for the numbers and the commands.
_CPU_SMALL_PRESET = TrainConfig(
    **_CPU_COMMON,
    # Fusion after ResNet stage 1: with the paper's late fusion no translation was learned at this size. No
    # dropout: with the paper's 0.5 the heads fitted translation more slowly and rotation ended worse. A 7x7
    # correlation volume at the fusion point: better Y on simulated data (8.2 -> 5.1 cm), 20% slower steps,
    # hence fewer samples per epoch to stay within 30 minutes.
    model=CalibDNNConfig(
        image_size=(96, 320),
        width=16,
        fusion_stage=1,
        correlation_radius=3,
        aggregation_pool=1,
        head_grid=(2, 5),
        dropout=0.0,
        densify_kernel=3,
    ),
    samples_per_epoch=8_000,
    epochs=8,
    lr_step=3,
    # The transformation term only: with the image-space terms a CPU step is 2.3x slower, and at equal time both
    # rotation and translation were worse (see cpu-small-late for weights that train stably with them).
    lambda_d=0.0,
    lambda_p=0.0,
)

PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(),
    "cpu-small": _CPU_SMALL_PRESET,
    # A second cascade stage for cpu-small: the residual range of a first stage (+-2 deg) with the full translation
    # range, and a fixed image/depth edge-alignment volume (+-8 px), which needs the small rotation: it is the first
    # input with which any X translation was learned at this size (see the model card).
    "cpu-small-fine": replace(
        _CPU_SMALL_PRESET,
        model=replace(_CPU_SMALL_PRESET.model, edge_alignment_radius=8),
        samples_per_epoch=7_000,  # 29.8 min on 2 cores
        max_rot_deg=2.0,
    ),
    # The paper's late fusion and all three loss terms at the cpu-small size (25.8 min on 2 cores). It learns no
    # translation, but it transfers better to real KITTI frames than "cpu-small" (whose simulated-data translation
    # cue does not transfer), so it trained the default checkpoint kcalib/checkpoints/cpu-small-late.pt.
    "cpu-small-late": TrainConfig(
        **_CPU_COMMON,
        model=CalibDNNConfig(image_size=(96, 320), width=16, aggregation_pool=1, head_grid=(2, 5), densify_kernel=3),
        samples_per_epoch=4_000,
        epochs=5,
        lr_step=2,
        # The Chamfer term is in squared metres and dominates early, when predictions are far off; at this size a
        # lower weight and clipped gradients kept training stable (lambda_p = 4 without clipping diverged).
        lambda_p=1.0,
    ),
}


def preset(name: str, **overrides: object) -> TrainConfig:
    """Return a copy of preset ``name`` with ``overrides`` applied (unknown names raise ``ValueError``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return replace(PRESETS[name], **overrides)


def apply_overrides(config: TrainConfig, assignments: Iterable[str]) -> TrainConfig:
    """Return ``config`` with ``"key=value"`` assignments applied (dotted keys reach the model settings).

    ``key`` is a :class:`TrainConfig` field or ``model.<field>`` of its :class:`~kcalib.models.CalibDNNConfig`;
    ``value`` is read as JSON (``0``, ``1e-4``, ``false``, ``null``, ``[96, 320]``), else taken as a string.

    Example:
        >>> apply_overrides(preset("cpu-small"), ["lambda_p=0", "model.fusion_stage=4"]).model.fusion_stage
        4
    """
    top = {f.name for f in fields(TrainConfig)} - {"model"}
    nested = {f.name for f in fields(CalibDNNConfig)}
    for assignment in assignments:
        key, sep, text = assignment.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"an override must read KEY=VALUE, got {assignment!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        if key.startswith("model."):
            name = key[len("model.") :]
            if name not in nested:
                raise ValueError(f"unknown model setting {key!r}; choose from {sorted(nested)}")
            config = replace(config, model=replace(config.model, **{name: value}))
        elif key in top:
            config = replace(config, **{key: value})
        else:
            raise ValueError(f"unknown training setting {key!r}; choose from {sorted(top)} or model.<setting>")
    return config

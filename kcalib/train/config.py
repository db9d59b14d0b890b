"""Training configuration and the presets ``paper`` and ``cpu-small``."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from kcalib.models.calibdnn import CalibDNNConfig


@dataclass
class TrainConfig:
    """Everything a training run depends on; saved in its checkpoints so ``--resume`` continues the same run.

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
    grad_clip: float = 0.0
    checkpoint_every: int = 0
    num_workers: int = 0
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    init_from: str | None = None

    def to_dict(self) -> dict:
        """Plain-dict form (the model configuration nested), as stored in checkpoints."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["model"] = {f.name: getattr(self.model, f.name) for f in fields(self.model)}
        return out

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """Inverse of :meth:`to_dict`."""
        data = dict(data)
        data["model"] = CalibDNNConfig(**data["model"])
        return cls(**data)


PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(),
    # Small enough to train on simulated data on 2 CPU cores in <= 30 minutes.
    "cpu-small": TrainConfig(
        # depth_encoding="inverse" was tried too (same command otherwise, 24 min): translation still not learned
        # (24.7 -> 24.4 cm) and rotation worse (2.11 vs 1.65 deg validation angle), so the preset keeps "linear".
        model=CalibDNNConfig(image_size=(96, 320), width=16, aggregation_pool=1, head_grid=(2, 5), densify_kernel=3),
        num_scenes=150,
        val_scenes=10,
        samples_per_epoch=4_000,
        val_samples=100,
        epochs=5,
        batch_size=8,
        lr_step=2,
        # The Chamfer term is in squared metres and dominates early, when predictions are far off; at this size a
        # lower weight and clipped gradients kept training stable (lambda_p = 4 without clipping diverged).
        lambda_p=1.0,
        grad_clip=10.0,
        num_workers=0,
        amp=False,
    ),
}


def preset(name: str, **overrides: object) -> TrainConfig:
    """Return a copy of preset ``name`` with ``overrides`` applied (unknown names raise ``ValueError``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return replace(PRESETS[name], **overrides)

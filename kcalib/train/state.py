"""The training state a run writes to ``last.pt`` and resumes from: it owns its file format."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

TRAIN_STATE_FORMAT = "kcalib.TrainState"


def save_atomic(obj: object, path: str | Path) -> None:
    """``torch.save`` to a temporary file renamed over ``path``, so a killed run never leaves half a file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


@dataclass
class TrainState:
    """Everything :func:`kcalib.train.train` needs to continue a run exactly where it stopped.

    Attributes:
        model: the model's checkpoint (:meth:`kcalib.CalibDNN.checkpoint`), so ``CalibDNN.load("last.pt")`` works.
        optimizer, scheduler: their ``state_dict()``.
        epoch, step_in_epoch, global_step: where the run is.
        rng: torch's CPU generator state (dropout, data order).
        config: the run's :meth:`kcalib.train.TrainConfig.to_dict`.
    """

    model: dict
    optimizer: dict
    scheduler: dict
    epoch: int
    step_in_epoch: int
    global_step: int
    rng: torch.Tensor
    config: dict

    def save(self, path: str | Path) -> None:
        """Write the state to ``path`` atomically (:func:`save_atomic`)."""
        save_atomic({"format": TRAIN_STATE_FORMAT, **asdict(self)}, path)

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> TrainState:
        """Read a state written by :meth:`save`.

        Raises:
            FileNotFoundError: naming the path.
            ValueError: when the file is not a kcalib training state.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"nothing to resume: {path} does not exist")
        raw = torch.load(path, map_location=map_location, weights_only=False)
        if not isinstance(raw, dict) or raw.get("format") != TRAIN_STATE_FORMAT:
            raise ValueError(f"{path} is not a kcalib training checkpoint")
        return cls(**{k: v for k, v in raw.items() if k != "format"})


__all__ = ["TRAIN_STATE_FORMAT", "TrainState", "save_atomic"]

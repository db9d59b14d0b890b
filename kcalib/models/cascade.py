"""Iterative refinement: several CalibDNN models trained on decreasing miscalibration ranges, applied in turn."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from torch import nn

from kcalib.geometry import Camera
from kcalib.models.calibdnn import CalibDNN, CalibDNNConfig

CASCADE_FORMAT = "kcalib.Cascade"


class Cascade(nn.Module):
    """Apply ``[model_0, ..., model_k]`` in order, each re-projecting the depth map with the current estimate.

    Stage ``i`` predicts ``dT_i`` from the depth map rendered with ``T_i``, and ``T_{i+1} = dT_i @ T_i``, so the
    result is ``dT_k ... dT_0 @ T_init``: the paper's ``T_pred^-1 = T_0^-1 T_1^-1 ...`` with ``T_i^-1 = dT_i``.
    Train the stages on decreasing ranges (large to small), each from the previous (``TrainConfig.init_from``).

    Args:
        models: the stages, first = trained on the largest range.

    Example:
        >>> from kcalib.models.calibdnn import CalibDNNConfig
        >>> cascade = Cascade([CalibDNN(CalibDNNConfig(image_size=(64, 192), width=8)) for _ in range(2)])
        >>> len(cascade)
        2
    """

    def __init__(self, models: Sequence[CalibDNN]) -> None:
        super().__init__()
        if len(models) == 0:
            raise ValueError("a Cascade needs at least one model")
        self.stages = nn.ModuleList(models)

    def __len__(self) -> int:
        return len(self.stages)

    @property
    def config(self) -> CalibDNNConfig:
        """The first stage's configuration: it sets the input size and preprocessing of the data fed in."""
        return self.stages[0].config

    def calibrate(
        self,
        image: torch.Tensor,
        pts: torch.Tensor,
        K: torch.Tensor | Camera,
        T_init: torch.Tensor,
        lengths: torch.Tensor | None = None,
        grad: bool = False,
        return_stages: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        """Calibrate through every stage; same arguments and result as :meth:`CalibDNN.calibrate`.

        With ``return_stages=True`` also returns the estimate after each stage.
        """
        T, history = T_init, []
        for stage in self.stages:
            T = stage.calibrate(image, pts, K, T, lengths=lengths, grad=grad)
            history.append(T)
        return (T, history) if return_stages else T

    def save(self, path: str | Path, overwrite: bool = False) -> None:
        """Write all stages (weights and configurations) to one file."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
        torch.save({"format": CASCADE_FORMAT, "stages": [s.checkpoint() for s in self.stages]}, path)

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> Cascade:
        """Rebuild a cascade written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"checkpoint not found: {path}")
        data = torch.load(path, map_location=map_location, weights_only=False)
        if data.get("format") != CASCADE_FORMAT:
            raise ValueError(f"{path}: not a Cascade checkpoint (format {data.get('format')!r})")
        return cls([CalibDNN.from_checkpoint(c) for c in data["stages"]])

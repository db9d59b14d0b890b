"""Loading a model or a cascade by path or by shipped name, and the default checkpoint."""

from __future__ import annotations

from pathlib import Path

import torch

from kcalib.models.calibdnn import CalibDNN
from kcalib.models.cascade import Cascade

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
# The late-fusion model: on real KITTI frames it beats the early-fusion cpu-small.pt (see MODEL_CARD.md).
DEFAULT_MODEL = CHECKPOINTS / "cpu-small-late.pt"


def load_model(path_or_name: str | Path | None = None) -> CalibDNN | Cascade:
    """Load a :class:`CalibDNN` or :class:`Cascade` checkpoint, whichever the file holds.

    Args:
        path_or_name: a checkpoint file, the name of a shipped one (``"cpu-small"``, ``"cpu-small-fine"``,
            ``"cpu-small-late"``), or ``None`` for :data:`DEFAULT_MODEL`.

    Raises:
        FileNotFoundError: naming the path, when there is no such checkpoint.

    Example:
        >>> load_model("cpu-small-late").config.image_size
        (96, 320)
    """
    path = DEFAULT_MODEL if path_or_name is None else Path(path_or_name)
    if not path.is_file() and (CHECKPOINTS / f"{path_or_name}.pt").is_file():
        path = CHECKPOINTS / f"{path_or_name}.pt"
    if not path.is_file():
        raise FileNotFoundError(f"model checkpoint not found: {path}")
    data = torch.load(path, map_location="cpu", weights_only=False)
    if isinstance(data, dict) and data.get("format") == "kcalib.Cascade":
        return Cascade.load(path)
    return CalibDNN.load(path)


def load_default_model() -> CalibDNN | Cascade:
    """Load the shipped default model (:data:`DEFAULT_MODEL`)."""
    return load_model(None)

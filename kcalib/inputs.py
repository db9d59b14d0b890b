"""The public boundary's conversions: images as PIL/OpenCV give them, and LiDAR intensities in any unit.

Every entry point that takes a user's image or cloud (:class:`kcalib.data.Frame`, :meth:`kcalib.CalibDNN.calibrate`)
passes it through here, so nothing downstream guesses a scale.
"""

from __future__ import annotations

import logging

import numpy as np
import torch

logger = logging.getLogger("kcalib")
_SAID: set[str] = set()


def as_image(image: object, name: str = "image") -> torch.Tensor:
    """Convert an image to a float tensor ``(3, H, W)`` (or ``(B, 3, H, W)``) in ``[0, 1]``.

    Accepted: torch tensors or numpy arrays, channels first ``(3, H, W)`` / ``(B, 3, H, W)`` or last ``(H, W, 3)`` /
    ``(B, H, W, 3)`` (what PIL, OpenCV and scikit-image give), ``uint8`` (divided by 255), ``uint16`` (by 65535)
    or floating point already in ``[0, 1]``. OpenCV's BGR order is not detected: convert it with
    ``image[..., ::-1]`` first.

    Raises:
        TypeError: for other types.
        ValueError: naming ``name``, for a float image outside ``[0, 1]`` (saying what to divide by) or a shape
            with no 3-channel axis.

    Example:
        >>> as_image(np.full((2, 4, 3), 255, dtype=np.uint8)).shape
        torch.Size([3, 2, 4])
    """
    if isinstance(image, np.ndarray):
        image = torch.from_numpy(np.ascontiguousarray(image))
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor or numpy array, got {type(image).__name__}")
    if image.dim() not in (3, 4):
        raise ValueError(f"{name} must have shape (3, H, W), (H, W, 3) or a batch of them, got {tuple(image.shape)}")
    channel_axis = image.dim() - 3
    if image.shape[channel_axis] != 3 and image.shape[-1] == 3:
        image = image.movedim(-1, channel_axis)
    if image.shape[channel_axis] != 3:
        raise ValueError(f"{name} must have 3 colour channels first or last, got shape {tuple(image.shape)}")
    if image.dtype == torch.uint8:
        return image.float() / 255.0
    if image.dtype == torch.uint16:
        return image.float() / 65535.0
    if not image.is_floating_point():
        raise ValueError(f"{name} has dtype {image.dtype}; give uint8, uint16 or floats in [0, 1]")
    low, high = float(image.min()), float(image.max())
    if low < -1e-3 or high > 1.0 + 1e-3:
        hint = "divide it by 255" if high <= 255.0 else "divide it by 65535" if high <= 65535.0 else "rescale it"
        raise ValueError(f"{name} holds floats in [{low:g}, {high:g}], but images must lie in [0, 1]: {hint}")
    return image


def normalize_intensity(points: torch.Tensor, name: str = "points") -> tuple[torch.Tensor, str]:
    """Bring the intensity column of ``(..., N, 4)`` points to ``[0, 1]``, detecting its unit from its range.

    ``0-1`` (KITTI) is kept; ``0-255`` (nuScenes, Ouster, Hesai, many PCDs) is divided by 255, ``0-65535`` by 65535,
    anything larger by its maximum; a constant column is kept and reported as ``"constant"``. Each unit found is
    logged once (logger ``"kcalib"``). Points with 3 columns come back unchanged as ``"none"``.

    Returns:
        ``(points, unit)``: the points (a new tensor when rescaled) and the unit found.

    Example:
        >>> pts = torch.tensor([[1.0, 2.0, 3.0, 0.0], [1.0, 2.0, 3.0, 200.0]])
        >>> normalize_intensity(pts)[0][:, 3], normalize_intensity(pts)[1]
        (tensor([0.0000, 0.7843]), '0-255')
    """
    if points.shape[-1] < 4 or points.shape[-2] == 0:
        return points, "none"
    intensity = points[..., 3]
    low, high = float(intensity.min()), float(intensity.max())
    if high == low:
        unit, divisor = "constant", 1.0
    elif low >= 0.0 and high <= 1.0:
        unit, divisor = "0-1", 1.0
    elif low >= 0.0 and high <= 255.0:
        unit, divisor = "0-255", 255.0
    elif low >= 0.0 and high <= 65535.0:
        unit, divisor = "0-65535", 65535.0
    else:
        unit, divisor = f"{low:g}-{high:g}", None
    if unit not in _SAID:
        _SAID.add(unit)
        if unit == "constant":
            logger.warning(
                "%s: the intensity is constant; the rig calibration and its check match the surfaces' incidence "
                "instead (the rotation only)",
                name,
            )
        elif unit != "0-1":
            logger.info("%s: intensity in %s, scaled to 0-1", name, unit)
    if divisor == 1.0:
        return points, unit
    out = points.clone()
    out[..., 3] = (intensity - (low if divisor is None else 0.0)) / (high - low if divisor is None else divisor)
    return out, unit

"""Edges to judge an alignment by: occluding contours of a LiDAR depth map and intensity edges of the image.

A LiDAR-camera extrinsic is right when the depth discontinuities of the projected scan (a pole in front of a wall,
a car's outline) fall on edges of the image. The depth edges here are the near side of each discontinuity, the
returns that occlude farther ones, which is where the image has its edge too.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.filters import canny

from kcalib._checks import check_depth_map


def depth_edges(depth: torch.Tensor, window: int = 7, min_jump_m: float = 1.0, min_ratio: float = 0.2) -> torch.Tensor:
    """Mark the returns of a sparse depth map that sit in front of a depth discontinuity.

    A pixel with a return is an edge when some return within ``window x window`` pixels is farther by more than
    ``max(min_jump_m, min_ratio * depth)``.

    Args:
        depth: ``(B, 1, H, W)`` depth in metres, 0 where there is no return (as :func:`kcalib.render.depth_map`).
        window: odd neighbourhood size in pixels.
        min_jump_m, min_ratio: the smallest discontinuity, absolute and relative to the depth.

    Returns:
        ``(B, 1, H, W)`` bool mask.

    Example:
        >>> depth = torch.zeros(1, 1, 5, 9)
        >>> depth[..., 2, 2], depth[..., 2, 4], depth[..., 2, 8] = 5.0, 20.0, 5.0
        >>> depth_edges(depth, window=5)[0, 0, 2].nonzero().flatten().tolist()
        [2]
    """
    check_depth_map(depth, "depth")
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be an odd number of pixels, got {window}")
    farthest = F.max_pool2d(depth, window, stride=1, padding=window // 2)
    jump = torch.clamp(min_ratio * depth, min=min_jump_m)
    return (depth > 0) & (farthest - depth > jump)


def image_edges(image: torch.Tensor, low: float = 0.15, high: float = 0.3, sigma: float = 2.0) -> torch.Tensor:
    """Canny edges of an image's grey level (kornia's Canny with hysteresis).

    Args:
        image: ``(B, 3, H, W)`` or ``(B, 1, H, W)`` in ``[0, 1]``.
        low, high: hysteresis thresholds of the gradient magnitude.
        sigma: Gaussian smoothing before the gradient, pixels.

    Returns:
        ``(B, 1, H, W)`` bool mask.

    Example:
        >>> image = torch.zeros(1, 3, 8, 8)
        >>> image[..., 4:] = 1.0
        >>> bool(image_edges(image)[0, 0, :, 3:5].any(dim=1).all())
        True
    """
    if image.dim() != 4 or image.shape[1] not in (1, 3):
        raise ValueError(f"image must have shape (B, 3, H, W) or (B, 1, H, W), got {tuple(image.shape)}")
    grey = image.mean(dim=1, keepdim=True) if image.shape[1] == 3 else image
    size = 2 * max(1, round(2 * sigma)) + 1
    _, edges = canny(grey, low, high, kernel_size=(size, size), sigma=(sigma, sigma))
    return edges > 0


__all__ = ["depth_edges", "image_edges"]

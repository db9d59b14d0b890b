"""Edges to judge an alignment by: occluding contours in a LiDAR scan and intensity edges of an image.

A LiDAR-camera extrinsic is right when the depth discontinuities of the scan (a pole in front of a wall, a car's
outline), projected with it, fall on edges of the image. The LiDAR edges here are the near side of each
discontinuity, found in the scan itself (so they do not depend on the pose), where the image has its edge too.
"""

from __future__ import annotations

import math

import torch
from kornia.filters import canny


def lidar_edge_points(
    points: torch.Tensor, min_jump_m: float = 0.5, beams: int = 64, columns: int = 2048
) -> torch.Tensor:
    """Return the LiDAR points on the near side of a depth discontinuity, found in the scan's range image.

    The scan is binned by elevation (``beams`` rows between its lowest and highest elevation) and azimuth
    (``columns``); a point is an edge point when a horizontal neighbour in the range image is at least
    ``min_jump_m`` farther. This does not depend on the order of the points in the file.

    Args:
        points: ``(N, 3|4)`` LiDAR points.
        min_jump_m: smallest range jump, metres.
        beams, columns: range-image size.

    Returns:
        ``(M, 3)`` edge points.

    Example:
        >>> azimuth = torch.deg2rad(torch.arange(-20.0, 20.0, 0.5))
        >>> rng = torch.where(azimuth.abs() < 0.1, 5.0, 20.0)  # a pole 5 m away before a wall at 20 m
        >>> ring = torch.stack([rng * azimuth.cos(), rng * azimuth.sin(), torch.zeros_like(rng)], 1)
        >>> lidar_edge_points(ring, beams=1, columns=360).norm(dim=1).unique()  # the pole's sides, not the wall
        tensor([5.])
    """
    xyz = points[:, :3].float()
    rng = xyz.norm(dim=1)
    elevation = torch.atan2(xyz[:, 2], xyz[:, :2].norm(dim=1))
    azimuth = torch.atan2(xyz[:, 1], xyz[:, 0])
    lo, hi = float(elevation.min()), float(elevation.max())
    row = ((elevation - lo) / max(hi - lo, 1e-6) * (beams - 1)).round().long()
    col = ((azimuth + math.pi) / (2 * math.pi) * columns).long().clamp(0, columns - 1)
    cell = row * columns + col
    image = torch.full((beams * columns,), math.inf).scatter_reduce(0, cell, rng, "amin")
    winner = image[cell] == rng
    grid = image.view(beams, columns)
    left, right = torch.roll(grid, 1, dims=1), torch.roll(grid, -1, dims=1)
    # An empty neighbouring cell (no return, or a gap in the binning) is not a discontinuity.
    jump = (torch.isfinite(left) & ((left - grid) >= min_jump_m)) | (
        torch.isfinite(right) & ((right - grid) >= min_jump_m)
    )
    jump &= torch.isfinite(grid)
    return xyz[winner & jump.view(-1)[cell]]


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


__all__ = ["image_edges", "lidar_edge_points"]

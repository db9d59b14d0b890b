"""A spinning LiDAR's own calibration: the elevation of its beams.

A spinning LiDAR's beam angles come from its factory calibration. When the laser block sits tilted in its housing,
every beam's elevation is off by one angle, and the scan is a cone raised or lowered about the sensor, not a rigid
motion of it. One camera looking forward can absorb that as a pitch of its extrinsic. Cameras looking every way
cannot: a rotation raises the front and lowers the back, and what they share is a vertical shift, so their rig
extrinsic ends up shifted and tilted. KITTI's HDL-64E scans are known to need their elevation raised by about
0.205 deg (KISS-ICP and IMLS-SLAM apply it). The nuScenes keyframe in ``../shared/data`` scores highest with +0.2 deg
(``docs/experiments.md``, "A LiDAR whose beams sit too low").
"""

from __future__ import annotations

import math

import torch

from kcalib._checks import check_float_tensor


def raise_elevation(points: torch.Tensor, degrees: float) -> torch.Tensor:
    """Raise every point's elevation about the LiDAR's origin by ``degrees``, keeping its range and azimuth.

    Args:
        points: ``(..., N, 3+)`` points in the LiDAR frame (z up); columns after the third (intensity, ring, ...)
            are kept as they are.
        degrees: the elevation added to every point (negative lowers them).

    Returns:
        ``(..., N, 3+)`` points of the same dtype. A point straight above or below the sensor keeps its place.

    Example:
        >>> p = torch.tensor([[10.0, 0.0, 0.0, 0.5]])
        >>> q = raise_elevation(p, 1.0)
        >>> [round(float(v), 4) for v in q[0]]
        [9.9985, 0.0, 0.1745, 0.5]
    """
    check_float_tensor(points, "points")
    if points.shape[-1] < 3:
        raise ValueError(f"points must have at least 3 columns (x, y, z), got shape {tuple(points.shape)}")
    if not math.isfinite(degrees):
        raise ValueError(f"degrees must be finite, got {degrees}")
    xyz = points[..., :3].double()
    horizontal = xyz[..., :2].norm(dim=-1)
    elevation = torch.atan2(xyz[..., 2], horizontal) + math.radians(degrees)
    elevation = elevation.clamp(-math.pi / 2, math.pi / 2)
    length = xyz.norm(dim=-1)
    # The horizontal direction of each point; straight up or down it is undefined, and such a point stays put.
    on_axis = horizontal < 1e-12
    direction = xyz[..., :2] / horizontal.clamp_min(1e-12)[..., None]
    raised = torch.cat(
        [direction * (length * elevation.cos())[..., None], (length * elevation.sin())[..., None]], dim=-1
    )
    raised = torch.where(on_axis[..., None], xyz, raised)
    return torch.cat([raised.to(points.dtype), points[..., 3:]], dim=-1)

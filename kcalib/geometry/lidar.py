"""What a LiDAR scan says beyond its points: its beams' elevation, and the surfaces it hit.

**The elevation of the beams.**

A spinning LiDAR's beam angles come from its factory calibration. When the laser block sits tilted in its housing,
every beam's elevation is off by one angle, and the scan is a cone raised or lowered about the sensor, not a rigid
motion of it. One camera looking forward can absorb that as a pitch of its extrinsic. Cameras looking every way
cannot: a rotation raises the front and lowers the back, and what they share is a vertical shift, so their rig
extrinsic ends up shifted and tilted. KITTI's HDL-64E scans are known to need their elevation raised by about
0.205 deg (KISS-ICP and IMLS-SLAM apply it). The nuScenes keyframe in ``../shared/data`` scores highest with +0.2 deg
(``docs/experiments.md``, "A LiDAR whose beams sit too low").

**The surfaces' incidence.** :func:`surface_incidence` is how squarely each return's surface faces the sensor: the
absolute cosine between the local plane's normal (from its nearest neighbours) and the ray. A road far ahead is hit at
a grazing angle, a wall across the street face on. It depends on the scene's shape alone, so it stands in for the
intensity of scans that have none, and lit surfaces of one orientation share a grey level in the image.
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


def surface_incidence(points: torch.Tensor, neighbours: int = 12) -> torch.Tensor:
    """How squarely each point's surface faces the LiDAR: ``|cos|`` of the angle between its normal and its ray.

    The normal is that of the plane fitted to the point and its nearest neighbours (the covariance's smallest
    eigenvector), found with :class:`scipy.spatial.cKDTree`.

    Args:
        points: ``(N, 3+)`` points in the LiDAR frame (the sensor at the origin); columns after the third are ignored.
        neighbours: points per plane fit, the point itself included (at least 3).

    Returns:
        ``(N,)`` float32 in ``[0, 1]``: 1 for a surface seen face on, near 0 at a grazing angle. Points at the origin,
        and every point of a cloud with fewer than ``neighbours`` points, get 0.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> wall = torch.cat([torch.full((400, 1), 10.0), torch.rand(400, 2, generator=g) * 4 - 2], 1)  # x = 10 m
        >>> floor = torch.cat([torch.rand(400, 2, generator=g) * 4 + 20, torch.full((400, 1), -1.7)], 1)  # far road
        >>> cos = surface_incidence(torch.cat([wall, floor]))
        >>> bool(cos[:400].min() > 0.9), bool(cos[400:].max() < 0.1)
        (True, True)
    """
    check_float_tensor(points, "points")
    if points.dim() != 2 or points.shape[1] < 3:
        raise ValueError(f"points must have shape (N, 3+), got {tuple(points.shape)}")
    if neighbours < 3:
        raise ValueError(f"neighbours must be >= 3, got {neighbours}")
    xyz = points[:, :3].detach().double()
    if len(xyz) < neighbours:
        return torch.zeros(len(xyz))
    from scipy.spatial import cKDTree  # imported here: scipy.spatial takes a while to import

    _, index = cKDTree(xyz.numpy()).query(xyz.numpy(), k=neighbours, workers=-1)
    patch = xyz[torch.from_numpy(index)]  # (N, k, 3)
    patch = patch - patch.mean(1, keepdim=True)
    _, vectors = torch.linalg.eigh(patch.transpose(1, 2) @ patch)
    normal = vectors[:, :, 0]  # eigenvalues ascend: the direction the patch is thinnest in
    ray = xyz / xyz.norm(dim=1, keepdim=True).clamp_min(1e-12)
    return (normal * ray).sum(1).abs().clamp(0.0, 1.0).float()

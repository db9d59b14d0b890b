"""Pinhole camera geometry: rigid transform of points, projection, back-projection.

Pixel convention (shared by :mod:`kcalib.render` and :func:`backproject_depth`): pixel centres lie on integer
coordinates, as in OpenCV and KITTI's calibration. The pixel in column ``j`` and row ``i`` has its centre at
``(u, v) = (j, i)`` and covers ``[j - 0.5, j + 0.5) x [i - 0.5, i + 0.5)``.
"""

from __future__ import annotations

import torch
from kornia.geometry.camera import project_points as kornia_project_points
from kornia.geometry.depth import depth_to_3d_v2

from kcalib._checks import (
    check_finite,
    check_float_tensor,
    check_intrinsics,
    check_same_batch,
    check_transform,
)


def transform_points(T: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
    """Apply rigid transforms to batches of points: ``p_a = R p_b + t``.

    Equivalent to :func:`kornia.geometry.linalg.transform_points` for rigid ``T``, without the homogeneous
    division (one fused ``baddbmm``; see ``benchmarks/geometry_ops.py`` for the ratio).

    Args:
        T: rigid transforms ``T_a_b`` of shape ``(B, 4, 4)`` (for example ``T_cam_lidar``).
        pts: points in frame ``b`` of shape ``(B, N, 3)``, or ``(B, N, 4)`` whose 4th channel (intensity) is ignored.

    Returns:
        Points in frame ``a``, shape ``(B, N, 3)``.

    Example:
        >>> T = torch.eye(4)[None].clone()
        >>> T[0, :3, 3] = torch.tensor([1.0, 0.0, 0.0])
        >>> transform_points(T, torch.zeros(1, 2, 3))
        tensor([[[1., 0., 0.],
                 [1., 0., 0.]]])
    """
    check_transform(T, "T")
    check_float_tensor(pts, "pts")
    if T.dim() != 3:
        raise ValueError(f"T must have shape (B, 4, 4), got shape {tuple(T.shape)}")
    if pts.dim() != 3 or pts.shape[-1] not in (3, 4):
        raise ValueError(f"pts must have shape (B, N, 3) or (B, N, 4), got shape {tuple(pts.shape)}")
    check_same_batch("T", T, "pts", pts)
    xyz = pts[..., :3]
    return torch.baddbmm(T[:, None, :3, 3], xyz, T[:, :3, :3].transpose(1, 2))


def project_points(
    pts_cam: torch.Tensor, K: torch.Tensor, min_depth: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project camera-frame points to pixels, masking points at or behind the camera.

    :func:`kornia.geometry.camera.project_points` divides by ``z`` whatever its sign, so a point behind the camera
    lands mirrored inside the image. Here such points are marked invalid and their pixel coordinates are NaN, so
    that using them by mistake is loud. The gradient is finite for every point (invalid points get zero gradient).

    Args:
        pts_cam: points in the camera frame (x right, y down, z forward) of shape ``(B, N, 3)``.
        K: camera matrices of shape ``(B, 3, 3)``.
        min_depth: points with ``z <= min_depth`` (metres) are invalid.

    Returns:
        ``(uv, z, valid)``: pixel coordinates ``(B, N, 2)`` as ``(u, v) = (column, row)`` with pixel centres on
        integers (NaN where invalid), depths ``z`` ``(B, N)``, and the boolean mask ``valid`` ``(B, N)``.
        Points outside the image are still valid here: the image size is not known to this function.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 50.0], [0.0, 100.0, 25.0], [0.0, 0.0, 1.0]]])
        >>> uv, z, valid = project_points(torch.tensor([[[0.0, 0.0, 2.0], [0.0, 0.0, -2.0]]]), K)
        >>> uv
        tensor([[[50., 25.],
                 [nan, nan]]])
        >>> valid
        tensor([[ True, False]])
    """
    check_float_tensor(pts_cam, "pts_cam")
    if pts_cam.dim() != 3 or pts_cam.shape[-1] != 3:
        raise ValueError(f"pts_cam must have shape (B, N, 3), got shape {tuple(pts_cam.shape)}")
    check_intrinsics(K, "K")
    if K.dim() != 3:
        raise ValueError(f"K must have shape (B, 3, 3), got shape {tuple(K.shape)}")
    check_same_batch("pts_cam", pts_cam, "K", K)
    z = pts_cam[..., 2]
    valid = z > min_depth
    safe = torch.where(valid[..., None], pts_cam, torch.ones_like(pts_cam))
    uv = kornia_project_points(safe, K[:, None])
    uv = torch.where(valid[..., None], uv, torch.full_like(uv, float("nan")))
    return uv, z, valid


def lidar_to_pixels(
    pts: torch.Tensor, K: torch.Tensor, T_cam_lidar: torch.Tensor, min_depth: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project LiDAR points straight to pixels with one fused product ``K [R | t]``.

    The same result as :func:`transform_points` followed by :func:`project_points` (tested), in one ``baddbmm``
    instead of two products and a homogeneous division per stage: this is the hot path of the depth-map renderers.
    Inputs are not validated here; the public callers validate them once.

    Args:
        pts: LiDAR points of shape ``(B, N, 3)`` or ``(B, N, 4)`` (the 4th channel is ignored).
        K: camera matrices of shape ``(B, 3, 3)``.
        T_cam_lidar: extrinsics mapping LiDAR points into the camera frame, shape ``(B, 4, 4)``.
        min_depth: points with camera depth ``z <= min_depth`` are invalid.

    Returns:
        ``(uv, z, valid)``: pixel coordinates ``(B, N, 2)`` (pixel centres on integers; undefined where invalid,
        never NaN-checked), camera depths ``(B, N)``, and the mask ``valid = z > min_depth`` ``(B, N)``.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 50.0], [0.0, 100.0, 25.0], [0.0, 0.0, 1.0]]])
        >>> uv, z, valid = lidar_to_pixels(torch.tensor([[[0.0, 0.0, 2.0]]]), K, torch.eye(4)[None])
        >>> uv, z
        (tensor([[[50., 25.]]]), tensor([[2.]]))
    """
    P = K.to(pts.dtype) @ T_cam_lidar[:, :3, :].to(pts.dtype)
    # Channels-first product (B, 3, N): measured 4-7x faster than (B, N, 3) @ (3, 3) for a 120k-point scan.
    uvw = torch.baddbmm(P[:, :, 3:], P[:, :, :3], pts[..., :3].transpose(1, 2))
    z = uvw[:, 2]
    valid = z > min_depth
    z_safe = torch.where(valid, z, torch.ones_like(z))
    return (uvw[:, :2] / z_safe[:, None]).transpose(1, 2), z, valid


def backproject_depth(depth: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Back-project the valid pixels of depth maps to camera-frame point clouds.

    Uses :func:`kornia.geometry.depth.depth_to_3d_v2` with this module's pixel convention (centres on integers).
    Pixels with depth ``<= 0`` (no return) are dropped; the clouds are packed to the front and zero-padded to the
    largest count, in row-major pixel order. The points are differentiable with respect to ``depth``.

    Args:
        depth: depth maps in metres of shape ``(B, 1, H, W)``; 0 means no return.
        K: camera matrices of shape ``(B, 3, 3)``.

    Returns:
        ``(points, lengths)``: camera-frame points ``(B, M, 3)`` with ``M`` the largest number of valid pixels,
        and ``lengths`` ``(B,)`` (int64), the number of valid points of each cloud.

    Example:
        >>> K = torch.tensor([[[10.0, 0.0, 1.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]]])
        >>> depth = torch.zeros(1, 1, 3, 3)
        >>> depth[0, 0, 1, 1] = 5.0
        >>> points, lengths = backproject_depth(depth, K)
        >>> points, lengths
        (tensor([[[0., 0., 5.]]]), tensor([1]))
    """
    check_float_tensor(depth, "depth")
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must have shape (B, 1, H, W), got shape {tuple(depth.shape)}")
    check_finite(depth, "depth")
    check_intrinsics(K, "K")
    if K.dim() != 3:
        raise ValueError(f"K must have shape (B, 3, 3), got shape {tuple(K.shape)}")
    check_same_batch("depth", depth, "K", K)
    batch = depth.shape[0]
    xyz = depth_to_3d_v2(depth[:, 0], K.to(depth.dtype)).reshape(batch, -1, 3)
    valid = (depth > 0).reshape(batch, -1)
    lengths = valid.sum(dim=1)
    n_max = int(lengths.max()) if batch else 0
    # A stable sort of the "invalid" flags moves the valid pixels to the front, keeping their order.
    order = torch.sort((~valid).to(torch.uint8), dim=1, stable=True).indices[:, :n_max]
    points = torch.gather(xyz, 1, order[..., None].expand(-1, -1, 3))
    keep = torch.arange(n_max, device=depth.device)[None, :] < lengths[:, None]
    return points * keep[..., None].to(points.dtype), lengths


def scale_intrinsics(K: torch.Tensor, from_size: tuple[int, int], to_size: tuple[int, int]) -> torch.Tensor:
    """Camera matrices for an image resized from ``from_size`` to ``to_size`` (both ``(H, W)``).

    With pixel centres on integers a pixel coordinate maps as ``u' = s_x (u + 1/2) - 1/2`` with ``s_x = W' / W``,
    so ``f_x' = s_x f_x`` and ``c_x' = s_x (c_x + 1/2) - 1/2`` (likewise in y).

    Args:
        K: camera matrices ``(*, 3, 3)``.
        from_size: original ``(H, W)``.
        to_size: new ``(H', W')``.

    Returns:
        Scaled camera matrices ``(*, 3, 3)``.

    Example:
        >>> K = torch.tensor([[8.0, 0.0, 3.5], [0.0, 8.0, 1.5], [0.0, 0.0, 1.0]])
        >>> scale_intrinsics(K, (4, 8), (2, 4))
        tensor([[4.0000, 0.0000, 1.5000],
                [0.0000, 4.0000, 0.5000],
                [0.0000, 0.0000, 1.0000]])
    """
    check_intrinsics(K, "K")
    sy, sx = to_size[0] / from_size[0], to_size[1] / from_size[1]
    scale = torch.tensor([sx, sy], dtype=K.dtype, device=K.device)
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] * sx
    out[..., 1, 1] = K[..., 1, 1] * sy
    out[..., :2, 2] = scale * (K[..., :2, 2] + 0.5) - 0.5
    return out

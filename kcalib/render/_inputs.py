"""Validation and batching of the (points, K, T_cam_lidar) triple shared by the depth-map renderers."""

from __future__ import annotations

import torch

from kcalib._checks import (
    check_finite,
    check_image_size,
    check_intrinsics,
    check_lengths,
    check_points,
    check_transform,
    valid_mask_from_lengths,
)
from kcalib.geometry.camera import Camera


def _add_batch_dim(x: object, unbatched_dims: int) -> object:
    return x[None] if isinstance(x, torch.Tensor) and x.dim() == unbatched_dims else x


def prepare_render_inputs(
    pts: torch.Tensor,
    K: torch.Tensor | Camera,
    T_cam_lidar: torch.Tensor,
    image_size: tuple[int, int],
    lengths: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple[int, int], torch.Tensor | None, bool]:
    """Check the renderer inputs and add a batch dimension to an unbatched frame.

    Returns:
        ``(pts (B, N, C), K, T (B, 4, 4), (H, W), point_mask (B, N) or None for all points, unbatched)`` with ``K``
        a ``(B, 3, 3)`` tensor, or a :class:`~kcalib.geometry.Camera` batched to ``B`` when one was given.
    """
    unbatched = isinstance(pts, torch.Tensor) and pts.dim() == 2
    if unbatched:
        pts = pts[None]
        K = K if isinstance(K, Camera) else _add_batch_dim(K, 2)
        T_cam_lidar = _add_batch_dim(T_cam_lidar, 2)
        lengths = _add_batch_dim(lengths, 0)
    pts = check_points(pts, "pts")
    if isinstance(K, Camera):
        K = K.batched(pts.shape[0])
        K_matrix = K.K
    else:
        K = K_matrix = check_intrinsics(K, "K")
    T_cam_lidar = check_transform(T_cam_lidar, "T_cam_lidar")
    hw = check_image_size(image_size)
    batch, n_max = pts.shape[:2]
    if n_max == 0:
        raise ValueError(f"pts holds no points (shape {tuple(pts.shape)}); a depth map needs at least one")
    for name, x in (("K", K_matrix), ("T_cam_lidar", T_cam_lidar)):
        if x.dim() != 3 or x.shape[0] != batch:
            raise ValueError(f"{name} must have batch size {batch} like pts, got shape {tuple(x.shape)}")
    lengths = check_lengths(lengths, batch, n_max)
    mask = None if lengths is None else valid_mask_from_lengths(lengths, batch, n_max, pts.device)
    check_finite(pts, "pts", mask)
    return pts, K, T_cam_lidar, hw, mask, unbatched

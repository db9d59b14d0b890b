"""Reprojection flow of a depth map under a rigid motion, and the motion that best explains a flow field.

A depth map rendered with a wrong extrinsic is off from the image by a per-pixel displacement, the *reprojection
flow* of the correction: each valid pixel, back-projected with its depth, moved by the correction and projected again.
:func:`reprojection_flow` computes it (the supervision of a flow-predicting network); :func:`pose_from_flow` inverts
it, solving for the rigid correction whose reprojection flow is closest to a predicted one (weighted Gauss-Newton on
the reprojection residual, differentiable w.r.t. the flow and the weights). Translation enters the flow divided by
depth, so the solver weighs near structure exactly as the geometry does, which a regression head must learn.
"""

from __future__ import annotations

import torch
from kornia.geometry.depth import depth_to_3d_v2

from kcalib._checks import check_float_tensor, check_intrinsics, check_same_batch, check_transform
from kcalib.geometry.se3 import vec_to_transform


def _check_depth_and_K(depth: torch.Tensor, K: torch.Tensor) -> None:
    check_float_tensor(depth, "depth")
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must have shape (B, 1, H, W), got shape {tuple(depth.shape)}")
    check_intrinsics(K, "K")
    if K.dim() != 3:
        raise ValueError(f"K must have shape (B, 3, 3), got shape {tuple(K.shape)}")
    check_same_batch("depth", depth, "K", K)


def _pixel_grid(depth: torch.Tensor) -> torch.Tensor:
    """Pixel centres ``(H, W, 2)`` as ``(u, v)`` (this package's convention: centres on integers)."""
    h, w = depth.shape[-2:]
    v, u = torch.meshgrid(torch.arange(h, dtype=depth.dtype, device=depth.device),
                          torch.arange(w, dtype=depth.dtype, device=depth.device), indexing="ij")  # fmt: skip
    return torch.stack([u, v], dim=-1)


def _project(P: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """``P (B, N, 3)`` -> pixels ``(B, N, 2)``; depths are clamped to 1 mm (callers mask points behind the camera)."""
    z = P[..., 2:3].clamp_min(1e-3)
    fx, fy, cx, cy = (K[:, None, i, j] for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    return torch.stack([fx * P[..., 0] / z[..., 0] + cx, fy * P[..., 1] / z[..., 0] + cy], dim=-1)


def reprojection_flow(depth: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Displacement of every valid pixel of a depth map when its 3D point is moved by ``T``.

    Args:
        depth: camera-frame depth maps ``(B, 1, H, W)`` in metres (0 = no return).
        K: camera matrices ``(B, 3, 3)``.
        T: rigid motions ``(B, 4, 4)`` applied to the back-projected points (e.g. the true correction ``T_target``
            of a miscalibrated depth map).

    Returns:
        ``(flow (B, 2, H, W), valid (B, 1, H, W) bool)``: ``(du, dv)`` in pixels, 0 where the pixel has no depth or
        its moved point is behind the camera.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 2.0], [0.0, 100.0, 2.0], [0.0, 0.0, 1.0]]])
        >>> T = torch.eye(4)[None].clone()
        >>> T[0, 0, 3] = 0.1  # 10 cm to the right at 10 m: one pixel
        >>> flow, valid = reprojection_flow(torch.full((1, 1, 5, 5), 10.0), K, T)
        >>> flow[0, :, 2, 2]
        tensor([1., 0.])
    """
    _check_depth_and_K(depth, K)
    check_transform(T, "T")
    check_same_batch("depth", depth, "T", T)
    b, _, h, w = depth.shape
    K, T = K.to(depth.dtype), T.to(depth.dtype)
    P = depth_to_3d_v2(depth[:, 0], K).reshape(b, -1, 3)
    moved = P @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]
    valid = (depth.reshape(b, -1) > 0) & (moved[..., 2] > 1e-3)
    flow = _project(moved, K) - _pixel_grid(depth).reshape(1, -1, 2)
    flow = torch.where(valid[..., None], flow, torch.zeros_like(flow))
    return flow.transpose(1, 2).reshape(b, 2, h, w), valid.reshape(b, 1, h, w)


def pose_from_flow(
    depth: torch.Tensor,
    K: torch.Tensor,
    flow: torch.Tensor,
    weight: torch.Tensor,
    iterations: int = 4,
    damping: float = 1e-4,
    stride: int = 1,
) -> torch.Tensor:
    """Solve for the rigid motion ``T`` whose reprojection flow best matches ``flow``: ``argmin sum w |f_T - f|^2``.

    Gauss-Newton from the identity on the reprojection residual of every pixel with depth, with a left-multiplied
    update ``T <- exp(delta) T``; every step is a batched 6x6 solve, so the result is differentiable w.r.t. ``flow``
    and ``weight`` (and ``depth``). Needs points at several depths to separate translation from rotation.

    Args:
        depth: camera-frame depth maps ``(B, 1, H, W)`` in metres (0 = no return; those pixels are ignored).
        K: camera matrices ``(B, 3, 3)``.
        flow: target displacements ``(B, 2, H, W)`` in pixels.
        weight: per-pixel weights ``(B, 1, H, W)``, >= 0.
        iterations: Gauss-Newton steps (from 8 deg and 0.25 m: 3 steps leave about 2 mm, 4 about 0.3 mm).
        damping: Levenberg damping, relative to the mean diagonal of the normal equations.
        stride: use every ``stride``-th pixel in each direction (a dense flow is smooth; 2 is 4x cheaper).

    Returns:
        ``T (B, 4, 4)`` with ``reprojection_flow(depth, K, T) ~ flow``.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 15.5], [0.0, 100.0, 15.5], [0.0, 0.0, 1.0]]])
        >>> depth = 5.0 + 10.0 * torch.rand(1, 1, 32, 32)
        >>> T = torch.eye(4)[None].clone()
        >>> T[0, :3, 3] = torch.tensor([0.1, -0.05, 0.2])
        >>> flow, valid = reprojection_flow(depth, K, T)
        >>> pose_from_flow(depth, K, flow, valid.float())[0, :3, 3].round(decimals=4)
        tensor([ 0.1000, -0.0500,  0.2000])
    """
    _check_depth_and_K(depth, K)
    check_float_tensor(flow, "flow")
    check_float_tensor(weight, "weight")
    if flow.shape != (depth.shape[0], 2, *depth.shape[2:]):
        raise ValueError(
            f"flow must have shape (B, 2, H, W) matching depth {tuple(depth.shape)}, got {tuple(flow.shape)}"
        )
    if weight.shape != depth.shape:
        raise ValueError(f"weight must have the shape of depth {tuple(depth.shape)}, got {tuple(weight.shape)}")
    if iterations < 1 or stride < 1:
        raise ValueError(f"iterations and stride must be >= 1, got {iterations} and {stride}")
    b = depth.shape[0]
    K = K.to(depth.dtype)
    P = depth_to_3d_v2(depth[:, 0], K)[:, ::stride, ::stride].reshape(b, -1, 3)
    grid = _pixel_grid(depth)[::stride, ::stride].reshape(1, -1, 2)
    target = grid + flow[..., ::stride, ::stride].reshape(b, 2, -1).transpose(1, 2)
    w = torch.where(depth > 0, weight, torch.zeros_like(weight))[..., ::stride, ::stride].reshape(b, -1, 1, 1)
    fx, fy = K[:, 0, 0, None], K[:, 1, 1, None]
    T = torch.eye(4, dtype=depth.dtype, device=depth.device).expand(b, 4, 4)
    for _ in range(iterations):
        moved = P @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]
        x, y, z = moved[..., 0], moved[..., 1], moved[..., 2].clamp_min(1e-3)
        residual = _project(moved, K) - target  # (B, N, 2)
        # d(u, v) / d(omega, tau) for the left perturbation moved -> moved + omega x moved + tau.
        zeros = torch.zeros_like(x)
        j_u = torch.stack([-fx * x * y / z**2, fx * (1 + x**2 / z**2), -fx * y / z, fx / z, zeros, -fx * x / z**2], -1)
        j_v = torch.stack([-fy * (1 + y**2 / z**2), fy * x * y / z**2, fy * x / z, zeros, fy / z, -fy * y / z**2], -1)
        J = torch.stack([j_u, j_v], dim=-2)  # (B, N, 2, 6)
        wJ = w * J
        H = torch.einsum("bnki,bnkj->bij", wJ, J)
        g = torch.einsum("bnki,bnk->bi", wJ, residual)
        scale = H.diagonal(dim1=-2, dim2=-1).mean(-1, keepdim=True).clamp_min(1e-12)
        H = H + torch.diag_embed(damping * scale.expand(-1, 6))
        delta = -torch.linalg.solve(H, g)
        T = vec_to_transform(delta[:, :3], delta[:, 3:]) @ T
    return T


__all__ = ["pose_from_flow", "reprojection_flow"]

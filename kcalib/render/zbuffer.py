"""Hard z-buffered depth maps, the paper's max-pool densification, and the window maximum/minimum behind it.

Pixel convention: pixel centres on integer coordinates (see :mod:`kcalib.geometry.camera`); a point at
``(u, v)`` falls in column ``floor(u + 0.5)`` and row ``floor(v + 0.5)``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from kcalib._checks import check_depth_map
from kcalib.geometry.camera import Camera, lidar_to_pixels
from kcalib.render._inputs import prepare_render_inputs


def depth_map(
    pts: torch.Tensor,
    K: torch.Tensor | Camera,
    T_cam_lidar: torch.Tensor,
    image_size: tuple[int, int],
    lengths: torch.Tensor | None = None,
    min_depth: float = 1e-3,
) -> torch.Tensor:
    """Render sparse depth maps with a hard z-buffer: in each pixel the nearest point wins.

    Points are taken to the camera with ``T_cam_lidar``, projected with ``K``, and each pixel keeps the smallest
    camera depth ``z`` of the points that land in it. Points at or behind the camera (``z <= min_depth``), outside
    the image, or beyond ``lengths`` are not drawn. The points that land are compacted (``nonzero`` +
    ``index_select``) and reduced with one ``scatter_reduce(amin)``; ``benchmarks/geometry_ops.py`` compares it with
    numpy's ``np.minimum.at``. The result is not differentiable (see :func:`kcalib.render.soft_depth_map`).

    Args:
        pts: LiDAR points of shape ``(B, N, 3)`` or ``(B, N, 4)`` (x, y, z, intensity), or one cloud ``(N, 3|4)``.
        K: camera matrices of shape ``(B, 3, 3)`` (or ``(3, 3)``), or a :class:`~kcalib.geometry.Camera` with lens
            distortion.
        T_cam_lidar: extrinsics mapping LiDAR points into the camera frame, ``(B, 4, 4)`` (or ``(4, 4)``).
        image_size: ``(H, W)`` in pixels.
        lengths: number of valid points of each padded cloud, ``(B,)``; ``None`` means all ``N``.
        min_depth: smallest camera depth drawn, metres.

    Returns:
        Depth maps in metres of shape ``(B, 1, H, W)`` (``(1, H, W)`` for one cloud), 0 where no point lands.

    Raises:
        ValueError: on malformed shapes, a non-rigid ``T_cam_lidar``, a singular ``K``, or NaN/inf points.

    Example:
        >>> K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]])
        >>> pts = torch.tensor([[0.0, 0.0, 5.0], [0.0, 0.0, 3.0], [1.0, 0.0, 10.0]])
        >>> depth_map(pts, K, torch.eye(4), (2, 4))
        tensor([[[ 0.,  0.,  0.,  0.],
                 [ 0.,  0.,  3., 10.]]])
    """
    pts, K, T, (height, width), mask, unbatched = prepare_render_inputs(pts, K, T_cam_lidar, image_size, lengths)
    batch, n_max = pts.shape[:2]
    with torch.no_grad():
        uv, z, valid = lidar_to_pixels(pts, K, T, min_depth)
        u, v = uv.unbind(-1)
        inside = valid & (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)
        if mask is not None:
            inside &= mask
        pixel = (v + 0.5).floor_().mul_(width).add_((u + 0.5).floor_()).to(torch.int64)
        n_pixels = height * width
        pixel += torch.arange(batch, device=pts.device)[:, None] * n_pixels
        # Compact to the points that land in the image (typically ~20% of a 360-degree scan), then one scatter.
        keep = inside.view(-1).nonzero().squeeze(1)
        buffer = torch.zeros(batch * n_pixels, dtype=pts.dtype, device=pts.device)
        buffer.scatter_reduce_(
            0, pixel.view(-1).index_select(0, keep), z.reshape(-1).index_select(0, keep), "amin", include_self=False
        )
        out = buffer.view(batch, 1, height, width)
    return out[0] if unbatched else out


def densify_depth(depth: torch.Tensor, kernel_size: int = 5, mode: str = "max") -> torch.Tensor:
    """Densify a sparse depth map by pooling, the paper's "semi-sparse" input.

    ``mode="max"`` is the paper's max-pooling: every pixel takes the largest depth in its ``k x k`` window. Where a
    near object stands in front of a far background, the far depth wins, so foreground objects shrink by about
    ``k // 2`` pixels at their borders and thin structures (poles) can vanish. ``mode="min"`` pools the nearest
    valid depth instead (empty pixels ignored), which grows the foreground like a z-buffer would; it is offered for
    comparison, not measured better. Both keep 0 where the window holds no return.

    Args:
        depth: depth maps of shape ``(B, 1, H, W)`` in metres, 0 = no return.
        kernel_size: odd window size ``k >= 1``.
        mode: ``"max"`` (paper) or ``"min"`` (nearest valid depth).

    Returns:
        Densified depth maps of shape ``(B, 1, H, W)``.

    Example:
        >>> d = torch.zeros(1, 1, 3, 3)
        >>> d[0, 0, 1, 1] = 4.0
        >>> densify_depth(d, kernel_size=3)
        tensor([[[[4., 4., 4.],
                  [4., 4., 4.],
                  [4., 4., 4.]]]])
    """
    check_depth_map(depth, "depth")
    if not isinstance(kernel_size, int) or kernel_size < 1 or kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be an odd positive integer, got {kernel_size!r}")
    if mode == "max":
        return window_max(depth, kernel_size)
    if mode == "min":
        far = torch.where(depth > 0, depth, torch.full_like(depth, math.inf))
        nearest = window_min(far, kernel_size)
        return torch.where(torch.isfinite(nearest), nearest, torch.zeros_like(nearest))
    raise ValueError(f'mode must be "max" or "min", got {mode!r}')


def window_max(x: torch.Tensor, kernel_size: int | tuple[int, int]) -> torch.Tensor:
    """Largest value in the ``kh x kw`` window centred on every pixel: ``F.max_pool2d`` at stride 1, same size.

    The window is taken one axis after the other, as a running maximum over shifted views. On a CPU this is
    20-30 times faster than ``F.max_pool2d`` on one 1242x375 channel (``benchmarks/geometry_ops.py``); the cost
    grows with ``kh + kw``, so it suits the small windows used here. At the borders the window holds only the
    pixels inside the image. Differentiable: where several pixels share the maximum, they share its gradient.

    Args:
        x: floating tensor ``(..., H, W)``.
        kernel_size: odd window size ``k`` or ``(kh, kw)``.

    Returns:
        ``(..., H, W)``, the same dtype and device as ``x``.

    Example:
        >>> window_max(torch.tensor([[0.0, 1.0, 0.0, 0.0, 3.0]]), (1, 3))
        tensor([[1., 1., 1., 3., 3.]])
    """
    return _window_extreme(x, kernel_size, "max")


def window_min(x: torch.Tensor, kernel_size: int | tuple[int, int]) -> torch.Tensor:
    """Smallest value in the ``kh x kw`` window centred on every pixel; see :func:`window_max`.

    Args:
        x: floating tensor ``(..., H, W)``; ``inf`` marks an empty pixel that never wins.
        kernel_size: odd window size ``k`` or ``(kh, kw)``.

    Returns:
        ``(..., H, W)``, the same dtype and device as ``x``.

    Example:
        >>> window_min(torch.tensor([[5.0, float("inf"), 2.0]]), (1, 3))
        tensor([[5., 2., 2.]])
    """
    return _window_extreme(x, kernel_size, "min")


def _window_extreme(x: torch.Tensor, kernel_size: int | tuple[int, int], kind: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor) or not x.is_floating_point() or x.dim() < 2:
        got = f"{x.dtype} tensor of shape {tuple(x.shape)}" if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"x must be a floating tensor (..., H, W), got {got}")
    sizes = (kernel_size, kernel_size) if isinstance(kernel_size, int) else tuple(kernel_size)
    if len(sizes) != 2 or any(not isinstance(k, int) or k < 1 or k % 2 == 0 for k in sizes):
        raise ValueError(f"kernel_size must be an odd positive integer or a pair of them, got {kernel_size!r}")
    pick = torch.maximum if kind == "max" else torch.minimum
    fill = -math.inf if kind == "max" else math.inf
    out = x
    for dim, k in ((-1, sizes[1]), (-2, sizes[0])):
        if k == 1:
            continue
        r = k // 2
        padding = (r, r) if dim == -1 else (0, 0, r, r)
        padded = F.pad(out, padding, value=fill)
        n = out.shape[dim]
        out = padded.narrow(dim, 0, n)
        for shift in range(1, k):
            out = pick(out, padded.narrow(dim, shift, n))
    return out

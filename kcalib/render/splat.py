"""Soft differentiable splatting rasterizer: depth maps with gradients w.r.t. the pose and the points.

Each point that projects near the image splats onto a ``k x k`` stencil of pixels around it. Per axis, the weight
of a pixel whose centre is at offset ``d`` (pixels) from the point is the pixel's box ``[-1/2, 1/2]`` blurred by a
logistic of scale ``sigma``, windowed by a raised cosine, and normalised over the stencil (separable in u and v):

    ``w(d) ~ (sigmoid((d + 1/2) / sigma) - sigmoid((d - 1/2) / sigma)) * cos^2(pi d / k)``.

The window is zero on the stencil's edge, so the weights are continuous (C1) in the point's sub-pixel position even
when the stencil moves by a pixel. The blurred box is flat inside the pixel and falls off like
``exp(-distance / sigma)`` outside it, so as ``sigma -> 0`` a point's weight becomes the indicator of the pixel it
lands in (pixel centres on integers, as :func:`kcalib.render.depth_map`). Pixels blend the points that touch them
with a softmin over depth,

    ``depth = sum_i a_i z_i / sum_i a_i``,   ``a_i = w_i exp(-z_i / tau)``,

scaled by their soft coverage ``alpha = 1 - prod_i (1 - w_i)``, so uncovered pixels go to 0 as in the hard z-buffer.
With ``sigma -> 0`` faster than ``tau -> 0`` (``sigma / tau -> 0``, so that a nearer point of the next pixel cannot
win) the output approaches the hard depth map. Memory is ``O(N k^2)``: only the stencil taps are stored, never an
``N x H x W`` tensor.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from kcalib.geometry.camera import Camera, lidar_to_pixels
from kcalib.render._inputs import prepare_render_inputs

_WINDOW_TINY = 1e-30  # floor of the window term, keeps log() finite where the window is exactly zero


def _axis_weights(coord: torch.Tensor, stencil: int, sigma: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-axis stencil of points at ``coord (M,)``.

    Returns:
        ``first`` (M,) int64, the first tap's pixel index; ``log_w`` (M, k), the normalised log-weights; and
        ``dlog_w`` (M, k), the derivative of the *unnormalised* log-weight w.r.t. ``coord`` (0 where clamped).
    """
    first = torch.floor(coord) - (stencil // 2 - 1)
    offset = coord[:, None] - (first[:, None] + torch.arange(stencil, dtype=coord.dtype, device=coord.device))
    # log(box * logistic) in closed form: with x1 = (d + 1/2)/s, x2 = (d - 1/2)/s,
    # sigmoid(x1) - sigmoid(x2) = exp(-x2) (1 - exp(-1/s)) / ((1 + exp(-x1)) (1 + exp(-x2))).
    x1, x2 = (offset + 0.5) / sigma, (offset - 0.5) / sigma
    log_box = -x2 + math.log(-math.expm1(-1.0 / sigma)) - F.softplus(-x1) - F.softplus(-x2)
    angle = offset * (math.pi / stencil)
    window = torch.cos(angle).square()
    clamped = window < _WINDOW_TINY
    log_w = log_box + torch.log(window.clamp_min(_WINDOW_TINY))
    log_w = log_w - torch.logsumexp(log_w, dim=1, keepdim=True)
    dlog_box = (torch.sigmoid(-x1) + torch.sigmoid(-x2) - 1.0) / sigma
    dlog_w = (dlog_box - (2.0 * math.pi / stencil) * torch.tan(angle)).masked_fill(clamped, 0.0)
    return first.to(torch.int64), log_w, dlog_w


class _SoftSplat(torch.autograd.Function):
    """Splat points given by pixel coordinates and depths; forward and backward written out for speed.

    Inputs are the compacted near-image points ``u, v, z (M,)``, their frame index ``frame (M,)``, and the settings.
    Out-of-image taps point at pixel 0 with a weight of exactly 0 (logit -inf), so every buffer is image-sized and
    the backward pass gathers without masking.
    """

    @staticmethod
    def forward(ctx, u, v, z, frame, batch, height, width, sigma, tau, stencil):  # noqa: D102
        k2 = stencil * stencil
        n_pixels = batch * height * width
        col0, log_wx, dlog_wx = _axis_weights(u, stencil, sigma)
        row0, log_wy, dlog_wy = _axis_weights(v, stencil, sigma)
        offsets = torch.arange(stencil, device=u.device)
        cols = col0[:, None] + offsets  # (M, k)
        rows = row0[:, None] + offsets
        in_image = ((rows >= 0) & (rows < height))[:, :, None] & ((cols >= 0) & (cols < width))[:, None, :]
        pixel = (rows[:, :, None] * width + cols[:, None, :]) + (frame * (height * width))[:, None, None]
        in_image = in_image.view(-1)
        pixel = torch.where(in_image, pixel.view(-1), 0)  # (M k^2,)
        log_w = (log_wy[:, :, None] + log_wx[:, None, :]).view(-1, k2)  # (M, k^2)

        z_taps = z[:, None].expand(-1, k2).reshape(-1)
        logits = torch.where(in_image, log_w.view(-1) - z_taps / tau, -torch.inf)
        shift = torch.full((n_pixels,), -torch.inf, dtype=z.dtype, device=z.device)
        shift.scatter_reduce_(0, pixel, logits, reduce="amax", include_self=True)
        shift = shift.nan_to_num_(neginf=0.0)  # pixels without taps
        # Relative to the pixel's largest logit: a <= 1, and = 1 for one tap, so the sums neither overflow nor vanish.
        a = torch.exp(logits - shift.index_select(0, pixel))
        w = torch.where(in_image, torch.exp(log_w.view(-1)), 0.0).clamp_max(1.0 - 1e-6)
        # Three flat scatter_add_ calls measured faster than one index_add_ of an (M k^2, 3) tensor.
        den, num, log_free = (
            torch.zeros(n_pixels, dtype=z.dtype, device=z.device).scatter_add_(0, pixel, src)
            for src in (a, a * z_taps, torch.log1p(-w))
        )
        soft = num / den.clamp_min(torch.finfo(z.dtype).tiny)
        alpha = 1.0 - torch.exp(log_free)
        depth = alpha * soft
        ctx.save_for_backward(pixel[:, None].view(-1, k2), a.view(-1, k2), w.view(-1, k2), z, den, soft, alpha)
        ctx.derivs = (log_wx.exp(), dlog_wx, log_wy.exp(), dlog_wy)
        ctx.settings = (n_pixels, stencil, tau)
        return depth, alpha

    @staticmethod
    def backward(ctx, grad_depth, grad_alpha):  # noqa: D102
        pixel, a, w, z, den, soft, alpha = ctx.saved_tensors
        wx, dlog_wx, wy, dlog_wy = ctx.derivs
        n_pixels, stencil, tau = ctx.settings
        # Per-pixel upstream terms gathered at the taps; out-of-image taps have a = w = 0 and contribute nothing.
        g_soft = grad_depth * alpha
        g_alpha = (grad_alpha + grad_depth * soft) * (1.0 - alpha)
        g_soft_over_den, soft_t, g_alpha_t = (
            x.reshape(-1).index_select(0, pixel.view(-1)).view(pixel.shape)
            for x in (g_soft / den.clamp_min(torch.finfo(z.dtype).tiny), soft, g_alpha)
        )
        g_logit = g_soft_over_den * a * (z[:, None] - soft_t)  # (M, k^2)
        grad_z = (g_soft_over_den * a).sum(1) - g_logit.sum(1) / tau
        g_log_w = (g_logit + g_alpha_t * w / (1.0 - w)).view(-1, stencil, stencil)  # (M, k rows, k cols)
        g_lx, g_ly = g_log_w.sum(1), g_log_w.sum(2)
        # d(normalised log-weight)/d(coord) = f'_a - sum_b w_b f'_b, contracted with the upstream gradient.
        grad_u = (dlog_wx * (g_lx - wx * g_lx.sum(1, keepdim=True))).sum(1)
        grad_v = (dlog_wy * (g_ly - wy * g_ly.sum(1, keepdim=True))).sum(1)
        return grad_u, grad_v, grad_z, None, None, None, None, None, None, None


def soft_depth_map(
    pts: torch.Tensor,
    K: torch.Tensor | Camera,
    T_cam_lidar: torch.Tensor,
    image_size: tuple[int, int],
    sigma: float = 0.25,
    tau: float = 0.1,
    stencil: int = 2,
    lengths: torch.Tensor | None = None,
    min_depth: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Render depth maps with the soft splatting rasterizer (differentiable w.r.t. ``pts`` and ``T_cam_lidar``).

    See the module docstring for the formulas. The softmin is evaluated relative to each pixel's largest logit (a
    constant shift to which the softmin is invariant, so the gradient stays exact). The forward and backward passes are
    written out by hand (checked against autograd's numerical gradient in the tests), about 5x faster than autograd
    through the same formulas.

    Args:
        pts: LiDAR points of shape ``(B, N, 3)`` or ``(B, N, 4)`` (the intensity is ignored), or ``(N, 3|4)``.
        K: camera matrices of shape ``(B, 3, 3)`` (or ``(3, 3)``), or a :class:`~kcalib.geometry.Camera` with lens
            distortion.
        T_cam_lidar: extrinsics mapping LiDAR points into the camera frame, ``(B, 4, 4)`` (or ``(4, 4)``).
        image_size: ``(H, W)`` in pixels.
        sigma: softness of a point's pixel footprint, pixels (> 0): the logistic scale of the blurred box.
        tau: depth temperature of the softmin, metres (> 0).
        stencil: taps per axis ``k`` (even, >= 2); each point touches ``k * k`` pixels.
        lengths: number of valid points of each padded cloud, ``(B,)``.
        min_depth: points with camera depth ``z <= min_depth`` (metres) are not drawn.

    Returns:
        ``(depth, alpha)``, each ``(B, 1, H, W)`` (``(1, H, W)`` for one cloud): depth in metres (already multiplied by
        the coverage) and the soft coverage ``alpha`` in ``[0, 1)``.

    Example:
        >>> K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]])
        >>> pts = torch.tensor([[0.0, 0.0, 5.0]], requires_grad=True)
        >>> depth, alpha = soft_depth_map(pts, K, torch.eye(4), (3, 5), sigma=0.01, tau=0.1)
        >>> depth.detach().round(decimals=3)
        tensor([[[0., 0., 0., 0., 0.],
                 [0., 0., 5., 0., 0.],
                 [0., 0., 0., 0., 0.]]])
    """
    pts, K, T, (height, width), mask, unbatched = prepare_render_inputs(pts, K, T_cam_lidar, image_size, lengths)
    for name, value in (("sigma", sigma), ("tau", tau)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if not isinstance(stencil, int) or stencil < 2 or stencil % 2:
        raise ValueError(f"stencil must be an even integer >= 2, got {stencil!r}")
    batch, n_max = pts.shape[:2]

    uv, z, valid = lidar_to_pixels(pts, K, T, min_depth)
    reach = stencil / 2.0
    with torch.no_grad():
        u, v = uv.unbind(-1)
        near = valid & (u > -0.5 - reach) & (u < width - 0.5 + reach)
        near &= (v > -0.5 - reach) & (v < height - 0.5 + reach)
        if mask is not None:
            near &= mask
        flat = near.view(-1).nonzero().squeeze(1)
    u, v = uv.unbind(-1)
    depth, alpha = _SoftSplat.apply(
        *(x.reshape(-1).index_select(0, flat) for x in (u, v, z)),
        flat // n_max,
        batch,
        height,
        width,
        float(sigma),
        float(tau),
        stencil,
    )
    shape = (batch, 1, height, width)
    depth, alpha = depth.view(shape), alpha.view(shape)
    return (depth[0], alpha[0]) if unbatched else (depth, alpha)


class SoftSplatRasterizer(nn.Module):
    """``nn.Module`` form of :func:`soft_depth_map` that stores the image size and the splat settings.

    Args:
        image_size: ``(H, W)`` in pixels.
        sigma: softness of a point's pixel footprint, pixels.
        tau: depth temperature of the softmin, metres.
        stencil: taps per axis (even).
        min_depth: smallest camera depth drawn, metres.

    Example:
        >>> raster = SoftSplatRasterizer((3, 5), sigma=0.01, tau=0.1)
        >>> K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]])
        >>> depth, alpha = raster(torch.tensor([[0.0, 0.0, 5.0]]), K, torch.eye(4))
        >>> depth.shape
        torch.Size([1, 3, 5])
    """

    def __init__(
        self,
        image_size: tuple[int, int],
        sigma: float = 0.25,
        tau: float = 0.1,
        stencil: int = 2,
        min_depth: float = 1e-3,
    ) -> None:
        super().__init__()
        self.image_size = tuple(image_size)
        self.sigma, self.tau, self.stencil, self.min_depth = sigma, tau, stencil, min_depth

    def forward(
        self, pts: torch.Tensor, K: torch.Tensor, T_cam_lidar: torch.Tensor, lengths: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Render ``(depth, alpha)``; see :func:`soft_depth_map` for the shapes."""
        return soft_depth_map(
            pts, K, T_cam_lidar, self.image_size, self.sigma, self.tau, self.stencil, lengths, self.min_depth
        )

    def extra_repr(self) -> str:
        """Return the settings shown by ``print(module)``."""
        return f"image_size={self.image_size}, sigma={self.sigma}, tau={self.tau}, stencil={self.stencil}"

"""Local correlation (a cost volume) between two feature maps, as in optical-flow and LCCNet-style networks."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.filters import spatial_gradient

from kcalib._checks import check_float_tensor


def local_correlation(first: torch.Tensor, second: torch.Tensor, radius: int) -> torch.Tensor:
    """Correlate each position of ``first`` with the positions of ``second`` up to ``radius`` cells away.

    ``out[b, k, y, x] = mean_c first[b, c, y, x] * second[b, c, y + dy_k, x + dx_k]`` for the ``(2 r + 1)^2``
    displacements ``(dy, dx)`` in ``[-r, r]^2``, row-major (``dy`` outer); positions outside ``second`` count as zero.
    Where image and depth features agree, the channel of the displacement that aligns them is high: the network
    reads the local misalignment directly instead of learning products of features through convolutions.

    Args:
        first: features ``(B, C, H, W)``.
        second: features ``(B, C, H, W)``.
        radius: largest displacement in cells, ``>= 0``.

    Returns:
        ``(B, (2 r + 1)^2, H, W)``.

    Example:
        >>> a = torch.zeros(1, 2, 4, 5)
        >>> a[0, :, 1, 2] = 1.0
        >>> b = torch.roll(a, shifts=1, dims=3)  # the same feature one cell to the right
        >>> local_correlation(a, b, 1)[0, :, 1, 2].argmax().item()  # displacement (dy, dx) = (0, +1)
        5
    """
    check_float_tensor(first, "first")
    check_float_tensor(second, "second")
    if first.dim() != 4 or second.shape != first.shape:
        raise ValueError(
            f"first and second must be (B, C, H, W) of one shape, got {tuple(first.shape)} and {tuple(second.shape)}"
        )
    if not isinstance(radius, int) or radius < 0:
        raise ValueError(f"radius must be an int >= 0, got {radius!r}")
    height, width = first.shape[2:]
    padded = F.pad(second, (radius, radius, radius, radius))
    size = 2 * radius + 1
    out = [
        (first * padded[:, :, dy : dy + height, dx : dx + width]).mean(dim=1)
        for dy in range(size)
        for dx in range(size)
    ]
    return torch.stack(out, dim=1)


def _shifted_products(a: torch.Tensor, b: torch.Tensor, radius: int, dim: int) -> torch.Tensor:
    """Multiply ``a`` by ``b`` shifted ``-radius..radius`` pixels along ``dim`` (3: columns, 2: rows), 0 outside."""
    length = a.shape[dim]
    pad = (radius, radius, 0, 0) if dim == 3 else (0, 0, radius, radius)
    padded = F.pad(b, pad)
    return torch.cat([a * padded.narrow(dim, k, length) for k in range(2 * radius + 1)], dim=1)


def edge_alignment(image: torch.Tensor, depth: torch.Tensor, radius: int, pool: int = 4) -> torch.Tensor:
    """Agreement of image edges with depth edges at every horizontal and vertical shift up to ``radius`` pixels.

    A fixed (not learned) cost volume across the two modalities: the horizontal (vertical) gradient magnitude of the
    grey image times that of the inverse depth shifted by ``k`` pixels horizontally (vertically), each map divided by
    its mean, then average-pooled by ``pool``. Depth edges are weighted by inverse depth, so near structure, which a
    translation moves the most, dominates. Gradients next to pixels without depth are ignored (a hole is no edge).
    The volume gives a network a local, modality-independent measure of misalignment at input resolution, which
    features learned from scratch did not provide for translation in a CPU budget (see the model card).

    Args:
        image: RGB ``(B, 3, H, W)`` in ``[0, 1]``.
        depth: depth maps ``(B, 1, H, W)`` in metres (0 = no return).
        radius: largest shift in pixels, ``>= 1``.
        pool: average-pooling window (4: the stride of the ResNet stem), ``ceil_mode``.

    Returns:
        ``(B, 2 (2 r + 1), ceil(H / pool), ceil(W / pool))``: the ``2 r + 1`` horizontal shifts ``-r..r``, then the
        vertical ones.

    Example:
        >>> image = torch.zeros(1, 3, 8, 16)
        >>> image[..., 8:] = 1.0  # a vertical image edge at column 8
        >>> depth = torch.full((1, 1, 8, 16), 10.0)
        >>> depth[..., 10:] = 5.0  # the depth edge two columns to the right
        >>> edge_alignment(image, depth, radius=3, pool=8)[0, :7, 0, 0].argmax().item() - 3  # the shift that aligns
        2
    """
    check_float_tensor(image, "image")
    check_float_tensor(depth, "depth")
    if image.dim() != 4 or image.shape[1] != 3 or depth.shape != (image.shape[0], 1, *image.shape[2:]):
        raise ValueError(
            f"image (B, 3, H, W) and depth (B, 1, H, W) must match, got {tuple(image.shape)} and {tuple(depth.shape)}"
        )
    if not isinstance(radius, int) or radius < 1 or pool < 1:
        raise ValueError(f"radius and pool must be ints >= 1, got {radius!r} and {pool!r}")
    valid = (depth > 0).to(depth.dtype)
    inverse = valid / depth.clamp_min(1e-3)
    solid = -F.max_pool2d(-valid, 3, stride=1, padding=1)  # 1 where the whole 3x3 neighbourhood has depth
    edges_image = spatial_gradient(image.mean(1, keepdim=True))[:, 0].abs()  # (B, 2, H, W): d/du, d/dv
    edges_depth = spatial_gradient(inverse)[:, 0].abs() * solid

    def normalised(edges: torch.Tensor) -> torch.Tensor:
        return edges / edges.mean(dim=(2, 3), keepdim=True).clamp_min(1e-6)

    edges_image, edges_depth = normalised(edges_image), normalised(edges_depth)
    volume = torch.cat(
        [
            _shifted_products(edges_image[:, :1], edges_depth[:, :1], radius, dim=3),
            _shifted_products(edges_image[:, 1:], edges_depth[:, 1:], radius, dim=2),
        ],
        dim=1,
    )
    return F.avg_pool2d(volume, pool, ceil_mode=True) if pool > 1 else volume


__all__ = ["edge_alignment", "local_correlation"]

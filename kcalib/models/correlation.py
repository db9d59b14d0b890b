"""Local correlation (a cost volume) between two feature maps, as in optical-flow and LCCNet-style networks."""

from __future__ import annotations

import torch
import torch.nn.functional as F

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


__all__ = ["local_correlation"]

"""Chamfer distance between point clouds, with exact nearest neighbours.

The nearest-neighbour *search* is done without gradients: on the CPU with scipy's KD-tree (``cKDTree``), elsewhere
with chunked ``torch.cdist`` so that memory stays bounded. The distances are then recomputed from the matched pairs
with autograd, so the gradient flows through the matched points of both clouds. Both searches are exact; they can
differ only in which of two equidistant neighbours they pick, which leaves the distance unchanged.
"""

from __future__ import annotations

import numpy as np
import torch

from kcalib._checks import check_finite, check_float_tensor, check_lengths, valid_mask_from_lengths

_CDIST_CHUNK_ELEMENTS = 1 << 24  # 16M distances (64 MiB in float32) per cdist block


def _check_cloud(x: torch.Tensor, name: str, lengths: torch.Tensor | None, lengths_name: str) -> torch.Tensor:
    check_float_tensor(x, name)
    if x.dim() != 3 or x.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (B, N, 3), got shape {tuple(x.shape)}")
    lengths = check_lengths(lengths, x.shape[0], x.shape[1], lengths_name)
    lengths = torch.full((x.shape[0],), x.shape[1], dtype=torch.int64, device=x.device) if lengths is None else lengths
    if bool((lengths == 0).any()):
        raise ValueError(f"{name} holds an empty cloud ({lengths_name} = {lengths.tolist()}); Chamfer is undefined")
    check_finite(x, name, valid_mask_from_lengths(lengths, x.shape[0], x.shape[1], x.device))
    return lengths.to(torch.int64)


def nearest_neighbor_indices(
    x: torch.Tensor, y: torch.Tensor, x_lengths: torch.Tensor, y_lengths: torch.Tensor, method: str = "auto"
) -> torch.Tensor:
    """Index in ``y`` of the exact nearest neighbour of every point of ``x`` (no gradient).

    Args:
        x: query clouds ``(B, N, 3)``.
        y: reference clouds ``(B, M, 3)``.
        x_lengths: valid points per query cloud ``(B,)``.
        y_lengths: valid points per reference cloud ``(B,)``, each >= 1.
        method: ``"kdtree"`` (scipy, CPU tensors), ``"cdist"`` (chunked brute force, any device), or ``"auto"``:
            the KD-tree on the CPU, cdist elsewhere.

    Returns:
        int64 indices ``(B, N)`` into ``y``'s second dimension; entries past ``x_lengths`` are 0.

    Example:
        >>> x = torch.tensor([[[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]])
        >>> y = torch.tensor([[[4.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
        >>> nearest_neighbor_indices(x, y, torch.tensor([2]), torch.tensor([2]))
        tensor([[1, 0]])
    """
    if method == "auto":
        method = "kdtree" if x.device.type == "cpu" else "cdist"
    if method not in ("kdtree", "cdist"):
        raise ValueError(f'method must be "auto", "kdtree" or "cdist", got {method!r}')
    batch, n = x.shape[:2]
    out = torch.zeros(batch, n, dtype=torch.int64, device=x.device)
    with torch.no_grad():
        for b in range(batch):  # a batch holds a handful of frames; each search is vectorised
            nx, ny = int(x_lengths[b]), int(y_lengths[b])
            xb, yb = x[b, :nx], y[b, :ny]
            if method == "kdtree":
                # Sliding-midpoint splits build ~25% faster than median splits here; queries stay exact.
                from scipy.spatial import cKDTree  # here: scipy.spatial takes about 0.5 s to import

                tree = cKDTree(yb.detach().cpu().double().numpy(), balanced_tree=False)
                _, idx = tree.query(xb.detach().cpu().double().numpy(), k=1, workers=-1)
                out[b, :nx] = torch.from_numpy(np.asarray(idx, dtype=np.int64)).to(x.device)
            else:
                step = max(1, _CDIST_CHUNK_ELEMENTS // max(ny, 1))
                for start in range(0, nx, step):
                    stop = min(start + step, nx)
                    out[b, start:stop] = torch.cdist(xb[start:stop], yb).argmin(dim=1)
    return out


def _draw_queries(
    a: torch.Tensor, a_len: torch.Tensor, count: int, generator: torch.Generator | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Up to ``count`` points of each cloud of ``a (B, N, 3)``, uniformly without replacement, zero-padded."""
    # Sorting random keys of the valid points draws a uniform subset; padding gets keys above every valid one.
    keys = torch.rand(a.shape[:2], generator=generator, device=a.device, dtype=torch.float32)
    keys = keys.masked_fill(~valid_mask_from_lengths(a_len, a.shape[0], a.shape[1], a.device), 2.0)
    picked = keys.topk(count, dim=1, largest=False).indices
    return torch.gather(a, 1, picked[..., None].expand(-1, -1, 3)), a_len.clamp_max(count)


def chamfer_distance(
    x: torch.Tensor,
    y: torch.Tensor,
    x_lengths: torch.Tensor | None = None,
    y_lengths: torch.Tensor | None = None,
    reduction: str = "mean",
    method: str = "auto",
    num_queries: int | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Symmetric Chamfer distance: mean squared distance to the nearest neighbour, each direction, summed.

    ``d(x, y) = 1/|x| sum_{p in x} min_{q in y} ||p - q||^2 + 1/|y| sum_{q in y} min_{p in x} ||p - q||^2``,
    the paper's point-cloud loss. Argument names follow PyTorch3D's ``chamfer_distance``.

    With ``num_queries``, each direction averages over at most that many query points drawn uniformly without
    replacement from the cloud (their neighbours are still searched in the *whole* other cloud), an unbiased estimate
    of the exact value and of its gradient. The search dominates the cost when clouds are far apart, so this is the
    knob for training on a CPU.

    Args:
        x: clouds ``(B, N, 3)``, zero-padded past ``x_lengths``.
        y: clouds ``(B, M, 3)``, zero-padded past ``y_lengths``.
        x_lengths: valid points per cloud of ``x``, ``(B,)``; ``None`` means all ``N``.
        y_lengths: valid points per cloud of ``y``, ``(B,)``; ``None`` means all ``M``.
        reduction: ``"mean"`` over the batch, ``"sum"`` over the batch, or ``"none"`` for ``(B,)``.
        method: nearest-neighbour search, see :func:`nearest_neighbor_indices`.
        num_queries: query points per cloud and direction (``None``: all, the exact distance).
        generator: random generator of the query draws (on the clouds' device).

    Returns:
        Scalar (``"mean"``, ``"sum"``) or ``(B,)`` (``"none"``), in squared units of the points.

    Example:
        >>> x = torch.tensor([[[0.0, 0.0, 0.0]]])
        >>> y = torch.tensor([[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])
        >>> chamfer_distance(x, y)
        tensor(3.5000)
    """
    x_lengths = _check_cloud(x, "x", x_lengths, "x_lengths")
    y_lengths = _check_cloud(y, "y", y_lengths, "y_lengths")
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"x and y must have the same batch size, got {x.shape[0]} and {y.shape[0]}")
    if reduction not in ("mean", "sum", "none"):
        raise ValueError(f'reduction must be "mean", "sum" or "none", got {reduction!r}')
    if num_queries is not None and (not isinstance(num_queries, int) or num_queries < 1):
        raise ValueError(f"num_queries must be a positive integer or None, got {num_queries!r}")
    y_lengths, x_lengths = y_lengths.to(x.device), x_lengths.to(x.device)

    def one_direction(a: torch.Tensor, b: torch.Tensor, a_len: torch.Tensor, b_len: torch.Tensor) -> torch.Tensor:
        if num_queries is not None and int(a_len.max()) > num_queries:
            a, a_len = _draw_queries(a, a_len, num_queries, generator)
        idx = nearest_neighbor_indices(a, b, a_len, b_len, method)
        matched = torch.gather(b, 1, idx[..., None].expand(-1, -1, 3))
        keep = valid_mask_from_lengths(a_len, a.shape[0], a.shape[1], a.device)[..., None]
        # Padding may hold anything (NaN included): select it away before any arithmetic touches it.
        diff = torch.where(keep, a, 0.0) - torch.where(keep, matched, 0.0)
        return diff.square().sum((1, 2)) / a_len.to(diff.dtype)

    per_cloud = one_direction(x, y, x_lengths, y_lengths) + one_direction(y, x, y_lengths, x_lengths)
    if reduction == "mean":
        return per_cloud.mean()
    if reduction == "sum":
        return per_cloud.sum()
    return per_cloud

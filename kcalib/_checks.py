"""Input validation shared by every public function.

Each check raises a ``TypeError`` or ``ValueError`` whose message names the argument and shows what was given,
so a user can tell which input was wrong without reading a traceback.
"""

from __future__ import annotations

import torch

_FLOAT_DTYPES = (torch.float16, torch.bfloat16, torch.float32, torch.float64)


def _describe(x: torch.Tensor) -> str:
    return f"shape {tuple(x.shape)}, dtype {x.dtype}"


def check_float_tensor(x: object, name: str) -> torch.Tensor:
    """Raise ``TypeError`` unless ``x`` is a floating-point tensor."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dtype not in _FLOAT_DTYPES:
        raise TypeError(f"{name} must be a floating-point tensor, got dtype {x.dtype}")
    return x


def check_depth_map(depth: object, name: str = "depth") -> torch.Tensor:
    """Raise unless ``depth`` is a floating-point ``(B, 1, H, W)`` tensor."""
    check_float_tensor(depth, name)
    if depth.dim() != 4 or depth.shape[1] != 1:  # type: ignore[union-attr]
        raise ValueError(f"{name} must have shape (B, 1, H, W), got shape {tuple(depth.shape)}")  # type: ignore[union-attr]
    return depth  # type: ignore[return-value]


def check_last_dims(x: torch.Tensor, name: str, dims: tuple[int, ...], layout: str) -> None:
    """Raise ``ValueError`` unless the trailing dimensions of ``x`` are ``dims``."""
    if x.dim() < len(dims) or tuple(x.shape[x.dim() - len(dims) :]) != dims:
        raise ValueError(f"{name} must have shape {layout}, got {_describe(x)}")


def check_finite(x: torch.Tensor, name: str, mask: torch.Tensor | None = None) -> None:
    """Raise ``ValueError`` if ``x`` holds NaN or inf (only where ``mask`` is true, if given).

    Args:
        x: tensor of shape ``(*, C)``.
        name: argument name used in the message.
        mask: optional boolean tensor of shape ``(*)`` selecting the rows to check.
    """
    if bool(torch.isfinite(x.sum())):  # fast path; an overflowing sum falls through to the exact check
        return
    bad = ~torch.isfinite(x)
    if x.dim() > 0 and mask is not None:
        bad = bad.any(-1) & mask
    if bool(bad.any()):
        n_bad = int(bad.sum())
        raise ValueError(f"{name} holds {n_bad} non-finite (NaN or inf) values; remove them before calling")


def check_points(pts: object, name: str = "pts", allow_intensity: bool = True) -> torch.Tensor:
    """Check a point cloud of shape ``(B, N, 3)`` (or ``(B, N, 4)`` with intensity when allowed)."""
    pts = check_float_tensor(pts, name)
    ok_channels = (3, 4) if allow_intensity else (3,)
    if pts.dim() != 3 or pts.shape[-1] not in ok_channels:
        layout = "(B, N, 3) or (B, N, 4)" if allow_intensity else "(B, N, 3)"
        raise ValueError(f"{name} must have shape {layout}, got {_describe(pts)}")
    return pts


def check_lengths(lengths: torch.Tensor | None, batch: int, n_max: int, name: str = "lengths") -> torch.Tensor | None:
    """Check optional per-cloud point counts of shape ``(B,)`` with values in ``[0, n_max]``."""
    if lengths is None:
        return None
    if not isinstance(lengths, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of integers, got {type(lengths).__name__}")
    if lengths.dtype.is_floating_point or lengths.dtype == torch.bool or lengths.is_complex():
        raise TypeError(f"{name} must hold integers, got dtype {lengths.dtype}")
    if tuple(lengths.shape) != (batch,):
        raise ValueError(f"{name} must have shape ({batch},), got {tuple(lengths.shape)}")
    if bool((lengths < 0).any()) or bool((lengths > n_max).any()):
        raise ValueError(f"{name} must lie in [0, {n_max}], got {lengths.tolist()}")
    return lengths


def valid_mask_from_lengths(lengths: torch.Tensor, batch: int, n_max: int, device: torch.device) -> torch.Tensor:
    """Boolean ``(B, N)`` mask that is true for the first ``lengths[b]`` points of each cloud."""
    return torch.arange(n_max, device=device)[None, :] < lengths.to(device)[:, None]


def check_intrinsics(K: object, name: str = "K") -> torch.Tensor:
    """Check camera matrices of shape ``(*, 3, 3)``: finite, with positive focal lengths and an invertible matrix."""
    K = check_float_tensor(K, name)
    check_last_dims(K, name, (3, 3), "(B, 3, 3)")
    check_finite(K, name)
    fx, fy = K[..., 0, 0], K[..., 1, 1]
    if bool((fx <= 0).any()) or bool((fy <= 0).any()):
        raise ValueError(f"{name} must have positive focal lengths K[0,0], K[1,1]; got {K.tolist()}")
    det = torch.linalg.det(K.double())
    if bool((det.abs() < 1e-12).any()):
        raise ValueError(f"{name} is singular (det {det.tolist()}); expected a pinhole camera matrix")
    bottom = K[..., 2, :].double()
    expected = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64, device=K.device)
    if bool(((bottom - expected).abs() > 1e-6).any()):
        raise ValueError(f"{name} must have last row [0, 0, 1], got {bottom.tolist()}")
    return K


def check_rotation(R: torch.Tensor, name: str, atol: float = 1e-3) -> None:
    """Raise ``ValueError`` unless ``R (*, 3, 3)`` is orthonormal with determinant +1 (within ``atol``)."""
    Rd = R.detach().double()
    eye = torch.eye(3, dtype=torch.float64, device=R.device)
    ortho_err = (Rd.transpose(-1, -2) @ Rd - eye).abs().amax() if Rd.numel() else torch.zeros(())
    det = torch.linalg.det(Rd) if Rd.numel() else torch.ones(())
    if float(ortho_err) > atol or bool(((det - 1).abs() > atol).any()):
        raise ValueError(
            f"{name} must hold rotations (R^T R = I, det R = +1 within {atol}); "
            f"got max |R^T R - I| = {float(ortho_err):.3g}, det in [{float(det.min()):.4g}, {float(det.max()):.4g}]"
        )


def check_transform(T: object, name: str = "T", atol: float = 1e-3) -> torch.Tensor:
    """Check rigid transforms of shape ``(*, 4, 4)``: finite, rotation block orthonormal, last row ``[0, 0, 0, 1]``."""
    T = check_float_tensor(T, name)
    check_last_dims(T, name, (4, 4), "(B, 4, 4)")
    check_finite(T, name)
    bottom = T[..., 3, :].detach().double()
    expected = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64, device=T.device)
    if bool(((bottom - expected).abs() > atol).any()):
        raise ValueError(f"{name} must be rigid with last row [0, 0, 0, 1], got last rows {bottom.tolist()}")
    check_rotation(T[..., :3, :3], f"{name}[..., :3, :3]", atol)
    return T


def check_image_size(image_size: object, name: str = "image_size") -> tuple[int, int]:
    """Check an ``(H, W)`` pair of positive integers and return it as a tuple."""
    try:
        h, w = (int(v) for v in image_size)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a pair (H, W) of integers, got {image_size!r}") from None
    if h <= 0 or w <= 0 or (h, w) != tuple(image_size):  # type: ignore[arg-type]
        raise ValueError(f"{name} must be a pair (H, W) of positive integers, got {image_size!r}")
    return h, w


def check_same_batch(name_a: str, a: torch.Tensor, name_b: str, b: torch.Tensor) -> None:
    """Raise ``ValueError`` unless ``a`` and ``b`` have the same leading (batch) dimension."""
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"{name_a} and {name_b} must have the same batch size, got {a.shape[0]} and {b.shape[0]}")

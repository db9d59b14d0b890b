"""Rigid transforms: Rodrigues vectors <-> 4x4 matrices, rigid inverse, the change between two, random miscalibration.

Frames follow ``T_a_b``: the transform maps points of frame ``b`` into frame ``a`` (``p_a = T_a_b @ p_b``).
The functions here do not care which frames they are given; the extrinsic everywhere else is ``T_cam_lidar``.
"""

from __future__ import annotations

import math

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix, rotation_matrix_to_axis_angle

from kcalib._checks import check_float_tensor, check_last_dims, check_transform


def vec_to_transform(rvec: torch.Tensor, tvec: torch.Tensor) -> torch.Tensor:
    """Build rigid transforms from rotation vectors and translations.

    Args:
        rvec: axis-angle rotation vectors in radians (Rodrigues), shape ``(*, 3)``.
        tvec: translations, shape ``(*, 3)``, in the units of the points (metres).

    Returns:
        Transforms ``T = [[R(rvec), tvec], [0, 0, 0, 1]]`` of shape ``(*, 4, 4)``; ``T`` maps ``p -> R p + t``.

    Example:
        >>> T = vec_to_transform(torch.tensor([0.0, 0.0, math.pi / 2]), torch.tensor([1.0, 0.0, 0.0]))
        >>> T[:3, :3].round(decimals=4) + 0.0
        tensor([[ 0., -1.,  0.],
                [ 1.,  0.,  0.],
                [ 0.,  0.,  1.]])
    """
    check_float_tensor(rvec, "rvec")
    check_float_tensor(tvec, "tvec")
    check_last_dims(rvec, "rvec", (3,), "(*, 3)")
    check_last_dims(tvec, "tvec", (3,), "(*, 3)")
    if rvec.shape != tvec.shape:
        raise ValueError(f"rvec and tvec must have the same shape, got {tuple(rvec.shape)} and {tuple(tvec.shape)}")
    R = axis_angle_to_rotation_matrix(rvec)
    top = torch.cat([R, tvec.unsqueeze(-1)], dim=-1)
    bottom = torch.zeros(*rvec.shape[:-1], 1, 4, dtype=rvec.dtype, device=rvec.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def transform_to_vec(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Split rigid transforms into rotation vectors and translations (the inverse of :func:`vec_to_transform`).

    Args:
        T: rigid transforms of shape ``(*, 4, 4)``.

    Returns:
        ``(rvec, tvec)``, each of shape ``(*, 3)``; ``rvec`` is axis-angle in radians with angle in ``[0, pi]``.

    Example:
        >>> r, t = transform_to_vec(vec_to_transform(torch.tensor([0.1, 0.2, 0.3]), torch.zeros(3)))
        >>> r
        tensor([0.1000, 0.2000, 0.3000])
    """
    check_transform(T, "T")
    return rotation_matrix_to_axis_angle(T[..., :3, :3]), T[..., :3, 3]


def invert_transform(T: torch.Tensor) -> torch.Tensor:
    """Invert rigid transforms in closed form: ``[R t]^-1 = [R^T, -R^T t]``.

    Args:
        T: rigid transforms ``T_a_b`` of shape ``(*, 4, 4)``.

    Returns:
        ``T_b_a`` of shape ``(*, 4, 4)``.

    Example:
        >>> T = vec_to_transform(torch.tensor([0.1, -0.2, 0.3]), torch.tensor([1.0, 2.0, 3.0]))
        >>> torch.allclose(invert_transform(T) @ T, torch.eye(4), atol=1e-6)
        True
    """
    check_transform(T, "T")
    R_inv = T[..., :3, :3].transpose(-1, -2)
    t_inv = -(R_inv @ T[..., :3, 3:4])
    out = torch.zeros_like(T)
    out[..., :3, :3] = R_inv
    out[..., :3, 3:4] = t_inv
    out[..., 3, 3] = 1.0
    return out


def extrinsic_change(T_from: torch.Tensor, T_to: torch.Tensor) -> dict[str, float]:
    """How far one extrinsic lies from another, per axis of the target (camera) frame.

    For ``T_cam_lidar`` (LiDAR -> camera) the axes are the camera's (x right, y down, z forward): ``tx, ty, tz`` are
    the change of the translation in cm, ``rx, ry, rz`` the rotation vector of ``R_to R_from^T`` in degrees, and
    ``angle`` (deg) and ``translation`` (cm) their sizes.

    Args:
        T_from, T_to: rigid transforms ``(4, 4)``.

    Returns:
        ``{"tx", "ty", "tz", "rx", "ry", "rz", "angle", "translation"} -> float``.

    Example:
        >>> T = vec_to_transform(torch.tensor([0.0, 0.0, 0.01]), torch.tensor([0.02, 0.0, 0.0]))
        >>> {k: round(v, 3) for k, v in extrinsic_change(torch.eye(4), T).items() if k in ("tx", "rz")}
        {'tx': 2.0, 'rz': 0.573}
    """
    check_transform(T_from, "T_from")
    check_transform(T_to, "T_to")
    if T_from.shape != (4, 4) or T_to.shape != (4, 4):
        raise ValueError(f"T_from and T_to must be (4, 4), got {tuple(T_from.shape)} and {tuple(T_to.shape)}")
    T, T0 = T_to.double(), T_from.double()
    step = torch.eye(4, dtype=torch.float64)
    step[:3, :3], step[:3, 3] = T[:3, :3] @ T0[:3, :3].T, T[:3, 3] - T0[:3, 3]
    rvec, tvec = transform_to_vec(step)
    shift, turn = 100 * tvec, torch.rad2deg(rvec)
    out = dict(zip(("tx", "ty", "tz", "rx", "ry", "rz"), [float(v) for v in (*shift, *turn)], strict=True))
    out["angle"], out["translation"] = float(turn.norm()), float(shift.norm())
    return out


def random_miscalibration(
    batch: int,
    max_rot_deg: float = 10.0,
    max_trans_m: float = 0.25,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Draw random miscalibrations ``T_rand`` as in the paper (and CalibNet).

    Each of the three components of the rotation vector is drawn independently and uniformly from
    ``[-max_rot_deg, +max_rot_deg]`` (converted to radians), and each of the three translation components
    uniformly from ``[-max_trans_m, +max_trans_m]``. Note the rotation *angle* is the norm of the rotation vector,
    so it can reach ``sqrt(3) * max_rot_deg``. The draw is made on the CPU from ``generator`` so that a fixed seed
    gives the same transforms on every device.

    Args:
        batch: number of transforms ``B`` (>= 0).
        max_rot_deg: bound on each rotation-vector component, degrees (>= 0).
        max_trans_m: bound on each translation component, metres (>= 0).
        generator: CPU random generator; ``None`` uses torch's global one.
        dtype: floating-point dtype of the result.
        device: device of the result.

    Returns:
        ``T_rand`` of shape ``(B, 4, 4)``. Applied as ``T_rand @ T_cam_lidar`` it perturbs an extrinsic in the camera
        frame; the network's target correction is ``T_rand^-1``.

    Example:
        >>> T = random_miscalibration(2, generator=torch.Generator().manual_seed(0))
        >>> T.shape
        torch.Size([2, 4, 4])
    """
    if not isinstance(batch, int) or batch < 0:
        raise ValueError(f"batch must be a non-negative integer, got {batch!r}")
    for name, value in (("max_rot_deg", max_rot_deg), ("max_trans_m", max_trans_m)):
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    u = torch.rand(batch, 6, generator=generator, dtype=torch.float64) * 2.0 - 1.0
    rvec = u[:, :3] * math.radians(max_rot_deg)
    tvec = u[:, 3:] * max_trans_m
    return vec_to_transform(rvec, tvec).to(dtype=dtype, device=device)

"""Calibration error metrics: geodesic rotation angle, per-axis rotation and translation errors.

The error rotation is ``R_err = R_pred^T R_gt``. For extrinsics ``T_cam_lidar`` it maps LiDAR points to LiDAR
points (through the camera and back), so its roll, pitch and yaw are angles about the LiDAR axes
(x forward, y left, z up for a Velodyne). Translation errors are per-axis differences of the translation parts of
the two ``T_cam_lidar``, i.e. in the camera frame (x right, y down, z forward), as the paper reports them.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from kornia.geometry.conversions import euler_from_quaternion, rotation_matrix_to_quaternion

from kcalib._checks import check_float_tensor, check_last_dims, check_rotation, check_transform


def geodesic_error(R_pred: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
    """Geodesic distance between rotations, ``(1/sqrt 2) ||log(R_pred^T R_gt)||_F``, in degrees.

    This is the angle of the error rotation. It is computed as ``atan2(sin, cos)`` of that angle, accurate near
    0 and near 180 degrees (unlike ``acos`` of the trace), and its gradient is finite at zero error.

    Args:
        R_pred: predicted rotations of shape ``(*, 3, 3)``.
        R_gt: ground-truth rotations of shape ``(*, 3, 3)``.

    Returns:
        Angles in degrees in ``[0, 180]``, shape ``(*)``.

    Example:
        >>> import math
        >>> from kornia.geometry.conversions import axis_angle_to_rotation_matrix
        >>> R = axis_angle_to_rotation_matrix(torch.tensor([[0.0, 0.0, math.radians(30.0)]]))
        >>> geodesic_error(R, torch.eye(3)[None])
        tensor([30.0000])
    """
    for name, R in (("R_pred", R_pred), ("R_gt", R_gt)):
        check_float_tensor(R, name)
        check_last_dims(R, name, (3, 3), "(*, 3, 3)")
        check_rotation(R, name)
    R_err = R_pred.transpose(-1, -2) @ R_gt
    cos = (R_err.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    skew = torch.stack(
        [R_err[..., 2, 1] - R_err[..., 1, 2], R_err[..., 0, 2] - R_err[..., 2, 0], R_err[..., 1, 0] - R_err[..., 0, 1]],
        dim=-1,
    )
    # The clamp keeps sqrt's gradient finite at exactly zero error; the value it adds there is ~1e-15 rad.
    sin = torch.sqrt((skew * skew).sum(-1).clamp_min(1e-30)) / 2.0
    return torch.rad2deg(torch.atan2(sin, cos))


class PoseErrors(NamedTuple):
    """Per-sample calibration errors; every field has shape ``(*)``.

    Attributes:
        roll, pitch, yaw: absolute Euler angles of ``R_pred^T R_gt`` in degrees, ``R = Rz(yaw) Ry(pitch) Rx(roll)``
            (extrinsic x-y-z, scipy's ``"xyz"``), about the source (LiDAR) frame's axes.
        x, y, z: absolute translation errors ``|t_pred - t_gt|`` per axis in metres (target/camera frame).
        angle: geodesic rotation error in degrees (:func:`geodesic_error`).
        translation: norm of the translation error vector ``||t_pred - t_gt||`` in metres.
    """

    roll: torch.Tensor
    pitch: torch.Tensor
    yaw: torch.Tensor
    x: torch.Tensor
    y: torch.Tensor
    z: torch.Tensor
    angle: torch.Tensor
    translation: torch.Tensor


def pose_errors(T_pred: torch.Tensor, T_gt: torch.Tensor) -> PoseErrors:
    """All calibration error metrics of the paper and of LCCNet between predicted and true extrinsics.

    Args:
        T_pred: predicted ``T_cam_lidar`` (LiDAR -> camera) of shape ``(*, 4, 4)``.
        T_gt: ground-truth ``T_cam_lidar`` of shape ``(*, 4, 4)``.

    Returns:
        :class:`PoseErrors` with per-axis rotation errors (deg), per-axis translation errors (m), the geodesic angle
        (deg) and the translation-error norm (m). The paper's "mean error" is the mean over samples of each
        per-axis field; LCCNet's is the mean of ``angle`` and of ``translation``.

    Example:
        >>> import math
        >>> from kcalib.geometry.se3 import vec_to_transform
        >>> T = vec_to_transform(torch.tensor([math.radians(2.0), 0.0, 0.0]), torch.tensor([0.1, 0.0, 0.0]))
        >>> e = pose_errors(T, torch.eye(4))
        >>> round(float(e.roll), 4), round(float(e.x), 4), round(float(e.angle), 4)
        (2.0, 0.1, 2.0)
    """
    check_transform(T_pred, "T_pred")
    check_transform(T_gt, "T_gt")
    R_pred, R_gt = T_pred[..., :3, :3], T_gt[..., :3, :3]
    R_err = R_pred.transpose(-1, -2) @ R_gt
    roll, pitch, yaw = euler_from_quaternion(*rotation_matrix_to_quaternion(R_err).unbind(-1))
    dt = (T_pred[..., :3, 3] - T_gt[..., :3, 3]).abs()
    return PoseErrors(
        roll=torch.rad2deg(roll).abs(),
        pitch=torch.rad2deg(pitch).abs(),
        yaw=torch.rad2deg(yaw).abs(),
        x=dt[..., 0],
        y=dt[..., 1],
        z=dt[..., 2],
        angle=geodesic_error(R_pred, R_gt),
        translation=torch.linalg.vector_norm(dt, dim=-1),
    )


__all__ = ["PoseErrors", "geodesic_error", "pose_errors"]

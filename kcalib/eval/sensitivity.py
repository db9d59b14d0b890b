"""How much a dataset's depth maps say about each pose axis: the fraction of pixels a small error changes."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from kcalib.data.frame import Frame
from kcalib.data.resize import resize_frame
from kcalib.geometry import vec_to_transform
from kcalib.render import densify_depth, depth_map

AXES = ("roll", "pitch", "yaw", "x", "y", "z")


def pose_sensitivity(
    frames: Sequence[Frame],
    image_size: tuple[int, int] = (96, 320),
    trans_m: float = 0.125,
    rot_deg: float = 1.0,
    threshold: float = 0.05,
    densify_kernel: int = 3,
) -> dict[str, float]:
    """Mean fraction of depth-map pixels whose depth changes by more than ``threshold`` under a one-axis error.

    For each frame the (densified) depth map rendered with the true ``T_cam_lidar`` is compared with the one
    rendered after an error of ``rot_deg`` about one axis (roll, pitch, yaw about the LiDAR axes as
    :func:`kcalib.geometry.pose_errors` names them: the camera's z, x and y) or of ``trans_m`` along one camera axis
    (x right, y down, z forward); pixels filled in both count. A network can only learn an axis from the pixels that
    change, so this compares simulated scenes with real ones: a lateral (x) or forward (z) shift changes few pixels
    of a scene without near structure.

    Args:
        frames: frames with their true extrinsics.
        image_size: ``(H, W)`` the frames are resized to (the network input size).
        trans_m: translation error per axis (m).
        rot_deg: rotation error per axis (deg).
        threshold: relative depth change that counts as changed.
        densify_kernel: max-pool window of the depth map, as the network sees it (1: sparse).

    Returns:
        ``{"roll", "pitch", "yaw", "x", "y", "z"}`` -> mean fraction in ``[0, 1]``.

    Example:
        >>> from kcalib.data import SimulatorConfig, SyntheticFrames
        >>> frames = SyntheticFrames(1, config=SimulatorConfig(image_size=(60, 200), focal=120.0, beams=16))
        >>> sorted(pose_sensitivity(frames, image_size=(60, 200)))
        ['pitch', 'roll', 'x', 'y', 'yaw', 'z']
    """
    if len(frames) == 0:
        raise ValueError("frames is empty")
    if trans_m <= 0 or rot_deg <= 0 or not 0 < threshold < 1:
        raise ValueError(
            f"trans_m and rot_deg must be > 0 and threshold in (0, 1), got {trans_m}, {rot_deg}, {threshold}"
        )
    errors = torch.zeros(6, 6, dtype=torch.float64)
    angle = torch.deg2rad(torch.tensor(rot_deg, dtype=torch.float64))
    errors[0, 2] = errors[1, 0] = errors[2, 1] = angle  # roll, pitch, yaw: about the camera's z, x, y
    errors[3:, 3:] = torch.eye(3) * trans_m
    totals = torch.zeros(6, dtype=torch.float64)
    for frame in frames:
        frame = resize_frame(frame, tuple(image_size)) if frame.image_size != tuple(image_size) else frame
        points, K, T_true = frame.points.double(), frame.K.double(), frame.T_cam_lidar.double()
        reference = _render(points, K, T_true, image_size, densify_kernel)
        for axis in range(6):
            T_moved = vec_to_transform(errors[axis, :3], errors[axis, 3:]) @ T_true
            moved = _render(points, K, T_moved, image_size, densify_kernel)
            both = (reference > 0) & (moved > 0)
            change = (moved - reference).abs() / reference.clamp_min(1e-6)
            totals[axis] += float((change[both] > threshold).double().mean()) if bool(both.any()) else 0.0
    return {name: float(v) / len(frames) for name, v in zip(AXES, totals, strict=True)}


def _render(
    points: torch.Tensor, K: torch.Tensor, T: torch.Tensor, image_size: tuple[int, int], densify_kernel: int
) -> torch.Tensor:
    depth = depth_map(points, K, T, tuple(image_size))
    return densify_depth(depth[None], densify_kernel)[0] if densify_kernel > 1 else depth


__all__ = ["pose_sensitivity"]

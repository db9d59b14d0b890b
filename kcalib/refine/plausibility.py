"""Whether an extrinsic can be near a right one at all: the mistakes a search cannot undo.

A start given in the wrong direction (camera -> LiDAR instead of LiDAR -> camera) or in other axes lies far beyond
any search's reach, and around it the scores still have peaks: ``kcalib check`` called every axis of such a
start ``ok`` or ``not observable`` on a real KITTI frame. Three things give it away. A LiDAR that sees all around puts
returns into every column of the image at a right extrinsic, and at any start within the paper's +-10 deg (every
column of the 7 KITTI frames and of the 6 nuScenes cameras, at their calibrations and at 48 such starts); given the
inverse of KITTI's calibration its rings stand on end and cover 29 % of the columns of ``training/000000``. And the
LiDAR's z axis points up in an upright camera; the inverse of the nuScenes front camera's calibration covers every
column too, but looks backwards upside down. And one rig's sensors lie within a few metres of each other, where a
translation given in millimetres puts them hundreds of metres apart.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import torch

from kcalib.data.frame import Frame
from kcalib.geometry import lidar_to_pixels
from kcalib.refine.rig_objective import rig_mounts

ALL_AROUND_DEG = 300.0
"""A scan whose azimuths span at least this sees all around (a spinning LiDAR), and its coverage is judged."""
MIN_COLUMN_COVERAGE = 0.5
"""Below this mean share of covered image columns an extrinsic is called implausible."""
MIN_UP = 0.5
"""An extrinsic whose LiDAR z axis points down in the cameras by more than this (mean ``-y``) is implausible."""
MAX_LEVER_ARM_M = 10.0
"""An extrinsic that puts the LiDAR farther than this from the camera is implausible (one rig's sensors lie within a
few metres: KITTI's 0.33 m, nuScenes' 0.3-1.1 m); a translation in millimetres or centimetres would."""


def column_coverage(
    frames: Sequence[Frame], T_cam_lidar: torch.Tensor, mounts: torch.Tensor | None = None, column_px: int = 8
) -> torch.Tensor:
    """Share of each frame's image columns (in bins of ``column_px``) where at least one point lands.

    Args:
        frames: the frames; frame ``i`` is seen through ``mounts[i] @ T_cam_lidar``.
        T_cam_lidar: ``(4, 4)`` extrinsic (LiDAR -> camera; the reference camera's with ``mounts``).
        mounts: ``(F, 4, 4)`` for cameras of one rig around one LiDAR (:func:`kcalib.refine.camera_rig`), or
            ``None`` for frames of one camera.
        column_px: width of a column bin, pixels.

    Returns:
        ``(F,)`` shares in ``[0, 1]``.

    Example:
        >>> K = torch.tensor([[50.0, 0.0, 31.5], [0.0, 50.0, 15.5], [0.0, 0.0, 1.0]])
        >>> wall = torch.stack([torch.linspace(-2, 2, 400), torch.zeros(400), torch.full((400,), 4.0)], 1)
        >>> frame = Frame(torch.rand(3, 32, 64), torch.cat([wall, torch.rand(400, 1)], 1), K, torch.eye(4))
        >>> column_coverage([frame], torch.eye(4))  # a wall 4 m ahead, as wide as the view
        tensor([1.])
    """
    mounts = rig_mounts(mounts, len(frames))
    shares = []
    for frame, mount in zip(frames, mounts, strict=True):
        h, w = frame.image_size
        T = (mount.double() @ T_cam_lidar.detach().double().cpu()).to(frame.points)
        uv, _, valid = lidar_to_pixels(frame.points[None, :, :3], frame.camera.batched(1), T[None])
        u, v = uv[0, :, 0], uv[0, :, 1]
        inside = valid[0] & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        bins = math.ceil(w / column_px)
        covered = torch.zeros(bins, dtype=torch.bool, device=u.device)
        covered[(u[inside] / column_px).long().clamp(0, bins - 1)] = True
        shares.append(covered.float().mean().cpu())
    return torch.stack(shares)


def lidar_up_in_camera(
    frames: Sequence[Frame], T_cam_lidar: torch.Tensor, mounts: torch.Tensor | None = None
) -> torch.Tensor:
    """How far the LiDAR's z axis points up in each frame's camera: ``-y`` of that axis, ``(F,)`` in ``[-1, 1]``.

    Spinning LiDARs (Velodyne, Ouster, Hesai) and solid-state ones alike have z up, and a camera's y points down its
    image, so at a right extrinsic of a camera mounted upright this is near 1 (KITTI 1.00, the nuScenes cameras
    0.99-1.00); a camera rolled 90 degrees gives about 0.

    Example:
        >>> to_camera = torch.tensor([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])  # KITTI's axes
        >>> K = torch.tensor([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5], [0.0, 0.0, 1.0]])
        >>> frame = Frame(torch.rand(3, 8, 8), torch.rand(10, 4), K, to_camera)
        >>> lidar_up_in_camera([frame], to_camera), lidar_up_in_camera([frame], to_camera.T).abs()
        (tensor([1.]), tensor([0.]))
    """
    mounts = rig_mounts(mounts, len(frames))
    rotations = mounts[:, :3, :3].double() @ T_cam_lidar.detach().double().cpu()[:3, :3]
    return (-rotations[:, 1, 2]).float()


def implausible_extrinsic(
    frames: Sequence[Frame], T_cam_lidar: torch.Tensor, mounts: torch.Tensor | None = None
) -> str | None:
    """Say why ``T_cam_lidar`` cannot be near a right extrinsic of these frames, or return ``None``.

    Three tests. The LiDAR must lie within :data:`MAX_LEVER_ARM_M` of the camera. Its z axis must not point down in
    the cameras (:func:`lidar_up_in_camera` below ``-MIN_UP``, mean over the frames: a camera or LiDAR upside down).
    And the frames whose scan sees all around (azimuths over :data:`ALL_AROUND_DEG`) must have their points over at
    least :data:`MIN_COLUMN_COVERAGE` of the image's columns on average. When the inverse transform passes where
    ``T_cam_lidar`` fails, the message says that it looks given in the other direction.

    Args:
        frames: the frames.
        T_cam_lidar: ``(4, 4)`` extrinsic (LiDAR -> camera; the reference camera's with ``mounts``).
        mounts: ``(F, 4, 4)`` for cameras of one rig, or ``None``.

    Returns:
        A sentence for the user, or ``None`` when nothing is wrong.

    Example:
        >>> K = torch.tensor([[50.0, 0.0, 31.5], [0.0, 50.0, 15.5], [0.0, 0.0, 1.0]])
        >>> azimuth = torch.linspace(-math.pi, math.pi, 2000)
        >>> ring = torch.stack([5 * azimuth.cos(), 5 * azimuth.sin(), torch.zeros(2000), torch.rand(2000)], 1)
        >>> to_camera = torch.tensor([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])  # x ahead
        >>> frame = Frame(torch.rand(3, 32, 64), ring, K, to_camera)
        >>> implausible_extrinsic([frame], to_camera) is None
        True
        >>> implausible_extrinsic([frame], to_camera.T)[:34]  # the camera looks up: the ring lands on one row
        'it puts the scans over 12% of the '
    """
    all_around = torch.tensor([_sees_all_around(frame.points) for frame in frames])
    reasons = _failed_tests(frames, T_cam_lidar, mounts, all_around)
    if not reasons:
        return None
    message = "; ".join(reasons)
    inverse = torch.linalg.inv(T_cam_lidar.detach().double())
    if not _failed_tests(frames, inverse, mounts, all_around):
        return (
            f"{message}; its inverse passes: it looks given as camera -> LiDAR, where T_cam_lidar maps LiDAR points "
            "into the camera (p_cam = T @ p_lidar)"
        )
    return f"{message}: check its direction (LiDAR -> camera) and its axes (camera: x right, y down, z forward)"


def _sees_all_around(points: torch.Tensor) -> bool:
    if len(points) == 0:
        return False
    azimuth = torch.atan2(points[:, 1], points[:, 0])
    return bool(torch.rad2deg(azimuth.max() - azimuth.min()) >= ALL_AROUND_DEG)


def _failed_tests(
    frames: Sequence[Frame], T_cam_lidar: torch.Tensor, mounts: torch.Tensor | None, all_around: torch.Tensor
) -> list[str]:
    """Say which tests ``T_cam_lidar`` fails, one sentence each; ``all_around (F,)``: the frames judged by coverage."""
    reasons = []
    distance = float(T_cam_lidar.detach().double().cpu()[:3, 3].norm())
    if distance > MAX_LEVER_ARM_M:
        reasons.append(
            f"it puts the LiDAR {distance:.3g} m from the camera, where one rig's sensors lie within a few metres "
            "(a translation in millimetres or centimetres?)"
        )
    up = float(lidar_up_in_camera(frames, T_cam_lidar, mounts).mean())
    if up < -MIN_UP:
        reasons.append(
            f"it points the LiDAR's z axis (up on common LiDARs) down in the camera ({up:+.2f} up), as if one of the "
            "two were upside down"
        )
    if bool(all_around.any()):
        coverage = float(column_coverage(frames, T_cam_lidar, mounts)[all_around].mean())
        if coverage < MIN_COLUMN_COVERAGE:
            reasons.append(
                f"it puts the scans over {coverage:.0%} of the images' columns, where a LiDAR that sees all around "
                "covers all of them at a right extrinsic"
            )
    return reasons


def warn_if_implausible(
    frames: Sequence[Frame],
    T_cam_lidar: torch.Tensor,
    mounts: torch.Tensor | None = None,
    name: str = "T_init",
    consequence: str = "no search reaches a right extrinsic from it",
) -> bool:
    """Warn (``UserWarning``) with :func:`implausible_extrinsic`'s sentence about ``name``; return whether it did.

    The warning reads ``"{name}: {reason}; {consequence}"``.

    Example:
        >>> K = torch.tensor([[50.0, 0.0, 31.5], [0.0, 50.0, 15.5], [0.0, 0.0, 1.0]])
        >>> frame = Frame(torch.rand(3, 32, 64), torch.rand(100, 4) + torch.tensor([0, 0, 4.0, 0]), K, torch.eye(4))
        >>> warn_if_implausible([frame], torch.eye(4))  # a scan that does not see all around is not judged
        False
    """
    reason = implausible_extrinsic(frames, T_cam_lidar, mounts)
    if reason is None:
        return False
    warnings.warn(f"{name}: {reason}; {consequence}", stacklevel=3)
    return True

"""A spinning LiDAR on a moving vehicle: when each point was measured, and the sweep brought to one instant.

A spinning LiDAR measures its sweep over one turn (100 ms at 10 Hz) while the vehicle moves, so a static scene comes
out sheared: at 10 m/s the points at a 90-degree camera's borders are about 11 cm off (half a period times the
fraction of a turn they lie from the camera's direction). A camera is exposed at one instant (KITTI fires its
cameras when the Velodyne faces forward), so an extrinsic is only well defined between the image and the scan as
it was at that instant. :func:`sweep_time_offsets` gives each point's time from its azimuth;
:func:`deskew_points` moves the points to where the LiDAR saw them at the reference instant, under a constant
velocity and turn rate of the sensor over the sweep (a twist in its own frame); :func:`rigid_twist` carries a
twist measured elsewhere on the vehicle (an IMU) to the LiDAR.
"""

from __future__ import annotations

import math

import torch

from kcalib._checks import check_float_tensor, check_transform


def sweep_time_offsets(
    points: torch.Tensor, period_s: float = 0.1, counter_clockwise: bool = False, reference_azimuth: float = 0.0
) -> torch.Tensor:
    """Time of each point's measurement relative to the instant the beam faced ``reference_azimuth``.

    The azimuth is ``atan2(y, x)`` in the LiDAR frame (z up). Points a fraction ``f`` of a turn past the reference
    (in the direction of rotation) were measured ``f * period_s`` after it, those before it earlier, so the offsets
    lie in ``[-period_s / 2, period_s / 2)``: the sweep's seam is opposite the reference.

    Args:
        points: ``(N, 3+)`` points in the LiDAR frame.
        period_s: duration of one turn, seconds.
        counter_clockwise: the direction of rotation seen from above: Velodyne sensors turn clockwise (KITTI's
            HDL-64E too, by its data: see :class:`kcalib.data.KittiRawFrames`), Ouster sensors counter-clockwise.
        reference_azimuth: azimuth (radians) of the beam at the reference instant (KITTI: 0, facing forward).

    Returns:
        ``(N,)`` seconds, in the points' dtype.

    Example:
        >>> pts = torch.tensor([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, -10.0, 0.0]])  # ahead, left, right
        >>> sweep_time_offsets(pts)  # clockwise: the left was measured before the reference, the right after
        tensor([ 0.0000, -0.0250,  0.0250])
    """
    check_float_tensor(points, "points")
    if points.dim() != 2 or points.shape[1] < 3:
        raise ValueError(f"points must be (N, 3+), got {tuple(points.shape)}")
    if not period_s > 0:
        raise ValueError(f"period_s must be > 0, got {period_s}")
    turned = torch.atan2(points[:, 1], points[:, 0]) - reference_azimuth  # counter-clockwise from the reference
    if not counter_clockwise:
        turned = -turned
    ahead = torch.remainder(turned + math.pi, 2 * math.pi) - math.pi  # in [-pi, pi)
    return ahead / (2 * math.pi) * period_s


def _check_twist(velocity: torch.Tensor, angular_velocity: torch.Tensor) -> None:
    for value, name in ((velocity, "velocity"), (angular_velocity, "angular_velocity")):
        check_float_tensor(value, name)
        if value.shape != (3,):
            raise ValueError(f"{name} must be (3,), got {tuple(value.shape)}")


def deskew_points(
    points: torch.Tensor, velocity: torch.Tensor, angular_velocity: torch.Tensor, time_offsets: torch.Tensor
) -> torch.Tensor:
    """Move each point to where the LiDAR would have seen it at the reference instant (static scene).

    With the sensor's constant body twist ``xi = (velocity, angular_velocity)`` (its own frame), a point measured
    ``dt`` after the reference instant at ``p`` lies at ``exp(dt * xi) @ p`` in the sensor frame of that instant.
    Columns after the third (intensity, ring) are kept as they are.

    Args:
        points: ``(N, 3+)`` points in the LiDAR frame, as measured.
        velocity: ``(3,)`` the LiDAR's velocity in its own frame, m/s.
        angular_velocity: ``(3,)`` its turn rate in its own frame, rad/s.
        time_offsets: ``(N,)`` each point's time after the reference instant, seconds (:func:`sweep_time_offsets`).

    Returns:
        ``(N, 3+)`` points, same dtype.

    Example:
        >>> pts = torch.tensor([[0.0, -10.0, 0.0, 0.5]])  # to the right, measured 25 ms after the camera fired
        >>> deskew_points(pts, torch.tensor([10.0, 0.0, 0.0]), torch.zeros(3), sweep_time_offsets(pts))
        tensor([[  0.2500, -10.0000,   0.0000,   0.5000]])
    """
    check_float_tensor(points, "points")
    if points.dim() != 2 or points.shape[1] < 3:
        raise ValueError(f"points must be (N, 3+), got {tuple(points.shape)}")
    _check_twist(velocity, angular_velocity)
    if time_offsets.shape != (len(points),):
        raise ValueError(f"time_offsets must be ({len(points)},) like points, got {tuple(time_offsets.shape)}")
    # Every point moves by exp(dt * xi) for one twist xi: the rotation axis is shared, so Rodrigues' formula and the
    # SE(3) left Jacobian reduce to per-point scalars on fixed cross products (kornia's batched Se3.exp builds a
    # 4x4 matrix per point: 54 ms against 8 ms on a 120k-point scan, benchmarks/geometry_ops.py on 2 cores).
    dtype = torch.promote_types(points.dtype, torch.float64)
    xyz = points[:, :3].to(dtype)
    dt = time_offsets.to(dtype)[:, None]
    v, w = velocity.to(dtype), angular_velocity.to(dtype)
    rate = torch.linalg.vector_norm(w)
    if float(rate.detach()) == 0.0:
        moved = xyz + dt * v
    else:
        axis = w / rate
        theta = dt * rate
        small = theta.abs() < 1e-4
        safe = torch.where(small, torch.ones_like(theta), theta)
        sin, one_minus_cos = torch.sin(theta), 1 - torch.cos(theta)
        # (1 - cos t) / t and (t - sin t) / t, with their series near 0 (where the division loses digits)
        c1 = torch.where(small, theta / 2, one_minus_cos / safe)
        c2 = torch.where(small, theta.square() / 6, (theta - sin) / safe)
        k_p = torch.linalg.cross(axis.expand_as(xyz), xyz)
        kk_p = torch.linalg.cross(axis.expand_as(xyz), k_p)
        k_v = torch.linalg.cross(axis, v)
        kk_v = torch.linalg.cross(axis, k_v)
        moved = xyz + sin * k_p + one_minus_cos * kk_p + dt * (v + c1 * k_v + c2 * kk_v)
    return torch.cat([moved.to(points.dtype), points[:, 3:]], dim=1)


def rigid_twist(
    velocity: torch.Tensor, angular_velocity: torch.Tensor, T_b_a: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Carry the body twist of frame ``a`` to frame ``b``, both fixed on one rigid vehicle.

    ``T_b_a`` maps points of ``a`` into ``b`` (e.g. KITTI's ``calib_imu_to_velo``: IMU -> Velodyne). ``b`` turns
    like ``a`` and its origin moves with ``a``'s velocity plus the turn rate times the lever arm.

    Args:
        velocity: ``(3,)`` velocity of ``a``'s origin in ``a``'s frame, m/s.
        angular_velocity: ``(3,)`` turn rate in ``a``'s frame, rad/s.
        T_b_a: ``(4, 4)`` transform from ``a`` to ``b``.

    Returns:
        ``(velocity (3,), angular_velocity (3,))`` of ``b`` in ``b``'s frame.

    Example:
        >>> T = torch.eye(4); T[1, 3] = -1.0  # b's origin 1 m to the left of a's (y left)
        >>> rigid_twist(torch.zeros(3), torch.tensor([0.0, 0.0, 1.0]), T)  # a turns left at 1 rad/s
        (tensor([-1.,  0.,  0.]), tensor([0., 0., 1.]))
    """
    _check_twist(velocity, angular_velocity)
    check_transform(T_b_a, "T_b_a")
    if T_b_a.shape != (4, 4):
        raise ValueError(f"T_b_a must be one (4, 4) transform, got {tuple(T_b_a.shape)}")
    R, t = T_b_a[:3, :3].to(velocity.dtype), T_b_a[:3, 3].to(velocity.dtype)
    lever = -R.T @ t  # b's origin in a's frame
    return R @ (velocity + torch.linalg.cross(angular_velocity, lever)), R @ angular_velocity

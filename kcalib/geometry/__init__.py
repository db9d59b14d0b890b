"""Differentiable rigid-body and camera geometry (pinhole, OpenCV and fisheye lenses) on :mod:`kornia.geometry`."""

from kcalib.geometry.camera import (
    Camera,
    backproject_depth,
    lidar_to_pixels,
    project_points,
    scale_intrinsics,
    transform_points,
)
from kcalib.geometry.lidar import raise_elevation, surface_incidence
from kcalib.geometry.metrics import PoseErrors, geodesic_error, pose_errors
from kcalib.geometry.motion import deskew_points, rigid_twist, sweep_time_offsets
from kcalib.geometry.se3 import (
    extrinsic_change,
    invert_transform,
    random_miscalibration,
    transform_to_vec,
    vec_to_transform,
)

__all__ = [
    "Camera",
    "PoseErrors",
    "backproject_depth",
    "deskew_points",
    "extrinsic_change",
    "geodesic_error",
    "invert_transform",
    "lidar_to_pixels",
    "pose_errors",
    "project_points",
    "raise_elevation",
    "random_miscalibration",
    "rigid_twist",
    "scale_intrinsics",
    "surface_incidence",
    "sweep_time_offsets",
    "transform_points",
    "transform_to_vec",
    "vec_to_transform",
]

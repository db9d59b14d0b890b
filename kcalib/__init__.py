"""kcalib: CalibDNN LiDAR-camera extrinsic calibration as a Kornia-style differentiable-geometry library.

The extrinsic everywhere is ``T_cam_lidar`` (4x4), which maps LiDAR points into the camera frame:
``p_cam = T_cam_lidar @ p_lidar``, as KITTI's ``Tr_velo_to_cam``.
"""

from kcalib import data, geometry, losses, models, render
from kcalib.models import CalibDNN, CalibDNNConfig, Cascade

__version__ = "0.1.0"

__all__ = ["CalibDNN", "CalibDNNConfig", "Cascade", "__version__", "data", "geometry", "losses", "models", "render"]

"""Bring frames to a fixed network input size, adjusting K to match."""

from __future__ import annotations

import torch.nn.functional as F

from kcalib._checks import check_image_size
from kcalib.data.frame import Frame
from kcalib.geometry.camera import scale_intrinsics


def resize_frame(frame: Frame, image_size: tuple[int, int]) -> Frame:
    """Resize the image to ``(H, W)`` (bilinear, antialiased) and scale ``K`` with it (the distortion is kept).

    ``K`` follows :func:`kcalib.geometry.scale_intrinsics`. The aspect ratio may change, as in the paper's RELLIS-3D
    preprocessing (1920x1200 -> 1242x375).

    Example:
        >>> import torch
        >>> f = Frame(torch.zeros(3, 4, 8), torch.ones(1, 4), torch.tensor([[8.0, 0, 3.5], [0, 8, 1.5], [0, 0, 1]]),
        ...           torch.eye(4))
        >>> resize_frame(f, (2, 4)).K
        tensor([[4.0000, 0.0000, 1.5000],
                [0.0000, 4.0000, 0.5000],
                [0.0000, 0.0000, 1.0000]])
    """
    size = check_image_size(image_size)
    image = F.interpolate(frame.image[None], size=size, mode="bilinear", antialias=True, align_corners=False)
    K = scale_intrinsics(frame.K, frame.image_size, size)
    return Frame(image[0].clamp(0, 1), frame.points, K, frame.T_cam_lidar, frame.name, frame.distortion,
                 frame.camera_model)  # fmt: skip


def pad_frame(frame: Frame, image_size: tuple[int, int]) -> Frame:
    """Zero-pad the image on the right and bottom to ``(H, W)``; ``K`` is unchanged (the origin stays put).

    This is the paper's treatment of KITTI 2011_09_30 (1226x370 padded to 1242x375).

    Raises:
        ValueError: if the image is larger than ``image_size`` in either dimension (resize it instead).
    """
    height, width = check_image_size(image_size)
    h0, w0 = frame.image_size
    if h0 > height or w0 > width:
        raise ValueError(f"image_size {image_size} is smaller than the image {h0}x{w0} of {frame.name!r}; resize it")
    image = F.pad(frame.image, (0, width - w0, 0, height - h0))
    return Frame(image, frame.points, frame.K, frame.T_cam_lidar, frame.name, frame.distortion, frame.camera_model)

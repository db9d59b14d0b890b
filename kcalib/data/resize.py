"""Bring frames to a fixed network input size, adjusting K to match, and the one preprocessing of network inputs."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from kcalib._checks import check_image_size
from kcalib.data.frame import Frame
from kcalib.geometry.camera import Camera, scale_intrinsics
from kcalib.render import densify_depth, depth_map

FITS = ("resize", "pad")


def _fit_image(
    image: torch.Tensor, K: torch.Tensor | Camera, size: tuple[int, int], fit: str
) -> tuple[torch.Tensor, torch.Tensor | Camera]:
    """Resize (bilinear, antialiased; ``K`` scaled) or zero-pad (right and bottom; ``K`` kept) ``(B, 3, H, W)``."""
    given = tuple(image.shape[-2:])
    if given == tuple(size):
        return image, K
    if fit == "pad":
        if given[0] > size[0] or given[1] > size[1]:
            raise ValueError(f"image_size {tuple(size)} is smaller than the image {given[0]}x{given[1]}; resize it")
        return F.pad(image, (0, size[1] - given[1], 0, size[0] - given[0])), K
    if fit != "resize":
        raise ValueError(f"fit must be one of {FITS}, got {fit!r}")
    image = F.interpolate(image, size=size, mode="bilinear", antialias=True, align_corners=False).clamp(0, 1)
    return image, K.resized(size, given) if isinstance(K, Camera) else scale_intrinsics(K, given, size)


@dataclass
class NetworkInputs:
    """What CalibDNN sees: the image and the depth maps at its input size, with the camera of that size.

    Attributes:
        image: ``(B, 3, h, w)`` in ``[0, 1]``.
        depth: ``(B, 1, h, w)`` z-buffered depth in metres (0: no return).
        depth_dense: ``depth`` densified by the max-pool of the configuration (``depth`` itself for kernel 1).
        K: the ``(B, 3, 3)`` camera matrix (or :class:`~kcalib.geometry.Camera`) of the ``(h, w)`` image.
    """

    image: torch.Tensor
    depth: torch.Tensor
    depth_dense: torch.Tensor
    K: torch.Tensor | Camera


def prepare_network_inputs(
    image: torch.Tensor,
    points: torch.Tensor,
    K: torch.Tensor | Camera,
    T_cam_lidar: torch.Tensor,
    image_size: tuple[int, int],
    densify_kernel: int = 5,
    lengths: torch.Tensor | None = None,
    fit: str = "resize",
) -> NetworkInputs:
    """Make CalibDNN's inputs: the one preprocessing that training data and :meth:`kcalib.CalibDNN.calibrate` share.

    The image is brought to ``image_size`` (``fit="resize"``: bilinear, antialiased, ``K`` scaled with
    :func:`kcalib.geometry.scale_intrinsics`; ``"pad"``: zero-padded on the right and bottom, ``K`` kept), the
    points are z-buffered at that size with ``T_cam_lidar`` and the depth densified by a ``densify_kernel`` max-pool
    (:func:`kcalib.render.densify_depth`).

    Args:
        image: ``(B, 3, H, W)`` in ``[0, 1]``.
        points: ``(B, N, 3|4)`` LiDAR points.
        K: ``(B, 3, 3)`` camera matrices of the given image, or a :class:`~kcalib.geometry.Camera`.
        T_cam_lidar: ``(B, 4, 4)`` extrinsics to render with (LiDAR -> camera).
        image_size: network input ``(h, w)``.
        densify_kernel: the max-pool of :func:`kcalib.render.densify_depth` (the paper's; 1: no densification).
        lengths: valid points per padded cloud ``(B,)``.
        fit: ``"resize"`` or ``"pad"``.

    Example:
        >>> K = torch.tensor([[[8.0, 0, 3.5], [0, 8, 1.5], [0, 0, 1]]])
        >>> inputs = prepare_network_inputs(torch.zeros(1, 3, 4, 8), torch.tensor([[[0.0, 0, 5]]]), K,
        ...                                 torch.eye(4)[None], (2, 4), densify_kernel=1)
        >>> inputs.image.shape, inputs.depth[0, 0]
        (torch.Size([1, 3, 2, 4]), tensor([[0., 0., 0., 0.],
                [0., 0., 5., 0.]]))
    """
    size = check_image_size(image_size)
    image, K = _fit_image(image, K, size, fit)
    depth = depth_map(points, K, T_cam_lidar, size, lengths=lengths)
    dense = densify_depth(depth, densify_kernel) if densify_kernel > 1 else depth
    return NetworkInputs(image, depth, dense, K)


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
    image, K = _fit_image(frame.image[None], frame.K, check_image_size(image_size), "resize")
    return Frame(image[0], frame.points, K, frame.T_cam_lidar, frame.name, frame.distortion, frame.camera_model)


def pad_frame(frame: Frame, image_size: tuple[int, int]) -> Frame:
    """Zero-pad the image on the right and bottom to ``(H, W)``; ``K`` is unchanged (the origin stays put).

    This is the paper's treatment of KITTI 2011_09_30 (1226x370 padded to 1242x375).

    Raises:
        ValueError: if the image is larger than ``image_size`` in either dimension (resize it instead).
    """
    try:
        image, _ = _fit_image(frame.image[None], frame.K, check_image_size(image_size), "pad")
    except ValueError as err:
        raise ValueError(f"{err} (frame {frame.name!r})") from None
    return Frame(image[0], frame.points, frame.K, frame.T_cam_lidar, frame.name, frame.distortion, frame.camera_model)

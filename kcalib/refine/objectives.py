"""Training-free image/LiDAR agreement scores, differentiable w.r.t. the extrinsic.

Each objective is built once per frame (its image-side maps and LiDAR-side features do not depend on the pose)
and then scored for any ``T_cam_lidar``; higher is better aligned.

- ``"edges"``: LiDAR depth-discontinuity points (range jumps between neighbours of the scan's range image, the
  nearer point of each jump) sampled, bilinearly, on a smoothed image-edge map (Canny edges' distance transform,
  ``exp(-d / scale)``). Coarse-to-fine through ``scale``.
- ``"soft_edges"``: the same edge map correlated with the gradient magnitude of the depth map rendered by the soft
  splatting rasterizer, so the gradient w.r.t. the pose flows through :func:`kcalib.render.soft_depth_map`.
- ``"nmi"``: normalised mutual information (kornia) between LiDAR reflectance and the image intensity sampled at
  the projected points, on a Gaussian pyramid of the image (``scale / 4`` pixels). Studholme's NMI, in ``[1, 2]``;
  1 (independent, the least) when fewer than 32 points fall in the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from kornia.filters import gaussian_blur2d, spatial_gradient
from kornia.losses import normalized_mutual_information_loss
from scipy.ndimage import distance_transform_edt

from kcalib.data.frame import Frame
from kcalib.geometry import lidar_to_pixels
from kcalib.render import image_edges, lidar_edge_points, soft_depth_map

OBJECTIVES = ("edges", "soft_edges", "nmi")
_MIN_NMI_POINTS = 32


def image_edge_distance(image: torch.Tensor, sigma: float = 2.0) -> torch.Tensor:
    """Distance in pixels to the nearest Canny edge (:func:`kcalib.render.image_edges`) of an image, ``(H, W)``."""
    edges = image_edges(image[None].float(), sigma=sigma)[0, 0].cpu().numpy()
    return torch.from_numpy(distance_transform_edt(~edges).astype(np.float32))


@dataclass
class FrameObjective:
    """Pose-independent data of one frame for the objectives (built by :func:`prepare_frame`)."""

    frame: Frame
    edge_distance: torch.Tensor  # (H, W) pixels
    edge_points: torch.Tensor  # (M, 3)
    gray: torch.Tensor  # (H, W) in [0, 1]
    blurred: dict = field(default_factory=dict)  # scale -> gray image blurred for that scale

    def gray_at(self, scale: float) -> torch.Tensor:
        """Return the grey image blurred with a Gaussian of ``scale / 4`` pixels (the NMI pyramid)."""
        if scale not in self.blurred:
            sigma = max(scale / 4.0, 0.5)
            size = 2 * math.ceil(3 * sigma) + 1
            self.blurred[scale] = gaussian_blur2d(self.gray[None, None], (size, size), (sigma, sigma))[0, 0]
        return self.blurred[scale]


def prepare_frame(frame: Frame, canny_sigma: float = 2.0, min_jump_m: float = 0.5) -> FrameObjective:
    """Compute the image-edge distance map and the LiDAR edge points of one frame."""
    return FrameObjective(
        frame,
        image_edge_distance(frame.image, canny_sigma),
        lidar_edge_points(frame.points, min_jump_m),
        frame.image.mean(0),
    )


def _sample(image: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of ``image (H, W)`` at pixel coordinates ``uv (..., N, 2)`` (centres on integers), 0 outside.

    Returns ``(..., N)``; all the leading rows in one ``grid_sample``.
    """
    height, width = image.shape
    grid = torch.stack([(uv[..., 0] + 0.5) / width * 2 - 1, (uv[..., 1] + 0.5) / height * 2 - 1], dim=-1)
    rows = grid.reshape(1, -1, uv.shape[-2], 2)
    samples = F.grid_sample(image[None, None], rows, align_corners=False, padding_mode="zeros")[0, 0]
    return samples.reshape(uv.shape[:-1])


def edge_alignment(obj: FrameObjective, T_cam_lidar: torch.Tensor, scale: float = 2.0) -> torch.Tensor:
    """How close the LiDAR depth edges that land in the image fall to image edges, for one or many poses.

    The mean of ``exp(-d / scale)`` over the frame's depth-edge points inside the image, ``d`` the distance in pixels
    to the nearest Canny edge. Averaging over the points *inside* (not over all) keeps a pose from gaining by pushing
    edge points out of view. It is a cue independent of NMI's reflectance/grey statistics, so a pose both prefer is
    unlikely to be a false maximum of either.

    Args:
        obj: the frame's prepared data (:func:`prepare_frame`).
        T_cam_lidar: ``(P, 4, 4)`` or ``(4, 4)`` extrinsics, LiDAR -> camera.
        scale: edge-map falloff, pixels.

    Returns:
        ``(P,)`` scores in ``[0, 1]`` (``()`` for one pose); 0 when no edge point lands in the image.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> obj = prepare_frame(Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4)))
        >>> edge_alignment(obj, torch.eye(4).expand(2, 4, 4)).shape
        torch.Size([2])
    """
    single = T_cam_lidar.dim() == 2
    T = (T_cam_lidar[None] if single else T_cam_lidar).to(obj.frame.points.dtype)
    points = obj.edge_points[None].expand(len(T), -1, -1)
    uv, _, valid = lidar_to_pixels(points, obj.frame.camera.batched(len(T)), T)
    height, width = obj.frame.image_size
    inside = valid & (uv[..., 0] >= 0) & (uv[..., 0] <= width - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= height - 1)
    edge_map = torch.exp(-obj.edge_distance / scale)
    values = _sample(edge_map, uv) * inside
    result = values.sum(-1) / inside.sum(-1).clamp_min(1)
    return result[0] if single else result


def score(obj: FrameObjective, T_cam_lidar: torch.Tensor, objective: str, scale: float) -> torch.Tensor:
    """Agreement of one frame at ``T_cam_lidar (4, 4)`` (higher is better), differentiable w.r.t. ``T_cam_lidar``.

    Args:
        obj: the frame's prepared data.
        T_cam_lidar: extrinsic, LiDAR -> camera.
        objective: one of :data:`OBJECTIVES`.
        scale: edge-map smoothing in pixels (``exp(-distance / scale)``); the coarse-to-fine schedule lowers it.
    """
    frame = obj.frame
    T = T_cam_lidar.to(frame.points.dtype)
    edge_map = torch.exp(-obj.edge_distance / scale)
    if objective == "edges":
        uv, _, valid = lidar_to_pixels(obj.edge_points[None], frame.camera, T[None])
        uv = torch.where(valid[0, :, None], uv[0], torch.full_like(uv[0], -1e4))
        return _sample(edge_map, uv).mean()
    if objective == "soft_edges":
        depth, alpha = soft_depth_map(frame.points, frame.camera, T, frame.image_size, sigma=0.5, tau=0.5)
        inverse = torch.where(alpha > 1e-3, alpha / (depth + 1e-3), torch.zeros_like(depth))  # inverse depth
        smooth = gaussian_blur2d(inverse[None], (7, 7), (1.5, 1.5))
        magnitude = spatial_gradient(smooth).square().sum(2).add(1e-12).sqrt()[0, 0]
        return (magnitude * edge_map).sum() / magnitude.sum().clamp_min(1e-9)
    if objective == "nmi":
        if frame.points.shape[1] < 4:
            where = f" of frame {frame.name!r}" if frame.name else ""
            raise ValueError(
                f'objective "nmi" needs LiDAR intensity, but the points{where} have '
                f'{frame.points.shape[1]} columns; pass (N, 4) points or use "edges"'
            )
        uv, _, valid = lidar_to_pixels(frame.points[None], frame.camera, T[None])
        h, w = frame.image_size
        inside = valid[0] & (uv[0, :, 0] > 0) & (uv[0, :, 0] < w - 1) & (uv[0, :, 1] > 0) & (uv[0, :, 1] < h - 1)
        if int(inside.sum()) < _MIN_NMI_POINTS:  # too few points in the image for a histogram: no information
            return uv.sum() * 0.0 + 1.0  # Studholme's NMI lies in [1, 2]; 1: independent
        gray = _sample(obj.gray_at(scale), torch.where(inside[:, None], uv[0], torch.zeros_like(uv[0])))
        reflectance = frame.points[:, 3].clamp(0, 1)
        return -normalized_mutual_information_loss(
            gray[None], reflectance[None], input_mask=inside, target_mask=inside, num_bins=32
        )[0]
    raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")

"""Pinhole camera geometry: rigid transform of points, projection, back-projection.

Pixel convention (shared by :mod:`kcalib.render` and :func:`backproject_depth`): pixel centres lie on integer
coordinates, as in OpenCV and KITTI's calibration. The pixel in column ``j`` and row ``i`` has its centre at
``(u, v) = (j, i)`` and covers ``[j - 0.5, j + 0.5) x [i - 0.5, i + 0.5)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import torch
import torch.nn.functional as F
from kornia.geometry.calibration import distort_points, undistort_points
from kornia.geometry.camera import distort_points_kannala_brandt, undistort_points_kannala_brandt
from kornia.geometry.camera import project_points as kornia_project_points
from kornia.geometry.depth import depth_to_3d_v2

from kcalib._checks import (
    check_depth_map,
    check_finite,
    check_float_tensor,
    check_image_size,
    check_intrinsics,
    check_same_batch,
    check_transform,
)


def transform_points(T: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
    """Apply rigid transforms to batches of points: ``p_a = R p_b + t``.

    Equivalent to :func:`kornia.geometry.linalg.transform_points` for rigid ``T``, without the homogeneous
    division (one fused ``baddbmm``; see ``benchmarks/geometry_ops.py`` for the ratio).

    Args:
        T: rigid transforms ``T_a_b`` of shape ``(B, 4, 4)`` (for example ``T_cam_lidar``).
        pts: points in frame ``b`` of shape ``(B, N, 3)``, or ``(B, N, 4)`` whose 4th channel (intensity) is ignored.

    Returns:
        Points in frame ``a``, shape ``(B, N, 3)``.

    Example:
        >>> T = torch.eye(4)[None].clone()
        >>> T[0, :3, 3] = torch.tensor([1.0, 0.0, 0.0])
        >>> transform_points(T, torch.zeros(1, 2, 3))
        tensor([[[1., 0., 0.],
                 [1., 0., 0.]]])
    """
    check_transform(T, "T")
    check_float_tensor(pts, "pts")
    if T.dim() != 3:
        raise ValueError(f"T must have shape (B, 4, 4), got shape {tuple(T.shape)}")
    if pts.dim() != 3 or pts.shape[-1] not in (3, 4):
        raise ValueError(f"pts must have shape (B, N, 3) or (B, N, 4), got shape {tuple(pts.shape)}")
    check_same_batch("T", T, "pts", pts)
    xyz = pts[..., :3]
    return torch.baddbmm(T[:, None, :3, 3], xyz, T[:, :3, :3].transpose(1, 2))


def project_points(
    pts_cam: torch.Tensor, K: torch.Tensor | Camera, min_depth: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project camera-frame points to pixels, masking points at or behind the camera.

    :func:`kornia.geometry.camera.project_points` divides by ``z`` whatever its sign, so a point behind the camera
    lands mirrored inside the image. Here such points are marked invalid and their pixel coordinates are NaN, so
    that using them by mistake is loud. The gradient is finite for every point (invalid points get zero gradient).

    Args:
        pts_cam: points in the camera frame (x right, y down, z forward) of shape ``(B, N, 3)``.
        K: camera matrices of shape ``(B, 3, 3)``, or a :class:`Camera` (with lens distortion).
        min_depth: points with ``z <= min_depth`` (metres) are invalid.

    Returns:
        ``(uv, z, valid)``: pixel coordinates ``(B, N, 2)`` as ``(u, v) = (column, row)`` with pixel centres on
        integers (NaN where invalid), depths ``z`` ``(B, N)``, and the boolean mask ``valid`` ``(B, N)`` (with a
        distorted camera, points beyond its :attr:`Camera.max_radius` are invalid too).
        Points outside the image are still valid here: the image size is not known to this function.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 50.0], [0.0, 100.0, 25.0], [0.0, 0.0, 1.0]]])
        >>> uv, z, valid = project_points(torch.tensor([[[0.0, 0.0, 2.0], [0.0, 0.0, -2.0]]]), K)
        >>> uv
        tensor([[[50., 25.],
                 [nan, nan]]])
        >>> valid
        tensor([[ True, False]])
    """
    check_float_tensor(pts_cam, "pts_cam")
    if pts_cam.dim() != 3 or pts_cam.shape[-1] != 3:
        raise ValueError(f"pts_cam must have shape (B, N, 3), got shape {tuple(pts_cam.shape)}")
    if isinstance(K, Camera) and K.is_distorted:
        uv, z, valid = K.project(pts_cam, min_depth)
        return torch.where(valid[..., None], uv, torch.full_like(uv, float("nan"))), z, valid
    if isinstance(K, Camera):
        K = K.batched(pts_cam.shape[0]).K
    check_intrinsics(K, "K")
    if K.dim() != 3:
        raise ValueError(f"K must have shape (B, 3, 3), got shape {tuple(K.shape)}")
    check_same_batch("pts_cam", pts_cam, "K", K)
    z = pts_cam[..., 2]
    valid = z > min_depth
    safe = torch.where(valid[..., None], pts_cam, torch.ones_like(pts_cam))
    uv = kornia_project_points(safe, K[:, None])
    uv = torch.where(valid[..., None], uv, torch.full_like(uv, float("nan")))
    return uv, z, valid


def lidar_to_pixels(
    pts: torch.Tensor, K: torch.Tensor | Camera, T_cam_lidar: torch.Tensor, min_depth: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project LiDAR points straight to pixels with one fused product ``K [R | t]``.

    The same result as :func:`transform_points` followed by :func:`project_points` (tested), in one ``baddbmm``
    instead of two products and a homogeneous division per stage: this is the hot path of the depth-map renderers.
    Inputs are not validated here; the public callers validate them once.

    Args:
        pts: LiDAR points of shape ``(B, N, 3)`` or ``(B, N, 4)`` (the 4th channel is ignored).
        K: camera matrices of shape ``(B, 3, 3)``, or a :class:`Camera`: with distortion, the points go to the
            camera frame with one ``baddbmm`` and through :meth:`Camera.project`.
        T_cam_lidar: extrinsics mapping LiDAR points into the camera frame, shape ``(B, 4, 4)``.
        min_depth: points with camera depth ``z <= min_depth`` are invalid.

    Returns:
        ``(uv, z, valid)``: pixel coordinates ``(B, N, 2)`` (pixel centres on integers; undefined where invalid,
        never NaN-checked), camera depths ``(B, N)``, and the mask ``valid = z > min_depth`` ``(B, N)``.

    Example:
        >>> K = torch.tensor([[[100.0, 0.0, 50.0], [0.0, 100.0, 25.0], [0.0, 0.0, 1.0]]])
        >>> uv, z, valid = lidar_to_pixels(torch.tensor([[[0.0, 0.0, 2.0]]]), K, torch.eye(4)[None])
        >>> uv, z
        (tensor([[[50., 25.]]]), tensor([[2.]]))
    """
    if isinstance(K, Camera):
        if K.is_distorted:
            T = T_cam_lidar.to(pts.dtype)
            cam = torch.baddbmm(T[:, None, :3, 3], pts[..., :3], T[:, :3, :3].transpose(1, 2))
            return K.project(cam, min_depth)
        K = K.batched(pts.shape[0]).K
    P = K.to(pts.dtype) @ T_cam_lidar[:, :3, :].to(pts.dtype)
    # Channels-first product (B, 3, N): measured 4-7x faster than (B, N, 3) @ (3, 3) for a 120k-point scan.
    uvw = torch.baddbmm(P[:, :, 3:], P[:, :, :3], pts[..., :3].transpose(1, 2))
    z = uvw[:, 2]
    valid = z > min_depth
    z_safe = torch.where(valid, z, torch.ones_like(z))
    return (uvw[:, :2] / z_safe[:, None]).transpose(1, 2), z, valid


def backproject_depth(depth: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Back-project the valid pixels of depth maps to camera-frame point clouds.

    Uses :func:`kornia.geometry.depth.depth_to_3d_v2` with this module's pixel convention (centres on integers).
    Pixels with depth ``<= 0`` (no return) are dropped; the clouds are packed to the front and zero-padded to the
    largest count, in row-major pixel order. The points are differentiable with respect to ``depth``.

    Args:
        depth: depth maps in metres of shape ``(B, 1, H, W)``; 0 means no return.
        K: camera matrices of shape ``(B, 3, 3)``.

    Returns:
        ``(points, lengths)``: camera-frame points ``(B, M, 3)`` with ``M`` the largest number of valid pixels,
        and ``lengths`` ``(B,)`` (int64), the number of valid points of each cloud.

    Example:
        >>> K = torch.tensor([[[10.0, 0.0, 1.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]]])
        >>> depth = torch.zeros(1, 1, 3, 3)
        >>> depth[0, 0, 1, 1] = 5.0
        >>> points, lengths = backproject_depth(depth, K)
        >>> points, lengths
        (tensor([[[0., 0., 5.]]]), tensor([1]))
    """
    check_depth_map(depth, "depth")
    check_finite(depth, "depth")
    check_intrinsics(K, "K")
    if K.dim() != 3:
        raise ValueError(f"K must have shape (B, 3, 3), got shape {tuple(K.shape)}")
    check_same_batch("depth", depth, "K", K)
    batch = depth.shape[0]
    xyz = depth_to_3d_v2(depth[:, 0], K.to(depth.dtype)).reshape(batch, -1, 3)
    valid = (depth > 0).reshape(batch, -1)
    lengths = valid.sum(dim=1)
    n_max = int(lengths.max()) if batch else 0
    # A stable sort of the "invalid" flags moves the valid pixels to the front, keeping their order.
    order = torch.sort((~valid).to(torch.uint8), dim=1, stable=True).indices[:, :n_max]
    points = torch.gather(xyz, 1, order[..., None].expand(-1, -1, 3))
    keep = torch.arange(n_max, device=depth.device)[None, :] < lengths[:, None]
    return points * keep[..., None].to(points.dtype), lengths


def scale_intrinsics(K: torch.Tensor, from_size: tuple[int, int], to_size: tuple[int, int]) -> torch.Tensor:
    """Camera matrices for an image resized from ``from_size`` to ``to_size`` (both ``(H, W)``).

    With pixel centres on integers a pixel coordinate maps as ``u' = s_x (u + 1/2) - 1/2`` with ``s_x = W' / W``,
    so ``f_x' = s_x f_x`` and ``c_x' = s_x (c_x + 1/2) - 1/2`` (likewise in y).

    Args:
        K: camera matrices ``(*, 3, 3)``.
        from_size: original ``(H, W)``.
        to_size: new ``(H', W')``.

    Returns:
        Scaled camera matrices ``(*, 3, 3)``.

    Example:
        >>> K = torch.tensor([[8.0, 0.0, 3.5], [0.0, 8.0, 1.5], [0.0, 0.0, 1.0]])
        >>> scale_intrinsics(K, (4, 8), (2, 4))
        tensor([[4.0000, 0.0000, 1.5000],
                [0.0000, 4.0000, 0.5000],
                [0.0000, 0.0000, 1.0000]])
    """
    check_intrinsics(K, "K")
    sy, sx = to_size[0] / from_size[0], to_size[1] / from_size[1]
    scale = torch.tensor([sx, sy], dtype=K.dtype, device=K.device)
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] * sx
    out[..., 1, 1] = K[..., 1, 1] * sy
    out[..., :2, 2] = scale * (K[..., :2, 2] + 0.5) - 0.5
    return out


RADTAN_NAMES = ("radtan", "plumb_bob", "rational_polynomial", "opencv", "pinhole", "brown_conrady")
FISHEYE_NAMES = ("fisheye", "equidistant", "kannala_brandt", "kb4")
RADTAN_SIZES = (4, 5, 8, 12, 14)
# Radii (normalized, z = 1 plane) up to which a lens model is searched for the first fold of its radial map.
_RADTAN_SEARCH_RADIUS = 5.0
_SEARCH_STEPS = 2000


@dataclass(frozen=True, eq=False)
class Camera:
    """A camera: pinhole matrix, lens distortion, model and image size, taken by every projection in kcalib.

    Wherever kcalib takes ``K`` (:func:`lidar_to_pixels`, :func:`project_points`, :func:`kcalib.render.depth_map`,
    :func:`kcalib.render.soft_depth_map`, :meth:`kcalib.CalibDNN.calibrate`, the refinement objectives, the
    figures) it also takes a ``Camera``; a plain ``K`` tensor, or a ``Camera`` without distortion, takes the
    undistorted fast path of today.

    Models (OpenCV's conventions, so coefficients from ``cv2.calibrateCamera`` / ``cv2.fisheye.calibrate`` and
    ROS ``CameraInfo`` carry over):

    - ``"radtan"`` (also ``"plumb_bob"``, ``"rational_polynomial"``, ``"opencv"``): OpenCV's pinhole model with
      4, 5, 8, 12 or 14 coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]])``, applied with
      :func:`kornia.geometry.calibration.distort_points` (as ``cv2.projectPoints``).
    - ``"fisheye"`` (also ``"equidistant"``, ``"kannala_brandt"``): Kannala-Brandt with 4 coefficients
      ``(k1, k2, k3, k4)``, :func:`kornia.geometry.camera.distort_points_kannala_brandt` (as
      ``cv2.fisheye.projectPoints`` with zero skew).

    A polynomial lens model folds back beyond some field angle (its radial map stops increasing), where a point far
    outside the view would land inside the image. Such points are marked invalid: the first fold is found once per
    camera (:attr:`max_radius`).

    Attributes:
        K: ``(3, 3)`` or ``(B, 3, 3)`` camera matrix (the skew ``K[0, 1]`` is ignored with distortion, as OpenCV does).
        distortion: ``(n,)`` or ``(B, n)`` coefficients, or ``None`` (all zero is the same as ``None``).
        model: one of the names above.
        image_size: ``(H, W)`` the matrix belongs to, when known.

    Example:
        >>> K = torch.tensor([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
        >>> camera = Camera(K, torch.tensor([-0.3, 0.1, 0.0, 0.0]), "radtan", (480, 640))
        >>> uv, z, valid = project_points(torch.tensor([[[0.2, 0.0, 1.0]]]), camera)
        >>> uv.round(decimals=2)  # 420 px without distortion; barrel distortion pulls it inwards
        tensor([[[418.8200, 240.0000]]])
    """

    K: torch.Tensor
    distortion: torch.Tensor | None = None
    model: str = "radtan"
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        check_intrinsics(self.K, "K")
        name = self.model.lower()
        if name in RADTAN_NAMES:
            model = "radtan"
        elif name in FISHEYE_NAMES:
            model = "fisheye"
        else:
            raise ValueError(f"model must be one of {RADTAN_NAMES + FISHEYE_NAMES}, got {self.model!r}")
        object.__setattr__(self, "model", model)
        D = self.distortion
        if D is not None:
            D = torch.as_tensor(D, dtype=self.K.dtype, device=self.K.device)
            check_finite(D, "distortion")
            sizes = RADTAN_SIZES if model == "radtan" else (4,)
            if D.dim() not in (1, 2) or D.shape[-1] not in sizes:
                raise ValueError(
                    f"distortion of a {model} camera must hold {' or '.join(map(str, sizes))} "
                    f"coefficients (shape (n,) or (B, n)), got shape {tuple(D.shape)}"
                )
            if D.dim() == 2 and (self.K.dim() != 3 or D.shape[0] != self.K.shape[0]):
                raise ValueError(f"distortion {tuple(D.shape)} and K {tuple(self.K.shape)} must share the batch size")
            if not bool((D != 0).any()):
                D = None
        object.__setattr__(self, "distortion", D)
        if self.image_size is not None:
            object.__setattr__(self, "image_size", check_image_size(self.image_size))

    @property
    def is_distorted(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return self.distortion is not None

    def batched(self, batch: int) -> Camera:
        """Return the camera with ``K (batch, 3, 3)`` and ``distortion (batch, n)`` (a single camera repeated)."""
        K = self.K if self.K.dim() == 3 else self.K[None].expand(batch, 3, 3)
        if K.shape[0] != batch:
            raise ValueError(f"K must have batch size {batch}, got shape {tuple(self.K.shape)}")
        D = self.distortion
        if D is not None and D.dim() == 1:
            D = D[None].expand(batch, -1)
        return Camera(K, D, self.model, self.image_size)

    def to(self, dtype: torch.dtype | None = None, device: torch.device | str | None = None) -> Camera:
        """Return the camera with its tensors moved to ``dtype`` / ``device``."""
        D = None if self.distortion is None else self.distortion.to(device=device, dtype=dtype)
        return Camera(self.K.to(device=device, dtype=dtype), D, self.model, self.image_size)

    def resized(self, to_size: tuple[int, int], from_size: tuple[int, int] | None = None) -> Camera:
        """Return the camera of the image resized to ``to_size`` (``(H, W)``); the coefficients are unchanged.

        Distortion acts on the normalized plane, so only ``K`` scales (:func:`scale_intrinsics`).
        """
        source = from_size or self.image_size
        if source is None:
            raise ValueError("from_size is needed: this camera has no image_size")
        return Camera(scale_intrinsics(self.K, source, to_size), self.distortion, self.model, tuple(to_size))

    @cached_property
    def max_radius(self) -> torch.Tensor:
        """Normalized radius (``sqrt(x^2 + y^2)`` at ``z = 1``) up to which the radial map rises, ``(B,)`` or ``()``.

        ``inf`` when it does not fold within the searched range (76 deg for ``radtan``, 90 deg for ``fisheye``).
        """
        if self.distortion is None:
            return torch.tensor(float("inf"))
        D = self.distortion.double().detach()
        D = D if D.dim() == 2 else D[None]
        if self.model == "fisheye":
            theta = torch.linspace(0.0, math.pi / 2, _SEARCH_STEPS + 1, dtype=torch.float64)[1:-1]
            t2 = theta**2
            k1, k2, k3, k4 = (D[:, i : i + 1] for i in range(4))
            mapped = theta * (1 + k1 * t2 + k2 * t2**2 + k3 * t2**3 + k4 * t2**4)
            radius = torch.tan(theta)
        else:
            radius = torch.linspace(0.0, _RADTAN_SEARCH_RADIUS, _SEARCH_STEPS + 1, dtype=torch.float64)[1:]
            full = F.pad(D, (0, 14 - D.shape[-1]))
            r2 = radius**2
            k1, k2, _, _, k3, k4, k5, k6 = (full[:, i : i + 1] for i in range(8))
            mapped = radius * (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
        rising = torch.diff(mapped, dim=1) > 0
        rising = torch.cat([rising, torch.zeros_like(rising[:, :1])], dim=1)
        first_fold = (~rising).to(torch.int64).argmax(dim=1)
        limit = torch.where(
            first_fold == rising.shape[1] - 1, torch.full_like(radius[:1], float("inf")), radius[first_fold]
        )
        return (limit if self.distortion.dim() == 2 else limit[0]).to(self.K.dtype)

    def distort(self, xy: torch.Tensor) -> torch.Tensor:
        """Pixels of points on the normalized ``z = 1`` plane, ``(B, N, 2) -> (B, N, 2)``, through the lens.

        ``K`` and ``distortion`` must be batched like ``xy`` (see :meth:`batched`).
        """
        K = self.K.to(xy.dtype)
        fx, fy, cx, cy = K[:, 0, 0, None], K[:, 1, 1, None], K[:, 0, 2, None], K[:, 1, 2, None]
        if self.distortion is None:
            return torch.stack([fx * xy[..., 0] + cx, fy * xy[..., 1] + cy], dim=-1)
        D = self.distortion.to(xy.dtype)
        if self.model == "fisheye":
            params = torch.cat([fx, fy, cx, cy, D], dim=-1)[:, None]
            return distort_points_kannala_brandt(xy, params)
        pixels = torch.stack([fx * xy[..., 0] + cx, fy * xy[..., 1] + cy], dim=-1)
        return distort_points(pixels, K, D)

    def undistort(self, uv: torch.Tensor, iterations: int = 20) -> torch.Tensor:
        """Points on the normalized ``z = 1`` plane whose rays the lens images at pixels ``uv``, ``(B, N, 2)``.

        The inverse of :meth:`distort` within the lens' monotonic range (fixed-point iteration for ``radtan``,
        kornia's Gauss-Newton for ``fisheye``).
        """
        camera = self.batched(uv.shape[0])
        K = camera.K.to(uv.dtype)
        fx, fy, cx, cy = K[:, 0, 0, None], K[:, 1, 1, None], K[:, 0, 2, None], K[:, 1, 2, None]
        if camera.distortion is not None:
            D = camera.distortion.to(uv.dtype)
            if self.model == "fisheye":
                return undistort_points_kannala_brandt(uv, torch.cat([fx, fy, cx, cy, D], dim=-1)[:, None])
            uv = undistort_points(uv, K, D, num_iters=iterations)
        return torch.stack([(uv[..., 0] - cx) / fx, (uv[..., 1] - cy) / fy], dim=-1)

    def project(
        self, pts_cam: torch.Tensor, min_depth: float = 1e-3
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Project camera-frame points ``(B, N, 3)`` through the lens: ``(uv (B, N, 2), z (B, N), valid (B, N))``.

        Invalid: ``z <= min_depth`` or beyond :attr:`max_radius`; their ``uv`` is the principal point (finite, so
        gradients stay finite), not a pixel to use.
        """
        limit = self.max_radius.to(pts_cam.dtype)  # cached on this object: reuse one Camera across calls
        camera = self.batched(pts_cam.shape[0])
        z = pts_cam[..., 2]
        valid = z > min_depth
        xy = pts_cam[..., :2] / torch.where(valid, z, torch.ones_like(z))[..., None]
        valid = valid & ((xy * xy).sum(-1) < (limit[:, None] if limit.dim() else limit) ** 2)
        xy = torch.where(valid[..., None], xy, torch.zeros_like(xy))
        return camera.distort(xy), z, valid

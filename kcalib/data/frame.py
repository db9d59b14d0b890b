"""The frame type every loader and the simulator return, a selection of frames, and KITTI's camera-2 extrinsic."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from kcalib._checks import check_finite, check_intrinsics, check_points, check_transform
from kcalib.geometry.camera import Camera
from kcalib.inputs import as_image, normalize_intensity


@dataclass
class Frame:
    """One calibrated camera image and LiDAR scan.

    The image may be given as :func:`kcalib.inputs.as_image` takes it (``uint8`` ``(H, W, 3)`` from PIL or OpenCV,
    numpy); the intensity in any unit (:func:`kcalib.inputs.normalize_intensity` scales it to ``[0, 1]``).

    Attributes:
        image: RGB image ``(3, H, W)`` float in ``[0, 1]``.
        points: LiDAR points ``(N, 4)`` (x, y, z, intensity in ``[0, 1]``) in the LiDAR frame, float32.
        K: camera matrix ``(3, 3)``.
        T_cam_lidar: extrinsic ``(4, 4)`` mapping LiDAR points into the camera frame.
        name: where the frame came from (file stem or simulator seed), for messages and reports.
        distortion: lens distortion coefficients (OpenCV order) or ``None`` for an undistorted (pinhole) image.
        camera_model: ``"radtan"`` (OpenCV, 4-14 coefficients) or ``"fisheye"`` (Kannala-Brandt, 4), see
            :class:`kcalib.geometry.Camera`.
        intensity_unit: the unit the intensity came in (``"0-1"``, ``"0-255"``, ``"0-65535"``, ``"constant"``,
            ``"none"``).
    """

    image: torch.Tensor
    points: torch.Tensor
    K: torch.Tensor
    T_cam_lidar: torch.Tensor
    name: str = ""
    distortion: torch.Tensor | None = None
    camera_model: str = "radtan"
    intensity_unit: str = field(default="", init=False)

    def __post_init__(self) -> None:
        where = f" of frame {self.name!r}" if self.name else ""
        self.image = as_image(self.image, f"image{where}")
        if isinstance(self.points, np.ndarray):
            self.points = torch.from_numpy(self.points)
        if self.image.dim() != 3 or self.image.shape[0] != 3:
            raise ValueError(f"image{where} must have shape (3, H, W), got {tuple(self.image.shape)}")
        check_points(self.points[None], f"points{where}")
        check_finite(self.points, f"points{where}")
        self.points, self.intensity_unit = normalize_intensity(self.points, f"points{where}")
        check_intrinsics(self.K, f"K{where}")
        check_transform(self.T_cam_lidar, f"T_cam_lidar{where}")
        self.camera_model = self.camera.model  # checks the model and the coefficients, and names the model once
        warn_off_centre_principal_point(self.K, self.image_size)
        warn_if_not_metres(self.points)

    @property
    def camera(self) -> Camera:
        """The :class:`~kcalib.geometry.Camera` (``K``, distortion, model, image size) to project with."""
        return Camera(self.K, self.distortion, self.camera_model, self.image_size)

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` of the image."""
        return int(self.image.shape[1]), int(self.image.shape[2])


def warn_off_centre_principal_point(K: torch.Tensor, image_size: tuple[int, int]) -> bool:
    """Warn when ``K``'s principal point lies outside the middle half of the image, as a ``K`` of another size does.

    Images resized or cropped after calibration, with the original ``K``, are a common mistake, and every pose
    then projects the scan to the wrong pixels. Cameras' principal points lie near the image centre (KITTI's within
    1 % of the width, nuScenes' within 2 %), so this warns only when it is more than a quarter of the width or the
    height away. The message holds no frame name, so frames that share ``K`` warn once.

    Args:
        K: camera matrix ``(3, 3)``.
        image_size: ``(H, W)`` of the image.

    Returns:
        Whether it warned.

    Example:
        >>> K = torch.tensor([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])
        >>> warn_off_centre_principal_point(K, (375, 1242))  # KITTI's camera 2
        False
    """
    height, width = image_size
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if abs(cx - (width - 1) / 2) <= width / 4 and abs(cy - (height - 1) / 2) <= height / 4:
        return False
    warnings.warn(
        f"K's principal point ({cx:.1f}, {cy:.1f}) lies far from the centre of the {width} x {height} image: is K "
        "that of another image size (an image resized or cropped after calibration)? Scale K with the image",
        stacklevel=4,
    )
    return True


MAX_MEDIAN_RANGE_M = 150.0
"""A scan whose median range exceeds this is taken for one in millimetres or centimetres (KITTI's: 8-12 m)."""


def warn_if_not_metres(points: torch.Tensor) -> bool:
    """Warn when a scan's median range (``(N, 3|4)`` points) exceeds :data:`MAX_MEDIAN_RANGE_M`; return whether it did.

    kcalib takes points in metres. Some drivers write millimetres or centimetres; the rotation then still shows in
    the image, but a translation in metres moves such points by nothing, and every search of it is blind. The
    message holds no frame name, so the frames of one scanner warn once.

    Example:
        >>> warn_if_not_metres(torch.tensor([[5.0, 1.0, -1.5], [20.0, -3.0, 0.5]]))
        False
    """
    if len(points) == 0:
        return False
    median = float(points[:, :3].double().norm(dim=1).median())
    if median <= MAX_MEDIAN_RANGE_M:
        return False
    unit = "millimetres" if median > 100 * MAX_MEDIAN_RANGE_M else "centimetres"
    warnings.warn(
        f"the scan's median range is {median:.0f}: kcalib takes LiDAR points in metres; are they in {unit}? "
        "Scale them, or no translation can be found",
        stacklevel=4,
    )
    return True


def kitti_cam2_extrinsic(
    P2: np.ndarray, R0_rect: np.ndarray, Tr_velo_to_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-2 intrinsics and ``T_cam_lidar`` from KITTI's calibration matrices.

    KITTI projects a Velodyne point with ``P2 @ R0_rect @ Tr_velo_to_cam``. ``P2 = K [I | b]`` holds the stereo
    baseline ``b = K^-1 P2[:, 3]`` of camera 2 relative to the rectified camera 0, which is folded into the
    translation so that ``K @ T_cam_lidar[:3]`` reproduces ``P2 @ R0_rect @ Tr_velo_to_cam`` exactly.

    Args:
        P2: ``(3, 4)`` rectified projection matrix of camera 2.
        R0_rect: ``(3, 3)`` rectifying rotation.
        Tr_velo_to_cam: ``(3, 4)`` or ``(4, 4)`` Velodyne -> camera-0 transform.

    Returns:
        ``(K (3, 3), T_cam_lidar (4, 4))`` as float64 arrays.

    Example:
        >>> P2 = np.array([[700.0, 0, 600, 35.0], [0, 700, 180, 0], [0, 0, 1, 0]])
        >>> K, T = kitti_cam2_extrinsic(P2, np.eye(3), np.eye(4)[:3])
        >>> T[:3, 3]
        array([0.05, 0.  , 0.  ])
    """
    K = P2[:, :3].astype(np.float64)
    baseline = np.eye(4)
    baseline[:3, 3] = np.linalg.solve(K, P2[:, 3])
    rect = np.eye(4)
    rect[:3, :3] = R0_rect
    velo = np.eye(4)
    velo[:3, :] = Tr_velo_to_cam[:3, :]
    return K, baseline @ rect @ velo


def evenly_spaced(count: int, keep: int | None) -> list[int]:
    """Return at most ``keep`` of the indices ``0 .. count - 1``, spread evenly from first to last (``None``: all).

    Example:
        >>> evenly_spaced(10, 4)
        [0, 3, 6, 9]
    """
    if keep is None or count <= keep:
        return list(range(count))
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    return [int(i) for i in np.unique(np.round(np.linspace(0, count - 1, keep)).astype(int))]


def repeated_scenes(
    frames: Sequence[Frame], tolerance: float = 0.01, size: int = 64, mounts: torch.Tensor | None = None
) -> list[int]:
    """Return the frames whose image nearly repeats an earlier frame's: the rig stood still, or a frame came twice.

    Such frames are not independent samples, which the multi-frame acceptance test and the check's bootstrap over
    frames assume. Images are compared as grey thumbnails (the longer side ``size`` pixels) by their mean absolute
    difference in ``[0, 1]``; frames of different image sizes never repeat each other.

    Args:
        frames: the frames (each image ``(3, H, W)``).
        tolerance: the largest mean absolute difference of two thumbnails that counts as the same scene.
        size: the thumbnails' longer side, pixels.
        mounts: ``(F, 4, 4)`` camera-to-camera poses when the frames are cameras of one rig
            (:func:`kcalib.refine.camera_rig`): frames seen through different mounts never repeat each other.

    Returns:
        The indices of the later frame of every such pair, ascending: leave these out to keep one of each scene.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> K = torch.tensor([[50.0, 0.0, 31.5], [0.0, 50.0, 15.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(100, 4, generator=g) + torch.tensor([0.0, 0.0, 5.0, 0.0])
        >>> a, b = torch.rand(3, 32, 64, generator=g), torch.rand(3, 32, 64, generator=g)
        >>> repeated_scenes([Frame(image, pts, K, torch.eye(4)) for image in (a, b, a)])
        [2]
    """
    by_size: dict[tuple[int, int], list[int]] = {}
    for i, frame in enumerate(frames):
        by_size.setdefault(frame.image_size, []).append(i)
    later: set[int] = set()
    for (h, w), members in by_size.items():
        if len(members) < 2:
            continue
        scale = size / max(h, w)
        shape = (max(1, round(h * scale)), max(1, round(w * scale)))
        thumbs = torch.stack(
            [
                torch.nn.functional.interpolate(frames[i].image.mean(0)[None, None], shape, mode="area").flatten()
                for i in members
            ]
        )
        distance = torch.cdist(thumbs, thumbs, p=1) / thumbs.shape[1]
        for a, b in torch.nonzero(torch.triu(distance <= tolerance, diagonal=1)).tolist():
            i, j = members[a], members[b]
            if mounts is None or torch.allclose(mounts[i], mounts[j], atol=1e-6):
                later.add(j)
    return sorted(later)


class FrameSelection(Sequence[Frame]):
    """Some frames of another source, in the given order, read when asked for; other attributes are the source's.

    Args:
        source: any sequence of frames (a loader).
        indices: which of its frames, e.g. :func:`evenly_spaced`.
    """

    def __init__(self, source: Sequence[Frame], indices: Sequence[int]) -> None:
        bad = [i for i in indices if not 0 <= i < len(source)]
        if bad:
            raise IndexError(f"indices {bad[:5]} are outside the source's {len(source)} frames")
        self.source = source
        self.indices = list(indices)

    def __getattr__(self, name: str) -> object:  # the loader's camera_frame, deskewed, ...
        if name == "source":
            raise AttributeError(name)
        return getattr(self.source, name)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        return self.source[self.indices[index]]

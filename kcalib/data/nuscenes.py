"""nuScenes: a LiDAR sweep (``.pcd.bin``, 5 float32 per point) and the six cameras of one keyframe."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import torch

from kcalib.data.frame import Frame
from kcalib.data.kitti import read_float32_scan, read_image


def read_nuscenes_bin(path: str | Path) -> torch.Tensor:
    """Read a nuScenes ``.pcd.bin`` sweep (float32 x, y, z, intensity 0-255, ring) as ``(N, 4)`` x, y, z, intensity.

    Raises:
        FileNotFoundError: if the file is missing.
        ValueError: naming the file, if its size is not a multiple of 20 bytes or it holds NaN/inf.
    """
    return read_float32_scan(path, 5)


class NuScenesKeyframe(Sequence[Frame]):
    """One frame per camera of a nuScenes keyframe folder (``calibration.json``, the sweep, the camera images).

    ``calibration.json`` holds ``lidar`` (the sweep's file name) and ``cameras``: per camera ``image``, ``K``
    (3x3) and ``T_cam_lidar`` (4x4, LiDAR -> that camera). Each camera is its own rig: its frames never share an
    extrinsic with another camera's. The intensity (0-255) is scaled to ``[0, 1]`` by :class:`Frame`.

    Args:
        root: the folder, e.g. ``../shared/data/nuscenes_keyframe``.
        cameras: camera names to keep (default: all, in the file's order).

    Example:
        >>> frames = NuScenesKeyframe("../shared/data/nuscenes_keyframe")  # doctest: +SKIP
        >>> frames[0].name, frames[0].image.shape  # doctest: +SKIP
        ('CAM_FRONT', torch.Size([3, 900, 1600]))
    """

    def __init__(self, root: str | Path, cameras: Sequence[str] | None = None) -> None:
        self.root = Path(root)
        path = self.root / "calibration.json"
        if not path.is_file():
            raise FileNotFoundError(f"nuScenes calibration not found: {path}")
        data = json.loads(path.read_text())
        if "cameras" not in data or "lidar" not in data:
            raise ValueError(f"{path}: expected 'lidar' and 'cameras' entries, found {sorted(data)}")
        unknown = sorted(set(cameras or []) - set(data["cameras"]))
        if unknown:
            raise ValueError(f"{path}: no camera {unknown}; the file has {sorted(data['cameras'])}")
        self.cameras = list(cameras) if cameras else list(data["cameras"])
        self._entries = data["cameras"]
        self._lidar = self.root / data["lidar"]
        self._points: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.cameras)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame index {index} out of range for {len(self)} cameras")
        if self._points is None:
            self._points = read_nuscenes_bin(self._lidar)
        name = self.cameras[index]
        entry = self._entries[name]
        K = torch.tensor(entry["K"], dtype=torch.float32)
        T = torch.tensor(entry["T_cam_lidar"], dtype=torch.float32)
        return Frame(read_image(self.root / entry["image"]), self._points, K, T, name=name)

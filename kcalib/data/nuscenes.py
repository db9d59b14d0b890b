"""nuScenes: a release as downloaded (tables and ``samples/``), and one keyframe folder of this project's layout."""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix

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
        cameras = [cameras] if isinstance(cameras, str) else cameras  # one name, not its letters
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


def _pose_matrix(record: dict) -> torch.Tensor:
    """``(4, 4)`` float64 pose of a nuScenes ``calibrated_sensor`` or ``ego_pose`` record (rotation ``w, x, y, z``)."""
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = quaternion_to_rotation_matrix(torch.tensor(record["rotation"], dtype=torch.float64))
    T[:3, 3] = torch.tensor(record["translation"], dtype=torch.float64)
    return T


def _read_table(folder: Path, name: str) -> list[dict]:
    path = folder / f"{name}.json"
    if not path.is_file():
        raise FileNotFoundError(f"nuScenes table not found: {path}")
    return json.loads(path.read_text())


def find_nuscenes_tables(root: Path) -> Path | None:
    """Return the folder of the nuScenes tables (``v1.0-mini``, ``v1.0-trainval``, ...) in ``root``, or ``None``.

    ``root`` may be the data root (holding ``samples/`` and a version folder) or the version folder itself.

    Raises:
        ValueError: when ``root`` holds more than one version folder (name one with ``version``).

    Example:
        >>> find_nuscenes_tables(Path("/data/nuscenes"))  # doctest: +SKIP
        PosixPath('/data/nuscenes/v1.0-mini')
    """
    if (root / "sample_data.json").is_file():
        return root
    versions = sorted(p for p in root.glob("v*") if (p / "sample_data.json").is_file())
    if len(versions) > 1:
        names = [p.name for p in versions]
        raise ValueError(f"{root} holds several nuScenes versions {names}; open one (e.g. version={names[0]!r})")
    return versions[0] if versions else None


class _Keyframe(NamedTuple):
    """The table records behind one frame: the camera's image, calibration and ego pose, and the LiDAR's."""

    image: dict
    camera: dict
    camera_pose: dict
    sweep: dict
    lidar: dict
    lidar_pose: dict


class NuScenesFrames(Sequence[Frame]):
    """The keyframes of a nuScenes release as it is downloaded, one frame per keyframe and camera; no devkit needed.

    Reads the release's tables (``sample_data``, ``calibrated_sensor``, ``sensor``, ``ego_pose``, ``sample``,
    ``scene``) and the keyframe files under ``samples/``. A frame's ``T_cam_lidar`` ``(4, 4)`` (LiDAR -> camera) is
    the camera's fixed extrinsic from the tables, ``inv(camera_to_ego) @ lidar_to_ego``, so that all keyframes of
    one camera (one ``calibrated_sensor`` record) form one rig. The cameras fire up to about 45 ms before the
    LiDAR's timestamp while the car moves (on the keyframe in ``../shared/data/nuscenes_keyframe`` the front
    camera's ego pose is 32.8 cm behind the LiDAR's, at 9.2 m/s), so with ``ego_motion=True`` each scan is brought
    to its image's instant with the two ego poses: ``p -> inv(L) inv(E_camera) E_lidar L p`` (``L`` the LiDAR's
    mounting, ``E`` ego poses).
    Projecting those points with the fixed extrinsic is exactly how the nuScenes devkit projects a sweep into an
    image. nuScenes sweeps are motion-compensated to their own timestamp already.

    A frame is named after its image file (``log__CAMERA__timestamp``, nuScenes' own naming). Keyframes whose image
    or sweep file is missing (a partial download) are left out and counted in :attr:`missing`, with a warning. The
    tables are read whole with Python's ``json``: v1.0-mini's are small, while v1.0-trainval's ``sample_data`` and
    ``ego_pose`` hold millions of records (not measured here: expect a slow start and a large memory use).

    Args:
        root: the data root (``samples/`` beside ``v1.0-mini/`` or ``v1.0-trainval/``).
        version: the tables' folder name; ``None``: the one version folder in ``root``.
        cameras: camera channels to keep (``CAM_FRONT``, ... or one name; default all, in the ``sensor`` table's order).
        scenes: scene names to keep (``scene-0061``, ... or one name; default all).
        ego_motion: bring every scan to its image's instant with the ego poses.

    Example:
        >>> frames = NuScenesFrames("/data/nuscenes", "v1.0-mini", cameras=["CAM_FRONT"])  # doctest: +SKIP
        >>> len(frames), frames[0].name  # doctest: +SKIP
        (404, 'n015-2018-07-24-11-22-45+0800__CAM_FRONT__15324...')
    """

    def __init__(
        self,
        root: str | Path,
        version: str | None = None,
        cameras: Sequence[str] | None = None,
        scenes: Sequence[str] | None = None,
        ego_motion: bool = True,
    ) -> None:
        self.root = Path(root)
        cameras = [cameras] if isinstance(cameras, str) else cameras  # one name, not its letters
        scenes = [scenes] if isinstance(scenes, str) else scenes
        tables = self.root / version if version else find_nuscenes_tables(self.root)
        if tables is None or not tables.is_dir():
            raise FileNotFoundError(f"{self.root}: no nuScenes tables (a v1.0-* folder with sample_data.json)")
        data_root = tables.parent if (tables.parent / "samples").is_dir() else self.root
        self.ego_motion = ego_motion
        sensors = {s["token"]: s for s in _read_table(tables, "sensor")}
        calibrations = {c["token"]: c for c in _read_table(tables, "calibrated_sensor")}
        channel_of = {token: sensors[c["sensor_token"]]["channel"] for token, c in calibrations.items()}
        modality_of = {token: sensors[c["sensor_token"]]["modality"] for token, c in calibrations.items()}
        all_cameras = [s["channel"] for s in sensors.values() if s["modality"] == "camera"]
        unknown = sorted(set(cameras or []) - set(all_cameras))
        if unknown:
            raise ValueError(f"{tables}: no camera {unknown}; the sensor table has {sorted(all_cameras)}")
        self.cameras = list(cameras) if cameras else all_cameras
        scene_of_sample = {}
        samples = {s["token"]: s for s in _read_table(tables, "sample")}
        scene_names = {s["token"]: s["name"] for s in _read_table(tables, "scene")}
        unknown = sorted(set(scenes or []) - set(scene_names.values()))
        if unknown:
            raise ValueError(f"{tables}: no scene {unknown}; the scene table has {sorted(scene_names.values())}")
        for token, sample in samples.items():
            scene_of_sample[token] = scene_names[sample["scene_token"]]
        lidar_of: dict[str, dict] = {}
        camera_records: list[dict] = []
        for record in _read_table(tables, "sample_data"):
            if not record["is_key_frame"] or (scenes and scene_of_sample[record["sample_token"]] not in scenes):
                continue
            token = record["calibrated_sensor_token"]
            if channel_of[token] == "LIDAR_TOP":
                lidar_of[record["sample_token"]] = record
            elif modality_of[token] == "camera" and channel_of[token] in self.cameras:
                camera_records.append(record)
        poses = {p["token"]: p for p in _read_table(tables, "ego_pose")}
        order = {name: i for i, name in enumerate(self.cameras)}
        camera_records.sort(
            key=lambda r: (
                scene_of_sample[r["sample_token"]],
                samples[r["sample_token"]]["timestamp"],
                order[channel_of[r["calibrated_sensor_token"]]],
            )
        )
        self._items: list[_Keyframe] = []
        self.missing = 0
        for record in camera_records:
            lidar = lidar_of.get(record["sample_token"])
            if lidar is None or not all((data_root / r["filename"]).is_file() for r in (record, lidar)):
                self.missing += 1
                continue
            self._items.append(
                _Keyframe(
                    record,
                    calibrations[record["calibrated_sensor_token"]],
                    poses[record["ego_pose_token"]],
                    lidar,
                    calibrations[lidar["calibrated_sensor_token"]],
                    poses[lidar["ego_pose_token"]],
                )
            )
        if self.missing:
            warnings.warn(
                f"{self.root}: {self.missing} of {len(camera_records)} keyframe images left out: their image or "
                "LiDAR sweep file is not there (a partial download?)",
                stacklevel=2,
            )
        if not self._items:
            raise FileNotFoundError(f"{self.root}: no keyframe with both its image and its LiDAR sweep under samples/")
        self.data_root = data_root

    @property
    def camera_frame(self) -> str:
        """The frame the extrinsics map into: the camera's channel when one camera is kept, else ``"camera"``."""
        return self.cameras[0] if len(self.cameras) == 1 else "camera"

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame index {index} out of range for {len(self)} frames")
        item = self._items[index]
        points = read_nuscenes_bin(self.data_root / item.sweep["filename"])
        L = _pose_matrix(item.lidar)
        if self.ego_motion:
            E_camera, E_lidar = _pose_matrix(item.camera_pose), _pose_matrix(item.lidar_pose)
            motion = torch.linalg.inv(L) @ torch.linalg.inv(E_camera) @ E_lidar @ L
            xyz = points[:, :3].double() @ motion[:3, :3].T + motion[:3, 3]
            points = torch.cat([xyz.float(), points[:, 3:]], 1)
        T = torch.linalg.inv(_pose_matrix(item.camera)) @ L
        K = torch.tensor(item.camera["camera_intrinsic"], dtype=torch.float32)
        name = Path(item.image["filename"]).stem
        return Frame(read_image(self.data_root / item.image["filename"]), points, K, T.float(), name=name)

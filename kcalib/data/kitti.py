"""Readers for KITTI's object-detection and raw layouts (camera 2 and the Velodyne HDL-64E)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from skimage import io

from kcalib.data.frame import Frame, kitti_cam2_extrinsic
from kcalib.geometry.motion import deskew_points, rigid_twist, sweep_time_offsets


def read_calib_file(path: str | Path) -> dict[str, np.ndarray]:
    """Parse a KITTI ``key: v1 v2 ...`` calibration file into float64 arrays.

    Lines without a colon and non-numeric entries such as ``calib_time`` are skipped.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: naming the file and line, if a matrix line holds something that is not a number.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    out: dict[str, np.ndarray] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if ":" not in line:
            continue
        key, values = line.split(":", 1)
        key = key.strip()
        if key == "calib_time":
            continue
        try:
            out[key] = np.array(values.split(), dtype=np.float64)
        except ValueError:
            raise ValueError(f"{path}:{number}: malformed calibration line for {key!r}: {line.strip()!r}") from None
    return out


def _matrix(calib: dict[str, np.ndarray], key: str, shape: tuple[int, int], path: Path) -> np.ndarray:
    if key not in calib:
        raise ValueError(f"{path}: missing {key!r} (found {sorted(calib)})")
    values = calib[key]
    if values.size != shape[0] * shape[1]:
        raise ValueError(f"{path}: {key!r} must hold {shape[0] * shape[1]} numbers, got {values.size}")
    if not np.isfinite(values).all():
        raise ValueError(f"{path}: {key!r} holds non-finite values")
    return values.reshape(shape)


def read_object_calib(path: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-2 ``K (3, 3)`` and ``T_cam_lidar (4, 4)`` (float32) from a KITTI object-format ``calib/*.txt``.

    ``T_cam_lidar`` includes ``R0_rect`` and the camera-2 baseline folded from ``P2`` (see
    :func:`kcalib.data.frame.kitti_cam2_extrinsic`).
    """
    path = Path(path)
    calib = read_calib_file(path)
    K, T = kitti_cam2_extrinsic(
        _matrix(calib, "P2", (3, 4), path),
        _matrix(calib, "R0_rect", (3, 3), path),
        _matrix(calib, "Tr_velo_to_cam", (3, 4), path),
    )
    return torch.from_numpy(K).float(), torch.from_numpy(T).float()


def read_raw_calib(date_dir: str | Path) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int]]:
    """Camera-2 ``K``, ``T_cam_lidar`` and the rectified image size ``(H, W)`` of a KITTI raw recording day.

    Reads ``<date>/calib_cam_to_cam.txt`` (``P_rect_02``, ``R_rect_00``, ``S_rect_02``) and
    ``<date>/calib_velo_to_cam.txt`` (``R``, ``T``).
    """
    date_dir = Path(date_dir)
    cam_path, velo_path = date_dir / "calib_cam_to_cam.txt", date_dir / "calib_velo_to_cam.txt"
    cam, velo = read_calib_file(cam_path), read_calib_file(velo_path)
    Tr = np.concatenate([_matrix(velo, "R", (3, 3), velo_path), _matrix(velo, "T", (3, 1), velo_path)], axis=1)
    K, T = kitti_cam2_extrinsic(
        _matrix(cam, "P_rect_02", (3, 4), cam_path), _matrix(cam, "R_rect_00", (3, 3), cam_path), Tr
    )
    width, height = (int(v) for v in _matrix(cam, "S_rect_02", (1, 2), cam_path)[0])
    return torch.from_numpy(K).float(), torch.from_numpy(T).float(), (height, width)


def read_imu_to_velo(date_dir: str | Path) -> torch.Tensor:
    """Read ``T_velo_imu`` ``(4, 4)`` (maps IMU points into the Velodyne frame) from a day's ``calib_imu_to_velo.txt``.

    Example:
        >>> T = read_imu_to_velo("../shared/data/kitti_raw_calib/2011_09_26")  # doctest: +SKIP
        >>> T[:3, 3]  # the IMU sits 0.81 m behind, 0.32 m left of and 0.80 m below the Velodyne  # doctest: +SKIP
        tensor([-0.8087,  0.3196, -0.7997])
    """
    path = Path(date_dir) / "calib_imu_to_velo.txt"
    calib = read_calib_file(path)
    T = np.eye(4)
    T[:3, :3] = _matrix(calib, "R", (3, 3), path)
    T[:3, 3] = _matrix(calib, "T", (3, 1), path)[:, 0]
    return torch.from_numpy(T).float()


def read_oxts_twist(path: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Read the IMU's velocity and turn rate from one KITTI OXTS record, in its frame (x forward, y left, z up).

    A record holds 30 numbers; KITTI gives the velocity in a level frame that turns with the heading (``vf``,
    ``vl``, ``vu``: forward, left, up), which roll and pitch carry into the vehicle's frame, and the turn rate in the
    vehicle's frame (``wx``, ``wy``, ``wz``).

    Returns:
        ``(velocity (3,) m/s, angular_velocity (3,) rad/s)``, float64.

    Raises:
        FileNotFoundError: if the record is missing.
        ValueError: if it does not hold 30 numbers.

    Example:
        >>> v, w = read_oxts_twist("2011_09_26_drive_0005_sync/oxts/data/0000000000.txt")  # doctest: +SKIP
        >>> v  # about 10 m/s forward  # doctest: +SKIP
        tensor([10.0112,  0.0411, -0.0633], dtype=torch.float64)
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"OXTS record not found: {path}")
    try:
        values = np.array([float(v) for v in path.read_text().split()])
    except ValueError as error:
        raise ValueError(f"{path}: an OXTS record holds numbers only ({error})") from None
    if len(values) != 30:
        raise ValueError(f"{path}: an OXTS record holds 30 numbers, this one {len(values)}")
    # The vehicle's attitude in the level frame is Ry(pitch) @ Rx(roll) (KITTI's R = Rz(yaw) Ry(pitch) Rx(roll)).
    from scipy.spatial.transform import Rotation  # here: scipy.spatial takes about 0.5 s to import

    attitude = Rotation.from_euler("xy", values[3:5]).as_matrix()
    velocity = attitude.T @ values[8:11]
    return torch.from_numpy(velocity), torch.from_numpy(values[17:20].copy())


def read_float32_scan(path: str | Path, columns: int = 4) -> torch.Tensor:
    """Read a headerless float32 scan of ``columns`` values per point; return its first 4 as ``(N, 4)``.

    KITTI's Velodyne ``.bin`` has 4 columns (x, y, z, reflectance), nuScenes' ``.pcd.bin`` 5 (and the ring index).

    Raises:
        FileNotFoundError: if the file is missing.
        ValueError: if its size is not a multiple of ``4 * columns`` bytes, or it holds NaN/inf (the count is given).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"scan not found: {path}")
    size = path.stat().st_size
    if size % (4 * columns):
        raise ValueError(
            f"{path}: {size} bytes is not a multiple of {4 * columns} ({columns} float32 per point); "
            "truncated or not a scan"
        )
    pts = np.ascontiguousarray(np.fromfile(path, dtype=np.float32).reshape(-1, columns)[:, :4])
    bad = int((~np.isfinite(pts)).any(axis=1).sum())
    if bad:
        raise ValueError(f"{path}: {bad} of {len(pts)} points hold NaN or inf")
    return torch.from_numpy(pts)


def read_velodyne_bin(path: str | Path) -> torch.Tensor:
    """Read a KITTI Velodyne scan (float32 x, y, z, reflectance) as an ``(N, 4)`` tensor (see read_float32_scan)."""
    return read_float32_scan(path, 4)


def read_image(path: str | Path) -> torch.Tensor:
    """Read an image file as RGB ``(3, H, W)`` float32 in ``[0, 1]`` (grey images are repeated to 3 channels)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image not found: {path}")
    array = io.imread(path)
    if array.ndim == 2:
        array = np.repeat(array[..., None], 3, axis=2)
    array = array[..., :3]
    scale = 65535.0 if array.dtype == np.uint16 else 255.0 if array.dtype == np.uint8 else 1.0
    return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1))).float() / scale


def check_principal_point(K: torch.Tensor, image: torch.Tensor, where: str) -> None:
    """Raise ``ValueError`` if the principal point of ``K`` lies outside the image: calibration and image mismatch."""
    height, width = image.shape[1:]
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if not (0 <= cx < width and 0 <= cy < height):
        raise ValueError(
            f"{where}: principal point ({cx:.1f}, {cy:.1f}) lies outside the {width}x{height} image; "
            "the calibration does not belong to this image"
        )


class KittiObjectFrames(Sequence[Frame]):
    """Frames of a KITTI object-detection split (``image_2/``, ``velodyne/``, ``calib/``).

    Their ``T_cam_lidar`` maps into :attr:`camera_frame`, the rectified camera 2.

    Args:
        root: the split folder, e.g. ``.../kitti_object/training``.
        ids: frame ids such as ``"000001"``; ``None`` takes every scan in ``velodyne/``.

    Example:
        >>> frames = KittiObjectFrames("../shared/data/kitti_object/training")  # doctest: +SKIP
        >>> frames[0].points.shape  # doctest: +SKIP
        torch.Size([115384, 4])
    """

    camera_frame = "camera_2_rectified"

    def __init__(self, root: str | Path, ids: Sequence[str] | None = None) -> None:
        self.root = Path(root)
        if not (self.root / "velodyne").is_dir():
            raise FileNotFoundError(f"{self.root} is not a KITTI object split: no velodyne/ folder")
        self.ids = sorted(p.stem for p in (self.root / "velodyne").glob("*.bin")) if ids is None else list(ids)
        if not self.ids:
            raise ValueError(f"{self.root}/velodyne holds no .bin scans")

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        frame_id = self.ids[index]
        K, T = read_object_calib(self.root / "calib" / f"{frame_id}.txt")
        image = read_image(self.root / "image_2" / f"{frame_id}.png")
        check_principal_point(K, image, str(self.root / "image_2" / f"{frame_id}.png"))
        points = read_velodyne_bin(self.root / "velodyne" / f"{frame_id}.bin")
        return Frame(image, points, K, T, name=f"{self.root.name}/{frame_id}")


class KittiRawFrames(Sequence[Frame]):
    """Frames of one KITTI raw drive (``<date>/<date>_drive_XXXX_sync/{image_02,velodyne_points}/data``).

    The calibration files (``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``) lie in the recording-day folder, as
    KITTI ships them. KITTI's scans are as measured, while the car moved: the Velodyne turns once per 0.1 s and the
    cameras fire when it faces forward, so at 10 m/s a point at the image's border is about 11 cm off. With
    ``deskew=True``, the drive's OXTS records (``oxts/data``) and the day's ``calib_imu_to_velo.txt`` bring each scan
    to the instant the camera fired (:func:`kcalib.geometry.deskew_points`, the car's velocity and turn rate held
    over the sweep), as KITTI's documentation asks. The sweep is taken as clockwise seen from above, as Velodyne
    sensors turn and as KISS-ICP times KITTI raw points, although KITTI's readme says counter-clockwise: on KITTI
    object frames (the same scans, speeds unknown) NMI prefers the shear of a clockwise sweep on 6 of 8 frames
    (``docs/experiments.md``). Off by default: not measured on a real drive here. :attr:`deskewed` says whether it
    was done.

    Args:
        date_dir: the recording-day folder holding the calibration files.
        drive: the drive folder name, e.g. ``"2011_09_26_drive_0001_sync"`` (inside ``date_dir``).
        ids: frame ids such as ``"0000000005"``; ``None`` takes every scan.
        deskew: remove the car's motion from the scans (needs the OXTS records and the IMU calibration).
        counter_clockwise: the Velodyne's direction of rotation seen from above, for the deskew.
        scan_period_s: the duration of one turn of the Velodyne.

    Example:
        >>> frames = KittiRawFrames("2011_09_26", "2011_09_26_drive_0005_sync", ids=["0000000000"])  # doctest: +SKIP
        >>> frames[0].name  # doctest: +SKIP
        '2011_09_26_drive_0005_sync/0000000000'
    """

    camera_frame = "camera_2_rectified"

    def __init__(
        self,
        date_dir: str | Path,
        drive: str,
        ids: Sequence[str] | None = None,
        deskew: bool = False,
        scan_period_s: float = 0.1,
        counter_clockwise: bool = False,
    ) -> None:
        self.date_dir = Path(date_dir)
        self.K, self.T_cam_lidar, self.size = read_raw_calib(self.date_dir)
        self.drive_dir = self.date_dir / drive
        self.scan_period_s = scan_period_s
        self.counter_clockwise = counter_clockwise
        self.deskewed = deskew
        self.T_velo_imu = None
        if deskew:
            imu_calib, records = self.date_dir / "calib_imu_to_velo.txt", self.drive_dir / "oxts" / "data"
            if not (imu_calib.is_file() and records.is_dir()):
                raise FileNotFoundError(
                    f"deskew=True needs {imu_calib} and the OXTS records in {records}; one is missing"
                )
            self.T_velo_imu = read_imu_to_velo(self.date_dir).double()
        scans = self.drive_dir / "velodyne_points" / "data"
        if not scans.is_dir():
            raise FileNotFoundError(f"{self.drive_dir} has no velodyne_points/data folder")
        available = sorted(p.stem for p in scans.glob("*.bin"))
        if not available:
            text = (
                " (it holds .txt scans: an unsynced '_extract' drive; use the '_sync' one)"
                if any(scans.glob("*.txt"))
                else ""
            )
            raise ValueError(f"{scans} holds no .bin scans{text}")
        if ids is None:
            self.ids = available
        else:
            missing = sorted(set(ids) - set(available))
            if missing:
                raise ValueError(
                    f"{scans}: no scan for frame id(s) {', '.join(missing[:5])}"
                    + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
                    + f" (ids run from {available[0]} to {available[-1]})"
                )
            self.ids = list(ids)

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        frame_id = self.ids[index]
        image_path = self.drive_dir / "image_02" / "data" / f"{frame_id}.png"
        image = read_image(image_path)
        if tuple(image.shape[1:]) != self.size:
            raise ValueError(f"{image_path}: image is {tuple(image.shape[1:])} but S_rect_02 says {self.size}")
        points = read_velodyne_bin(self.drive_dir / "velodyne_points" / "data" / f"{frame_id}.bin")
        if self.deskewed:
            velocity, turn_rate = read_oxts_twist(self.drive_dir / "oxts" / "data" / f"{frame_id}.txt")
            velocity, turn_rate = rigid_twist(velocity, turn_rate, self.T_velo_imu)
            points = deskew_points(
                points, velocity, turn_rate, sweep_time_offsets(points, self.scan_period_s, self.counter_clockwise)
            )
        return Frame(image, points, self.K.clone(), self.T_cam_lidar.clone(), name=f"{self.drive_dir.name}/{frame_id}")


def find_kitti_raw_drive(root: str | Path) -> tuple[Path, str] | None:
    """``(date_dir, drive)`` when ``root`` is a KITTI raw drive folder, or a recording day holding exactly one drive.

    Returns ``None`` for any other folder.

    Example:
        >>> find_kitti_raw_drive("2011_09_26")  # a day holding one drive  # doctest: +SKIP
        (PosixPath('2011_09_26'), '2011_09_26_drive_0005_sync')

    Raises:
        ValueError: if ``root`` is a recording day with several drives (which one is meant), or a drive folder whose
            recording day (its parent) lacks the calibration files.
    """
    root = Path(root)
    calib_name = "calib_cam_to_cam.txt"
    if (root / "velodyne_points" / "data").is_dir():
        if not (root.parent / calib_name).is_file():
            raise ValueError(
                f"{root} is a KITTI raw drive, but its recording-day folder {root.parent} has no {calib_name} "
                "(KITTI ships calib_cam_to_cam.txt and calib_velo_to_cam.txt beside the drive folders)"
            )
        return root.parent, root.name
    if (root / calib_name).is_file():
        drives = sorted(d.name for d in root.iterdir() if (d / "velodyne_points" / "data").is_dir())
        if len(drives) == 1:
            return root, drives[0]
        if len(drives) > 1:
            raise ValueError(f"{root} holds {len(drives)} KITTI raw drives ({', '.join(drives)}); give one of them")
    return None


def write_kitti_object(frames: Sequence[Frame], root: str | Path, overwrite: bool = False) -> list[str]:
    """Write frames in the KITTI object layout (``image_2/``, ``velodyne/``, ``calib/``) under ``root``.

    The calibration is written as ``P2 = [K | 0]``, ``R0_rect = I`` and ``Tr_velo_to_cam = T_cam_lidar[:3]`` (P0,
    P1, P3 repeat P2 and ``Tr_imu_to_velo`` is the identity, so other KITTI tools can parse the files), so
    :class:`KittiObjectFrames` reads back the same ``K`` and ``T_cam_lidar``.

    Args:
        frames: the frames to write, e.g. :class:`~kcalib.data.synthetic.SyntheticFrames`.
        root: output split folder.
        overwrite: replace existing files; without it an existing file is an error.

    Returns:
        The frame ids written (``000000``, ``000001``, ...).
    """
    root = Path(root)
    for sub in ("image_2", "velodyne", "calib"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    ids = []
    for i, frame in enumerate(frames):
        frame_id = f"{i:06d}"
        paths = [
            root / "image_2" / f"{frame_id}.png",
            root / "velodyne" / f"{frame_id}.bin",
            root / "calib" / f"{frame_id}.txt",
        ]
        existing = [p for p in paths if p.exists()]
        if existing and not overwrite:
            raise FileExistsError(f"{existing[0]} exists; pass overwrite=True to replace it")
        image = (frame.image.clamp(0, 1).permute(1, 2, 0).numpy() * 255.0 + 0.5).astype(np.uint8)
        io.imsave(paths[0], image, check_contrast=False)
        frame.points.numpy().astype(np.float32).tofile(paths[1])
        P = np.concatenate([frame.K.double().numpy(), np.zeros((3, 1))], axis=1)

        def row(m: np.ndarray) -> str:
            return " ".join(f"{v:.12e}" for v in m.reshape(-1))

        lines = [f"P{c}: {row(P)}" for c in range(4)]
        lines += [
            f"R0_rect: {row(np.eye(3))}",
            f"Tr_velo_to_cam: {row(frame.T_cam_lidar.double().numpy()[:3])}",
            f"Tr_imu_to_velo: {row(np.eye(4)[:3])}",
        ]
        paths[2].write_text("\n".join(lines) + "\n")
        ids.append(frame_id)
    return ids

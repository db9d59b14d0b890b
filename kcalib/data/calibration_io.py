"""The one reader of calibration files: every entry point (the command line, the loaders) reads through it.

Formats, told apart by content:

- **KITTI object** ``calib/*.txt`` (``P2``, ``R0_rect``, ``Tr_velo_to_cam``): camera 2, rectified, with the stereo
  baseline folded into the translation (:func:`kcalib.data.frame.kitti_cam2_extrinsic`), frame
  ``camera_2_rectified``.
- **KITTI raw** ``calib_velo_to_cam.txt`` (``R``, ``T``): LiDAR -> unrectified camera 0. With
  ``calib_cam_to_cam.txt`` beside it, it is turned into the rectified camera-2 extrinsic like the object files;
  without it, it is refused rather than mistaken for camera 2. A ``.txt`` written by kcalib says so and is read
  as written.
- **Plain text** with ``K:``, ``D:`` and ``T:`` lines (9, any, and 12 or 16 numbers, row-major).
- **JSON / YAML** with ``K`` (3x3 or 9 numbers), ``D`` or ``distortion``, ``model``, and the extrinsic under
  ``T_cam_lidar`` (LiDAR -> camera), ``T_lidar_cam`` (camera -> LiDAR, inverted here) or ``T`` (taken as
  ``T_cam_lidar``), each 4x4, 3x4 or as written by :func:`kcalib.data.write_calibration`.
- **ROS camera_info YAML** (``camera_matrix``, ``distortion_coefficients``, ``distortion_model``): intrinsics only.

Distortion coefficients (OpenCV order) and the model (``model`` / ``distortion_model``: ``plumb_bob``, ``radtan``,
``rational_polynomial``, ``equidistant``, ``fisheye``, ...) become a :class:`kcalib.geometry.Camera` with
:func:`read_camera_and_extrinsic`; :func:`read_intrinsics_and_extrinsic`, which gives ``K`` alone, refuses
non-zero coefficients rather than ignore them.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from kcalib._checks import check_transform
from kcalib.data.kitti import read_calib_file, read_object_calib, read_raw_calib
from kcalib.geometry.camera import Camera

WRITTEN_BY_KCALIB = "written by kcalib"


@dataclass
class Calibration:
    """What a calibration file holds (``None`` where it holds nothing of that kind).

    Attributes:
        K: ``(3, 3)`` camera matrix.
        T_cam_lidar: ``(4, 4)`` extrinsic, LiDAR -> camera (``p_cam = T @ p_lidar``).
        distortion: distortion coefficients as given (OpenCV order), or ``None``.
        distortion_model: e.g. ``"plumb_bob"``, ``"radtan"``, ``"equidistant"``, when the file names it.
        camera_frame: the camera frame the extrinsic maps into (``"camera_2_rectified"`` for KITTI).
        path: the file.
    """

    K: torch.Tensor | None
    T_cam_lidar: torch.Tensor | None
    distortion: torch.Tensor | None
    distortion_model: str | None
    camera_frame: str
    path: Path

    def camera(self) -> Camera:
        """Return the :class:`~kcalib.geometry.Camera` (``K``, distortion, model) the file holds.

        Raises:
            ValueError: naming the file, when ``K`` is missing or the coefficients do not fit the model.
        """
        if self.K is None:
            raise ValueError(f"{self.path}: missing K")
        try:
            return Camera(self.K, self.distortion, self.distortion_model or "radtan")
        except ValueError as err:
            raise ValueError(f"{self.path}: {err}") from None


def _numbers(path: Path, key: str, values: object, sizes: tuple[int, ...]) -> np.ndarray:
    if isinstance(values, dict) and "data" in values:  # ROS camera_info blocks
        values = values["data"]
    if isinstance(values, dict) and "matrix_row_major" in values:  # written by kcalib
        values = values["matrix_row_major"]
    try:
        array = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {key!r} must hold numbers, got {values!r}") from None
    if array.size not in sizes:
        raise ValueError(f"{path}: {key!r} must hold {' or '.join(map(str, sizes))} numbers, got {array.size}")
    if not np.isfinite(array).all():
        raise ValueError(f"{path}: {key!r} holds non-finite values")
    return array


ROUNDED_ROTATION_TOLERANCE = 0.05
"""A rotation block within this of orthonormal (max ``|R^T R - I|``) is taken for rounded numbers and snapped."""


def _transform(path: Path, key: str, values: object) -> np.ndarray:
    array = _numbers(path, key, values, (12, 16))
    T = np.eye(4)
    T[:3] = array[:12].reshape(3, 4)
    if array.size == 16 and not np.allclose(array[12:], [0, 0, 0, 1]):
        raise ValueError(f"{path}: {key!r} last row must be 0 0 0 1, got {array[12:].tolist()}")
    # Hand-typed or rounded extrinsics (a CAD value with 2 decimals) are a little off orthonormal: use the nearest
    # rotation, and say so. Farther off, it is no rotation, and the checks downstream refuse it.
    R = T[:3, :3]
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if 1e-5 < error <= ROUNDED_ROTATION_TOLERANCE and np.linalg.det(R) > 0:
        U, _, Vt = np.linalg.svd(R)
        nearest = U @ Vt
        warnings.warn(
            f"{path}: the rotation of {key!r} is {error:.2g} from orthonormal (max |R^T R - I|; rounded numbers?): "
            "its nearest rotation is used",
            stacklevel=4,
        )
        T[:3, :3] = nearest
    return T


def _numbers_of(path: Path, values: dict[str, np.ndarray], key: str, n: int) -> np.ndarray:
    if values[key].size != n:
        raise ValueError(f"{path}: {key!r} must hold {n} numbers, got {values[key].size}")
    return values[key]


def _read_text(path: Path) -> Calibration:
    values = read_calib_file(path)
    written_by_kcalib = any(
        line.startswith("calib_time") and WRITTEN_BY_KCALIB in line for line in path.read_text().splitlines()
    )
    if "P2" in values or "R0_rect" in values or "Tr_velo_to_cam" in values:
        K, T = read_object_calib(path)
        frame = "camera_2_rectified"
        for line in path.read_text().splitlines():  # kcalib names the frame in its own files
            if line.startswith("#") and WRITTEN_BY_KCALIB in line and " into " in line:
                frame = line.split(" into ", 1)[1].split()[0]
        return Calibration(K, T, None, None, frame, path)
    if "K" in values or ("T" in values and "R" not in values):  # the plain K: / D: / T: layout
        K = _numbers_of(path, values, "K", 9).reshape(3, 3) if "K" in values else None
        T = _transform(path, "T", values["T"]) if "T" in values else None
        D = values.get("D")
        return Calibration(
            None if K is None else torch.from_numpy(K).float(),
            None if T is None else torch.from_numpy(T).float(),
            None if D is None else torch.from_numpy(D).float(),
            None,
            "camera",
            path,
        )
    if "R" in values and "T" in values:
        if written_by_kcalib:
            T = np.eye(4)
            T[:3] = np.concatenate(
                [_numbers_of(path, values, "R", 9).reshape(3, 3), _numbers_of(path, values, "T", 3).reshape(3, 1)],
                axis=1,
            )
            return Calibration(None, torch.from_numpy(T).float(), None, None, "camera", path)
        if not path.with_name("calib_cam_to_cam.txt").is_file():
            raise ValueError(
                f"{path}: KITTI raw R/T map LiDAR -> unrectified camera 0; put calib_cam_to_cam.txt "
                "beside it to get the rectified camera-2 extrinsic kcalib uses"
            )
        K, T, _ = read_raw_calib(path.parent)
        return Calibration(K, T, None, None, "camera_2_rectified", path)
    raise ValueError(
        f"{path}: not a calibration kcalib knows (found keys {sorted(values)}; expected KITTI "
        "P2/R0_rect/Tr_velo_to_cam, KITTI raw R/T, or K:/D:/T: lines)"
    )


def _read_mapping(path: Path) -> Calibration:
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as err:
        raise ValueError(f"{path}: not valid {path.suffix.lstrip('.').upper()}: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping with K and/or T_cam_lidar, got {type(data).__name__}")
    K = None
    for key in ("K", "camera_matrix"):
        if key in data:
            K = torch.from_numpy(_numbers(path, key, data[key], (9,)).reshape(3, 3)).float()
            break
    D = None
    for key in ("D", "distortion", "distortion_coefficients"):
        if key in data and data[key] is not None:
            D = torch.from_numpy(_numbers(path, key, data[key], tuple(range(0, 15)))).float()
            break
    model = data.get("model", data.get("distortion_model"))
    T = None
    for key, invert in (("T_cam_lidar", False), ("T", False), ("T_lidar_cam", True)):
        if key in data:
            M = _transform(path, key, data[key])
            T = torch.from_numpy(np.linalg.inv(M) if invert else M).float()
            check_transform(T, f"{key} in {path}")
            break
    if K is None and T is None:
        raise ValueError(f"{path}: no K, camera_matrix, T_cam_lidar, T or T_lidar_cam entry (found {sorted(data)})")
    record = data.get("T_cam_lidar")
    frame = data.get("camera_frame") or (record.get("parent_frame") if isinstance(record, dict) else None) or "camera"
    return Calibration(K, T, D, None if model is None else str(model), str(frame), path)


def read_calibration_file(path: str | Path) -> Calibration:
    r"""Read whatever a calibration file holds (see the module docstring for the formats).

    Raises:
        FileNotFoundError: naming the path.
        ValueError: naming the file (and the line for text files) and what is wrong.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> text = "K: 700 0 640 0 700 360 0 0 1\nD: 0 0 0 0\nT: 1 0 0 0.1 0 1 0 0 0 0 1 0\n"
        >>> _ = (folder / "rig.txt").write_text(text)
        >>> calib = read_calibration_file(folder / "rig.txt")
        >>> calib.T_cam_lidar[0, 3].item(), calib.K[0, 0].item()
        (0.10000000149011612, 700.0)
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".txt":
        return _read_text(path)
    if suffix in (".json", ".yaml", ".yml"):
        return _read_mapping(path)
    raise ValueError(f"{path}: unknown calibration format {suffix!r} (use .txt, .json, .yaml or .yml)")


def read_extrinsic(path: str | Path) -> torch.Tensor:
    """Read ``T_cam_lidar (4, 4)`` (LiDAR -> camera, float32) from any calibration file kcalib reads.

    A KITTI object file gives the rectified camera-2 extrinsic, the same matrix as every other entry point.

    Raises:
        ValueError: naming the file, when it holds no extrinsic.
    """
    calib = read_calibration_file(path)
    if calib.T_cam_lidar is None:
        raise ValueError(f"{calib.path}: holds no extrinsic (T_cam_lidar, T or T_lidar_cam)")
    return calib.T_cam_lidar


def read_camera_and_extrinsic(path: str | Path) -> tuple[Camera, torch.Tensor]:
    """Read the camera (``K``, distortion, model) and ``T_cam_lidar (4, 4)`` (LiDAR -> camera) from one file.

    Raises:
        ValueError: naming the file, when ``K`` or the extrinsic is missing, or the coefficients do not fit the model
            (4, 5, 8, 12 or 14 for OpenCV's pinhole model, 4 for fisheye).
    """
    calib = read_calibration_file(path)
    if calib.K is None or calib.T_cam_lidar is None:
        missing = " and ".join(n for n, v in (("K", calib.K), ("T_cam_lidar", calib.T_cam_lidar)) if v is None)
        raise ValueError(f"{calib.path}: missing {missing}")
    return calib.camera(), calib.T_cam_lidar


def read_camera(path: str | Path) -> Camera:
    """Read the camera (``K``, distortion, model) from a calibration file, whether or not it holds an extrinsic.

    Raises:
        ValueError: naming the file, when ``K`` is missing or the coefficients do not fit the model.
    """
    return read_calibration_file(path).camera()


def read_intrinsics_and_extrinsic(path: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Read ``K (3, 3)`` and ``T_cam_lidar (4, 4)`` (LiDAR -> camera) from one file, for projecting points.

    Raises:
        ValueError: naming the file, when either is missing, or when the file gives non-zero distortion
            coefficients, which ``K`` alone cannot carry (use :func:`read_camera_and_extrinsic`).
    """
    calib = read_calibration_file(path)
    if calib.K is None or calib.T_cam_lidar is None:
        missing = " and ".join(n for n, v in (("K", calib.K), ("T_cam_lidar", calib.T_cam_lidar)) if v is None)
        raise ValueError(f"{calib.path}: missing {missing}")
    if calib.distortion is not None and bool((calib.distortion != 0).any()):
        raise ValueError(
            f"{calib.path}: distortion coefficients {calib.distortion.tolist()} are not zero and K alone "
            "cannot carry them; read it with read_camera_and_extrinsic"
        )
    return calib.K, calib.T_cam_lidar

"""Calibration results as files that say their frames: JSON, YAML and KITTI ``calib_velo_to_cam.txt``."""

from __future__ import annotations

import json
from pathlib import Path

import torch
import yaml
from kornia.geometry.conversions import euler_from_quaternion, rotation_matrix_to_quaternion

from kcalib._checks import check_transform
from kcalib.data.calibration_io import WRITTEN_BY_KCALIB

EULER_CONVENTION = "R = Rz(yaw) @ Ry(pitch) @ Rx(roll), extrinsic x-y-z (scipy 'xyz'), radians"


def calibration_record(
    T_cam_lidar: torch.Tensor, parent: str = "camera", child: str = "lidar", extra: dict | None = None
) -> dict:
    """Describe an extrinsic in a dict: both directions, matrix, translation, quaternion and Euler angles.

    Args:
        T_cam_lidar: ``(4, 4)`` transform mapping points of the ``child`` (LiDAR) frame into the ``parent`` (camera).
        parent, child: frame names.
        extra: more fields to store (e.g. the quality of a refinement).

    Example:
        >>> record = calibration_record(torch.eye(4))
        >>> record["T_cam_lidar"]["quaternion_xyzw"]
        [0.0, 0.0, 0.0, 1.0]
    """
    check_transform(T_cam_lidar, "T_cam_lidar")
    if T_cam_lidar.shape != (4, 4):
        raise ValueError(f"T_cam_lidar must be one (4, 4) transform, got {tuple(T_cam_lidar.shape)}")
    T = T_cam_lidar.detach().double().cpu()
    inverse = torch.linalg.inv(T)

    def describe(M: torch.Tensor, parent_frame: str, child_frame: str) -> dict:
        q = rotation_matrix_to_quaternion(M[:3, :3].contiguous())  # (w, x, y, z)
        roll, pitch, yaw = euler_from_quaternion(*q.unbind(-1))
        return {
            "parent_frame": parent_frame,
            "child_frame": child_frame,
            "maps": f"points in {child_frame} -> {parent_frame}: p_{parent_frame} = T @ p_{child_frame}",
            "matrix_row_major": M.tolist(),
            "translation_m": M[:3, 3].tolist(),
            "quaternion_xyzw": [float(q[1]), float(q[2]), float(q[3]), float(q[0])],
            "roll_pitch_yaw_rad": [float(roll), float(pitch), float(yaw)],
            "euler_convention": EULER_CONVENTION,
        }

    record = {"T_cam_lidar": describe(T, parent, child), "T_lidar_cam": describe(inverse, child, parent)}
    if extra:
        record.update(extra)
    return record


def write_calibration(path: str | Path, T_cam_lidar: torch.Tensor, overwrite: bool = False, **kwargs: object) -> Path:
    """Write ``T_cam_lidar`` to ``.json``, ``.yaml``/``.yml`` (:func:`calibration_record`) or KITTI ``.txt``.

    The KITTI format is ``calib_velo_to_cam.txt``: ``R:`` (9 numbers, row-major) and ``T:`` (3 numbers) of the
    LiDAR -> camera transform. An existing file is only replaced with ``overwrite=True``.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass --force to overwrite")
    suffix = path.suffix.lower()
    if suffix == ".txt":
        check_transform(T_cam_lidar, "T_cam_lidar")
        T = T_cam_lidar.detach().double().cpu().numpy()
        lines = [f"calib_time: {WRITTEN_BY_KCALIB}", "R: " + " ".join(f"{v:.9e}" for v in T[:3, :3].reshape(-1)),
                 "T: " + " ".join(f"{v:.9e}" for v in T[:3, 3]), "delta_f: 0 0", "delta_c: 0 0"]  # fmt: skip
        path.write_text("\n".join(lines) + "\n")
        return path
    record = calibration_record(T_cam_lidar, **kwargs)  # type: ignore[arg-type]
    if suffix == ".json":
        path.write_text(json.dumps(record, indent=2))
    elif suffix in (".yaml", ".yml"):
        path.write_text(yaml.safe_dump(record, sort_keys=False))
    else:
        raise ValueError(f"{path}: unknown calibration format {suffix!r} (use .json, .yaml or .txt)")
    return path


__all__ = ["EULER_CONVENTION", "calibration_record", "write_calibration"]

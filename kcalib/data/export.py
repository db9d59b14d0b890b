"""Calibration results as files that say their frames: JSON, YAML and a KITTI object-layout ``.txt``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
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
        translation, quaternion, (roll, pitch, yaw) = _pose(M)
        return {
            "parent_frame": parent_frame,
            "child_frame": child_frame,
            "maps": f"points in {child_frame} -> {parent_frame}: p_{parent_frame} = T @ p_{child_frame}",
            "matrix_row_major": M.tolist(),
            "translation_m": translation,
            "quaternion_xyzw": quaternion,
            "roll_pitch_yaw_rad": [roll, pitch, yaw],
            "euler_convention": EULER_CONVENTION,
            # tf's static_transform_publisher takes the pose of child_frame in frame_id: x y z yaw pitch roll.
            "ros_static_transform_publisher": " ".join(
                [f"{v:.6f}" for v in (*translation, yaw, pitch, roll)] + [parent_frame, child_frame]
            ),
            "urdf_joint": urdf_joint(M, parent_frame, child_frame),
        }

    record = {"T_cam_lidar": describe(T, parent, child), "T_lidar_cam": describe(inverse, child, parent)}
    if extra:
        record.update(extra)
    return record


def _pose(T: torch.Tensor) -> tuple[list[float], list[float], list[float]]:
    """Return translation, quaternion ``(x, y, z, w)`` and URDF ``rpy`` (fixed axes x-y-z) of a ``(4, 4)`` pose."""
    T = T.detach().double().cpu()
    q = rotation_matrix_to_quaternion(T[:3, :3].contiguous())  # (w, x, y, z)
    roll, pitch, yaw = euler_from_quaternion(*q.unbind(-1))
    return (
        T[:3, 3].tolist(),
        [float(q[1]), float(q[2]), float(q[3]), float(q[0])],
        [float(roll), float(pitch), float(yaw)],
    )


def urdf_joint(T_parent_child: torch.Tensor, parent: str, child: str) -> str:
    """Write a URDF fixed ``<joint>`` placing link ``child`` in link ``parent`` (``p_parent = T @ p_child``).

    URDF's ``rpy`` is roll about x, then pitch about y, then yaw about z, all fixed axes: ``R = Rz Ry Rx``.

    Example:
        >>> print(urdf_joint(torch.eye(4), "camera", "lidar"))
        <joint name="camera_to_lidar" type="fixed">
          <parent link="camera"/>
          <child link="lidar"/>
          <origin xyz="0.000000 0.000000 0.000000" rpy="0.000000 0.000000 0.000000"/>
        </joint>
    """
    check_transform(T_parent_child, "T_parent_child")
    xyz, _, rpy = _pose(T_parent_child)
    numbers = lambda values: " ".join(f"{v:.6f}" for v in values)  # noqa: E731
    return "\n".join(
        [
            f'<joint name="{parent}_to_{child}" type="fixed">',
            f'  <parent link="{parent}"/>',
            f'  <child link="{child}"/>',
            f'  <origin xyz="{numbers(xyz)}" rpy="{numbers(rpy)}"/>',
            "</joint>",
        ]
    )


def ros_snippets(T_cam_lidar: torch.Tensor, parent: str = "camera", child: str = "lidar") -> str:
    """Give the extrinsic as a ROS user types it: ``static_transform_publisher`` for ROS 1 and ROS 2, and a URDF joint.

    Both publish the pose of ``child`` (the LiDAR) in ``parent`` (the camera's optical frame: x right, y down,
    z forward), in the quaternion form, which unlike yaw-pitch-roll stays exact near gimbal lock (a camera optical
    frame's pitch relative to a LiDAR is about -90 degrees).

    Example:
        >>> print(ros_snippets(torch.eye(4)).splitlines()[1].split()[-4:])
        ['0.000000000', '1.000000000', 'camera', 'lidar']
    """
    check_transform(T_cam_lidar, "T_cam_lidar")
    (x, y, z), (qx, qy, qz, qw), _ = _pose(T_cam_lidar)
    t = f"{x:.6f} {y:.6f} {z:.6f}"
    q = f"{qx:.9f} {qy:.9f} {qz:.9f} {qw:.9f}"
    ros2 = (
        f"ros2 run tf2_ros static_transform_publisher --x {x:.6f} --y {y:.6f} --z {z:.6f} --qx {qx:.9f} "
        f"--qy {qy:.9f} --qz {qz:.9f} --qw {qw:.9f} --frame-id {parent} --child-frame-id {child}"
    )
    return "\n".join(
        [
            f"# ROS 1 (tf2_ros): the pose of {child} in {parent}, x y z qx qy qz qw parent child",
            f"rosrun tf2_ros static_transform_publisher {t} {q} {parent} {child}",
            "",
            "# ROS 2 (Humble and newer)",
            ros2,
            "",
            "# URDF",
            urdf_joint(T_cam_lidar, parent, child),
            "",
        ]
    )


def write_calibration(
    path: str | Path,
    T_cam_lidar: torch.Tensor,
    overwrite: bool = False,
    K: torch.Tensor | None = None,
    parent: str = "camera",
    child: str = "lidar",
    extra: dict | None = None,
    distortion: torch.Tensor | None = None,
    model: str = "radtan",
) -> Path:
    """Write ``T_cam_lidar`` (LiDAR -> camera) to ``.json``, ``.yaml``/``.yml`` or a KITTI object-layout ``.txt``.

    JSON and YAML hold :func:`calibration_record` (both directions, quaternion, the ROS
    ``static_transform_publisher`` arguments, the frame names), and the camera when ``K`` is given (``K``, and ``D``
    and ``model`` for a lens), so that the file is a whole calibration that every kcalib command reads back (``kcalib
    check --image ... --calib FILE``). The ``.txt`` is a KITTI object calibration, which
    every KITTI tool reads as ``P2 @ R0_rect @ Tr_velo_to_cam``: ``Tr_velo_to_cam`` is the extrinsic, ``R0_rect``
    the identity and ``P2 = K [I | 0]``, because the extrinsic already maps into ``parent`` (camera 2, rectified, for
    KITTI data); it needs ``K``. An existing file is only replaced with ``overwrite=True``.

    Args:
        path: the file; its suffix picks the format.
        T_cam_lidar: ``(4, 4)`` extrinsic, LiDAR -> camera.
        overwrite: replace an existing file.
        K: ``(3, 3)`` camera matrix (needed for ``.txt``).
        parent, child: frame names (e.g. ``"camera_2_rectified"``, ``"lidar"``).
        extra: more fields for JSON/YAML.
        distortion, model: the lens (OpenCV order; see :class:`kcalib.geometry.Camera`), written to JSON/YAML with
            ``K``; the KITTI layout has no place for them.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; not overwritten")
    suffix = path.suffix.lower()
    if suffix == ".txt":
        check_transform(T_cam_lidar, "T_cam_lidar")
        if K is None:
            raise ValueError(f"{path}: the KITTI layout holds P2, so writing it needs K")
        T = T_cam_lidar.detach().double().cpu().numpy()
        P2 = np.concatenate([K.detach().double().cpu().numpy(), np.zeros((3, 1))], axis=1)
        numbers = lambda a: " ".join(f"{v:.12e}" for v in np.asarray(a).reshape(-1))  # noqa: E731
        lines = [
            f"# {WRITTEN_BY_KCALIB}; Tr_velo_to_cam maps points of {child} into {parent} (p = Tr p_lidar)",
            f"# R0_rect is the identity and P2 = K [I | 0] because Tr_velo_to_cam already ends in {parent}",
            f"P2: {numbers(P2)}",
            f"R0_rect: {numbers(np.eye(3))}",
            f"Tr_velo_to_cam: {numbers(T[:3])}",
        ]
        path.write_text("\n".join(lines) + "\n")
        return path
    camera = {}
    if K is not None:
        camera["K"] = K.detach().double().cpu().tolist()
        if distortion is not None:
            camera |= {"D": distortion.detach().double().cpu().tolist(), "model": model}
    record = calibration_record(T_cam_lidar, parent=parent, child=child, extra={**camera, **(extra or {})})
    if suffix == ".json":
        path.write_text(json.dumps(record, indent=2))
    elif suffix in (".yaml", ".yml"):
        path.write_text(yaml.safe_dump(record, sort_keys=False))
    else:
        raise ValueError(f"{path}: unknown calibration format {suffix!r} (use .json, .yaml or .txt)")
    return path


CALIBRATION_FORMATS = (".json", ".yaml", ".txt")


def write_calibration_files(
    folder: str | Path,
    T_cam_lidar: torch.Tensor,
    K: torch.Tensor,
    stem: str = "T_cam_lidar",
    parent: str = "camera",
    child: str = "lidar",
    extra: dict | None = None,
    overwrite: bool = False,
    distortion: torch.Tensor | None = None,
    model: str = "radtan",
) -> list[Path]:
    """Write ``T_cam_lidar`` in every format a user may need, into ``folder``.

    The files are ``{stem}.json``, ``{stem}.yaml``, ``{stem}.txt`` (:func:`write_calibration`) and
    ``{stem}_ros.txt`` (:func:`ros_snippets`).

    Nothing is written when one of the files exists and ``overwrite`` is false.

    Args:
        folder: the output folder (made if missing).
        T_cam_lidar: ``(4, 4)`` extrinsic, LiDAR -> camera.
        K: ``(3, 3)`` camera matrix (for the KITTI layout).
        stem: the file names' stem.
        parent, child: frame names.
        extra: more fields for JSON/YAML (e.g. how the extrinsic was found).
        overwrite: replace existing files.
        distortion, model: the lens, for JSON/YAML (:func:`write_calibration`).

    Returns:
        The paths written.

    Example:
        >>> import tempfile
        >>> K = torch.tensor([[700.0, 0.0, 600.0], [0.0, 700.0, 180.0], [0.0, 0.0, 1.0]])
        >>> [p.name for p in write_calibration_files(tempfile.mkdtemp(), torch.eye(4), K)]
        ['T_cam_lidar.json', 'T_cam_lidar.yaml', 'T_cam_lidar.txt', 'T_cam_lidar_ros.txt']
    """
    folder = Path(folder)
    paths = [folder / f"{stem}{ext}" for ext in CALIBRATION_FORMATS] + [folder / f"{stem}_ros.txt"]
    existing = [str(p) for p in paths if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{', '.join(existing)} exist(s); nothing written")
    check_transform(T_cam_lidar, "T_cam_lidar")
    folder.mkdir(parents=True, exist_ok=True)
    names = {"parent": parent, "child": child}
    for path in paths[:-1]:
        write_calibration(
            path, T_cam_lidar, overwrite=True, K=K, extra=extra, distortion=distortion, model=model, **names
        )
    paths[-1].write_text(ros_snippets(T_cam_lidar, parent, child))
    return paths


__all__ = [
    "CALIBRATION_FORMATS",
    "EULER_CONVENTION",
    "calibration_record",
    "ros_snippets",
    "urdf_joint",
    "write_calibration",
    "write_calibration_files",
]

"""Frames and folders the data tests build (shared by the data tests and the CLI tests)."""

import json
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from skimage import io

from kcalib.data import (
    Frame,
)
from tests.conftest import kitti_T, scan_points


def synthetic_frames(n=3, size=(60, 200)):
    K = torch.tensor([[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]])
    frames = []
    for i in range(n):
        g = torch.Generator().manual_seed(i)
        pts = torch.cat([scan_points(2000 + 100 * i, 1, g)[0], torch.rand(2000 + 100 * i, 1, generator=g)], 1)
        frames.append(Frame(torch.rand(3, *size, generator=g), pts, K, kitti_T(), name=f"synthetic/{i}"))
    return frames


def write_folder(root, frame, fmt):
    (root / "images").mkdir(parents=True)
    (root / "points").mkdir()
    io.imsave(
        root / "images" / "a.png", (frame.image.permute(1, 2, 0).numpy() * 255).astype(np.uint8), check_contrast=False
    )
    pts = frame.points.numpy()
    if fmt == "npy":
        np.save(root / "points" / "a.npy", pts)
    elif fmt == "bin":
        pts.tofile(root / "points" / "a.bin")
    else:
        header = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        header += f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA {fmt}\n"
        body = (
            pts.astype(np.float32).tobytes()
            if fmt == "binary"
            else "\n".join(" ".join(f"{v:.9g}" for v in p) for p in pts)
        )
        (root / "points" / "a.pcd").write_bytes(header.encode() + (body if isinstance(body, bytes) else body.encode()))


def write_compressed_pcd(path, columns):
    """Write a PCD the way PCL does by default: DATA binary_compressed, LZF over the fields one after another."""
    import lzf

    names = list(columns)
    types = {np.dtype(np.float32): ("F", 4), np.dtype(np.uint16): ("U", 2), np.dtype(np.float64): ("F", 8)}
    n = len(columns[names[0]])
    header = (
        "\n".join(
            [
                "VERSION 0.7",
                "FIELDS " + " ".join(names),
                "SIZE " + " ".join(str(types[columns[k].dtype][1]) for k in names),
                "TYPE " + " ".join(types[columns[k].dtype][0] for k in names),
                "COUNT " + " ".join("1" for _ in names),
                f"WIDTH {n}",
                "HEIGHT 1",
                "VIEWPOINT 0 0 0 1 0 0 0",
                f"POINTS {n}",
                "DATA binary_compressed",
            ]
        )
        + "\n"
    )
    body = b"".join(np.ascontiguousarray(columns[k]).tobytes() for k in names)
    packed = lzf.compress(body, 2 * len(body) + 16)  # random floats do not shrink: allow growth
    path.write_bytes(header.encode() + np.array([len(packed), len(body)], "<u4").tobytes() + packed)


# The fixed calibrations of the keyframe's log, as nuScenes publishes them (translation, rotation w x y z).
LIDAR_TO_EGO = (
    [0.985793, 0.0, 1.84019],
    [0.7077955119163518, -0.006492242056004365, 0.010646214713995808, -0.7063073142877817],
)
FRONT_TO_EGO = (
    [1.70079118954, 0.0159456324149, 1.51095763913],
    [0.4998015430569128, -0.5030316162024876, 0.4997798114386805, -0.49737083824542755],
)


def _matrix(translation, rotation_wxyz) -> np.ndarray:
    T = np.eye(4)
    w, x, y, z = rotation_wxyz
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    T[:3, 3] = translation
    return T


def _record(T: np.ndarray, **more) -> dict:
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return {"translation": T[:3, 3].tolist(), "rotation": [w, x, y, z], **more}


def write_release(root: Path, keyframe: Path, samples: int = 2, missing_images: int = 0) -> dict:
    """A nuScenes release laid out as downloaded (one scene, CAM_FRONT and CAM_BACK), from the shared keyframe.

    CAM_FRONT and LIDAR_TOP carry their published fixed calibrations, and the ego poses hold the motion between the
    LiDAR's and the front camera's timestamps that makes the keyframe's published (motion-including) extrinsic.
    CAM_BACK gets a calibration with no motion in it. Returns the matrices used.
    """
    published = json.loads((keyframe / "calibration.json").read_text())["cameras"]
    L, C = _matrix(*LIDAR_TO_EGO), _matrix(*FRONT_TO_EGO)
    P_front, P_back = (np.array(published[c]["T_cam_lidar"]) for c in ("CAM_FRONT", "CAM_BACK"))
    C_back = L @ np.linalg.inv(P_back)
    E_lidar = _matrix([411.3, 1180.9, 0.2], np.roll(Rotation.from_euler("z", 37.0, degrees=True).as_quat(), 1))
    motion = C @ P_front @ np.linalg.inv(L)  # ego at the LiDAR's time -> ego at the front camera's time
    tables = root / "v1.0-mini"
    tables.mkdir(parents=True)
    sensors = [("s_lidar", "LIDAR_TOP", "lidar"), ("s_front", "CAM_FRONT", "camera"), ("s_back", "CAM_BACK", "camera")]
    K = {name: published[name]["K"] for name in ("CAM_FRONT", "CAM_BACK")}
    calibrated = [
        _record(L, token="c_lidar", sensor_token="s_lidar", camera_intrinsic=[]),
        _record(C, token="c_front", sensor_token="s_front", camera_intrinsic=K["CAM_FRONT"]),
        _record(C_back, token="c_back", sensor_token="s_back", camera_intrinsic=K["CAM_BACK"]),
    ]
    poses, sample_rows, data_rows = [], [], []
    for k in range(samples):
        stamp = 1532402927647951 + 500000 * k
        sample_rows.append({"token": f"sample{k}", "timestamp": stamp, "scene_token": "scene0"})
        poses += [
            _record(E_lidar, token=f"p{k}_lidar", timestamp=stamp),
            _record(E_lidar @ np.linalg.inv(motion), token=f"p{k}_front", timestamp=stamp - 35491),
            _record(E_lidar, token=f"p{k}_back", timestamp=stamp),
        ]
        for channel, source, calib, pose in (
            ("LIDAR_TOP", "LIDAR_TOP.pcd.bin", "c_lidar", f"p{k}_lidar"),
            ("CAM_FRONT", "CAM_FRONT.jpg", "c_front", f"p{k}_front"),
            ("CAM_BACK", "CAM_BACK.jpg", "c_back", f"p{k}_back"),
        ):
            suffix = ".pcd.bin" if channel == "LIDAR_TOP" else ".jpg"
            name = f"samples/{channel}/n015-2018-07-24-11-22-45+0800__{channel}__{stamp}{suffix}"
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            skip = channel == "CAM_FRONT" and k >= samples - missing_images
            if not skip:
                (root / name).symlink_to((keyframe / source).resolve())
            data_rows.append(
                {
                    "token": f"d{k}_{channel}",
                    "sample_token": f"sample{k}",
                    "ego_pose_token": pose,
                    "calibrated_sensor_token": calib,
                    "filename": name,
                    "is_key_frame": True,
                    "timestamp": stamp,
                }
            )
    data_rows.append(dict(data_rows[0], token="sweep", is_key_frame=False))  # a non-key sweep is never a frame
    scene = [{"token": "scene0", "name": "scene-0061", "log_token": "log0", "nbr_samples": samples}]
    for name, rows in (
        ("sensor", [{"token": t, "channel": c, "modality": m} for t, c, m in sensors]),
        ("calibrated_sensor", calibrated),
        ("ego_pose", poses),
        ("sample", sample_rows),
        ("sample_data", data_rows),
        ("scene", scene),
    ):
        (tables / f"{name}.json").write_text(json.dumps(rows))
    return {"L": L, "C": C, "P_front": P_front, "C_back": C_back}

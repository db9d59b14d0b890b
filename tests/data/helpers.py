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
    h, w = size
    K = torch.tensor([[100.0, 0.0, (w - 1) / 2], [0.0, 100.0, (h - 1) / 2], [0.0, 0.0, 1.0]])  # centred at any size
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


# The fixed calibrations of the keyframe's log (Singapore, n015), as nuScenes publishes them: translation (m) and
# rotation (w, x, y, z) of each sensor in the ego frame.
LIDAR_TO_EGO = (
    [0.943713, 0.0, 1.84023],
    [0.7077955119163518, -0.006492242056004365, 0.010646214713995808, -0.7063073142877817],
)
CAMERAS_TO_EGO = {
    "CAM_FRONT": (
        [1.70079118954, 0.0159456324149, 1.51095763913],
        [0.4998015430569128, -0.5030316162024876, 0.4997798114386805, -0.49737083824542755],
    ),
    "CAM_FRONT_RIGHT": (
        [1.5508477543, -0.493404796419, 1.49574800619],
        [0.2060347966337182, -0.2026940577919598, 0.6824507824531167, -0.6713610884174485],
    ),
    "CAM_FRONT_LEFT": (
        [1.52387798135, 0.494631336551, 1.50932822144],
        [0.6757265034669446, -0.6736266522251881, 0.21214015046209478, -0.21122827103904068],
    ),
    "CAM_BACK": (
        [0.0283260309358, 0.00345136761476, 1.57910346144],
        [0.5037872666382278, -0.49740249788611096, -0.4941850223835201, 0.5045496097725578],
    ),
    "CAM_BACK_LEFT": (
        [1.03569100218, 0.484795032713, 1.59097014818],
        [0.6924185592174665, -0.7031619420114925, -0.11648342771943819, 0.11203317912370753],
    ),
    "CAM_BACK_RIGHT": (
        [1.0148780988, -0.480568219723, 1.56239545128],
        [0.12280980120078765, -0.132400842670559, -0.7004305821388234, 0.690496031265798],
    ),
}


def _matrix(translation, rotation_wxyz) -> np.ndarray:
    T = np.eye(4)
    w, x, y, z = rotation_wxyz
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    T[:3, 3] = translation
    return T


def _record(T: np.ndarray, **more) -> dict:
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return {"translation": T[:3, 3].tolist(), "rotation": [w, x, y, z], **more}


def published_motion(keyframe: Path) -> dict:
    """Per camera of the shared keyframe: the ego motion ``(4, 4)`` from the LiDAR's to the camera's timestamp that
    its published extrinsic holds beside the fixed calibrations (``C @ P @ inv(L)``), and the time between them (s)."""
    data = json.loads((keyframe / "calibration.json").read_text())
    L = _matrix(*LIDAR_TO_EGO)
    out = {}
    for name, entry in data["cameras"].items():
        motion = _matrix(*CAMERAS_TO_EGO[name]) @ np.array(entry["T_cam_lidar"]) @ np.linalg.inv(L)
        out[name] = (motion, (data["lidar_timestamp_us"] - entry["timestamp_us"]) / 1e6)
    return out


def write_release(root: Path, keyframe: Path, samples: int = 2, missing_images: int = 0) -> dict:
    """A nuScenes release laid out as downloaded (one scene of ``samples`` keyframes), from the shared keyframe.

    Every sensor carries its published fixed calibration, and the ego poses hold the motion between the LiDAR's and
    each camera's timestamps that the keyframe's published extrinsics hold. The front camera's last
    ``missing_images`` images are left out. Returns the fixed ``(4, 4)`` sensor-to-ego matrices by channel.
    """
    published = json.loads((keyframe / "calibration.json").read_text())
    motions = published_motion(keyframe)
    channels = ["LIDAR_TOP", *published["cameras"]]
    to_ego = {"LIDAR_TOP": _matrix(*LIDAR_TO_EGO)} | {c: _matrix(*CAMERAS_TO_EGO[c]) for c in published["cameras"]}
    E_lidar = _matrix([411.3, 1180.9, 0.2], np.roll(Rotation.from_euler("z", 37.0, degrees=True).as_quat(), 1))
    tables = root / "v1.0-mini"
    tables.mkdir(parents=True)
    sensors = [
        {"token": f"s_{c}", "channel": c, "modality": "lidar" if c == "LIDAR_TOP" else "camera"} for c in channels
    ]
    calibrated = [
        _record(
            to_ego[c],
            token=f"c_{c}",
            sensor_token=f"s_{c}",
            camera_intrinsic=published["cameras"].get(c, {}).get("K", []),
        )
        for c in channels
    ]
    poses, sample_rows, data_rows = [], [], []
    for k in range(samples):
        stamp = published["lidar_timestamp_us"] + 500000 * k
        sample_rows.append({"token": f"sample{k}", "timestamp": stamp, "scene_token": "scene0"})
        for channel in channels:
            if channel == "LIDAR_TOP":
                pose, source, suffix, at = E_lidar, published["lidar"], ".pcd.bin", stamp
            else:
                motion, dt = motions[channel]
                pose, source, suffix = E_lidar @ np.linalg.inv(motion), published["cameras"][channel]["image"], ".jpg"
                at = stamp - round(dt * 1e6)
            poses.append(_record(pose, token=f"p{k}_{channel}", timestamp=at))
            name = f"samples/{channel}/n015-2018-07-24-11-22-45+0800__{channel}__{at}{suffix}"
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            if not (channel == "CAM_FRONT" and k >= samples - missing_images):
                (root / name).symlink_to((keyframe / source).resolve())
            data_rows.append(
                {
                    "token": f"d{k}_{channel}",
                    "sample_token": f"sample{k}",
                    "ego_pose_token": f"p{k}_{channel}",
                    "calibrated_sensor_token": f"c_{channel}",
                    "filename": name,
                    "is_key_frame": True,
                    "timestamp": at,
                }
            )
    data_rows.append(dict(data_rows[0], token="sweep", is_key_frame=False))  # a non-key sweep is never a frame
    scene = [{"token": "scene0", "name": "scene-0061", "log_token": "log0", "nbr_samples": samples}]
    for name, rows in (
        ("sensor", sensors),
        ("calibrated_sensor", calibrated),
        ("ego_pose", poses),
        ("sample", sample_rows),
        ("sample_data", data_rows),
        ("scene", scene),
    ):
        (tables / f"{name}.json").write_text(json.dumps(rows))
    return to_ego

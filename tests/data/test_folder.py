import json

import numpy as np
import pytest
import torch

from kcalib.data import (
    FolderFrames,
    read_intrinsics_and_extrinsic,
    read_pcd,
    read_scan,
)
from tests.conftest import kitti_K, kitti_T, require_shared_data
from tests.data.helpers import synthetic_frames, write_compressed_pcd, write_folder


@pytest.mark.parametrize("fmt", ["npy", "bin", "ascii", "binary"])
def test_folder_frames_formats(tmp_path, fmt):
    frame = synthetic_frames(1)[0]
    write_folder(tmp_path, frame, fmt)
    (tmp_path / "calib.yaml").write_text(f"K: {frame.K.tolist()}\nT_cam_lidar: {frame.T_cam_lidar.tolist()}\n")
    loaded = FolderFrames(tmp_path)
    assert len(loaded) == 1
    out = loaded[0]
    assert torch.allclose(out.points, frame.points, atol=1e-6)
    assert torch.allclose(out.K, frame.K) and torch.allclose(out.T_cam_lidar, frame.T_cam_lidar)
    assert out.image.shape == frame.image.shape and (out.image - frame.image).abs().max() < 1 / 255 + 1e-6


def test_calibration_json_and_inverse(tmp_path):
    T = kitti_T()
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"K": kitti_K().flatten().tolist(), "T_lidar_cam": torch.linalg.inv(T).tolist()}))
    K, T_read = read_intrinsics_and_extrinsic(path)
    assert torch.allclose(K, kitti_K()) and torch.allclose(T_read, T, atol=1e-6)
    path.write_text('{"K": [1, 2]}')
    with pytest.raises(ValueError, match="c.json: 'K' must hold 9 numbers"):
        read_intrinsics_and_extrinsic(path)
    path.write_text('{"K": [[1,0,0],[0,1,0],[0,0,1]]}')
    with pytest.raises(ValueError, match="missing T_cam_lidar"):
        read_intrinsics_and_extrinsic(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_intrinsics_and_extrinsic(path)


def test_folder_unpaired_and_bad_scans(tmp_path):
    frame = synthetic_frames(1)[0]
    write_folder(tmp_path, frame, "npy")
    (tmp_path / "calib.yaml").write_text(f"K: {frame.K.tolist()}\nT_cam_lidar: {frame.T_cam_lidar.tolist()}\n")
    np.save(tmp_path / "points" / "b.npy", np.zeros((5, 3), np.float32))
    with pytest.raises(ValueError, match=r"1 files have no partner.*'b'"):
        FolderFrames(tmp_path)
    np.save(tmp_path / "points" / "b.npy", np.zeros((5, 2), np.float32))
    with pytest.raises(ValueError, match=r"b.npy: expected an \(N, 3\) or \(N, 4\)"):
        read_scan(tmp_path / "points" / "b.npy")
    pcd = tmp_path / "c.pcd"
    pcd.write_text(
        "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
        "1 2 3\nnan nan nan\n"
    )
    with pytest.warns(UserWarning, match="dropped 1 of 2 points"):
        assert read_pcd(pcd).shape == (1, 4)
    # One policy for every format with a "no return" marker: NaN coordinates dropped and counted, the rest an error.
    organised = np.arange(40, dtype=np.float32).reshape(10, 4)
    organised[[2, 7], :3] = np.nan
    np.save(tmp_path / "organised.npy", organised)
    with pytest.warns(UserWarning, match=r"dropped 2 of 10 points with NaN coordinates \(no return\)"):
        kept = read_scan(tmp_path / "organised.npy")
    assert torch.equal(kept, torch.from_numpy(np.delete(organised, [2, 7], axis=0)))
    organised[4, 3] = np.inf
    np.save(tmp_path / "organised.npy", organised)
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="1 of 8 points hold an infinite coordinate or a"):
        read_scan(tmp_path / "organised.npy")
    ply = tmp_path / "d.ply"
    ply.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n1 2 3\nnan nan nan\n4 5 6\n"
    )
    with pytest.warns(UserWarning, match="dropped 1 of 3 points"):
        assert read_scan(ply).shape == (2, 4)
    pcd.write_text("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 2\nDATA binary_compressed\n")
    with pytest.raises(ValueError, match="binary_compressed"):
        read_pcd(pcd)
    with pytest.raises(FileNotFoundError, match="no calib.yaml"):
        FolderFrames(tmp_path / "points")


def test_open_frames_picks_the_layout(tmp_path):
    from kcalib.data import KittiObjectFrames, open_frames

    frame = synthetic_frames(1)[0]
    write_folder(tmp_path / "folder", frame, "npy")
    (tmp_path / "folder" / "calib.yaml").write_text(
        f"K: {frame.K.tolist()}\nT_cam_lidar: {frame.T_cam_lidar.tolist()}\n"
    )
    assert isinstance(open_frames(tmp_path / "folder"), FolderFrames)
    with pytest.raises(ValueError, match="not a KITTI split"):
        open_frames(tmp_path / "folder", ids=["a"])
    with pytest.raises(FileNotFoundError, match="data folder not found"):
        open_frames(tmp_path / "none")
    kitti = require_shared_data() / "kitti_object" / "training"
    assert isinstance(open_frames(kitti, ids=["000001"]), KittiObjectFrames)


def test_pcd_binary_compressed_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(500, 3)).astype(np.float32) * 10
    columns = {
        "x": xyz[:, 0],
        "y": xyz[:, 1],
        "z": xyz[:, 2],
        "ring": rng.integers(0, 64, 500).astype(np.uint16),
        "intensity": rng.uniform(0, 255, 500).astype(np.float32),
    }
    write_compressed_pcd(tmp_path / "scan.pcd", columns)
    pts = read_scan(tmp_path / "scan.pcd")
    assert pts.shape == (500, 4)
    assert torch.equal(pts[:, :3], torch.from_numpy(xyz)) and torch.equal(
        pts[:, 3], torch.from_numpy(columns["intensity"])
    )
    raw = (tmp_path / "scan.pcd").read_bytes()
    (tmp_path / "cut.pcd").write_bytes(raw[: len(raw) - 50])
    with pytest.raises(ValueError, match="cut.pcd: binary_compressed PCD body holds"):
        read_scan(tmp_path / "cut.pcd")


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_scans_by_property_name(tmp_path, fmt):
    rng = np.random.default_rng(1)
    n = 200
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    reflectivity = rng.integers(0, 255, n).astype(np.uint8)
    header = (
        "\n".join(
            [
                "ply",
                f"format {fmt} 1.0",
                f"element vertex {n}",
                "property float x",
                "property float y",
                "property float z",
                "property uchar reflectivity",
                "property ushort ring",
                "element face 0",
                "property list uchar int vertex_indices",
                "end_header",
            ]
        )
        + "\n"
    )
    ring = np.arange(n, dtype=np.uint16)
    if fmt == "ascii":
        body = "".join(
            f"{a} {b} {c} {r} {g}\n" for (a, b, c), r, g in zip(xyz.tolist(), reflectivity, ring, strict=True)
        )
        data = header.encode() + body.encode()
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        rows = np.zeros(
            n, dtype=[("x", order + "f4"), ("y", order + "f4"), ("z", order + "f4"), ("r", "u1"), ("g", order + "u2")]
        )
        rows["x"], rows["y"], rows["z"], rows["r"], rows["g"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], reflectivity, ring
        data = header.encode() + rows.tobytes()
    (tmp_path / "scan.ply").write_bytes(data)
    pts = read_scan(tmp_path / "scan.ply")
    assert torch.allclose(pts[:, :3], torch.from_numpy(xyz), atol=1e-6)
    assert torch.equal(pts[:, 3], torch.from_numpy(reflectivity.astype(np.float32)))
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    with pytest.raises(ValueError, match="bad.ply: PLY vertices need x, y, z"):
        read_scan(tmp_path / "bad.ply")


def test_open_image_scan_pairs_is_one_rig_with_one_start(tmp_path):
    from kcalib.data import open_image_scan_pairs

    root = require_shared_data() / "kitti_object" / "training"
    (tmp_path / "images").mkdir()
    (tmp_path / "scans").mkdir()
    (tmp_path / "calib").mkdir()
    for name in ("000001", "000002"):
        (tmp_path / "images" / f"{name}.png").symlink_to(root / "image_2" / f"{name}.png")
        (tmp_path / "scans" / f"{name}.bin").symlink_to(root / "velodyne" / f"{name}.bin")
        (tmp_path / "calib" / f"{name}.txt").symlink_to(root / "calib" / f"{name}.txt")
    frames, camera_frame = open_image_scan_pairs(tmp_path / "images", tmp_path / "scans", tmp_path / "calib")
    assert [f.name for f in frames] == ["000001", "000002"] and camera_frame == "camera_2_rectified"
    (tmp_path / "init.yaml").write_text("T: [1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0]\n")
    frames, _ = open_image_scan_pairs(
        tmp_path / "images", tmp_path / "scans", tmp_path / "calib", tmp_path / "init.yaml"
    )
    assert all(float(f.T_cam_lidar[0, 3]) == 0.5 for f in frames)
    (tmp_path / "calib" / "000002.txt").unlink()
    (tmp_path / "calib" / "000002.txt").symlink_to(root / "calib" / "000000.txt")  # another day's rig
    with pytest.raises(ValueError, match="hold different extrinsics: these frames are not one rig"):
        open_image_scan_pairs(tmp_path / "images", tmp_path / "scans", tmp_path / "calib")
    # A calibration file with the camera alone (K, as the README's calib.yaml) and the start from init.
    K = frames[0].K.tolist()
    (tmp_path / "camera.yaml").write_text(f"K: {K}\n")
    frames, _ = open_image_scan_pairs(
        tmp_path / "images", tmp_path / "scans", tmp_path / "camera.yaml", tmp_path / "init.yaml"
    )
    assert all(float(f.T_cam_lidar[0, 3]) == 0.5 for f in frames) and frames[0].K.tolist() == K
    with pytest.raises(ValueError, match="camera.yaml: no extrinsic to start from"):
        open_image_scan_pairs(tmp_path / "images", tmp_path / "scans", tmp_path / "camera.yaml")

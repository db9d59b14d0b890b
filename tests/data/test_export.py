import json

import numpy as np
import pytest
import torch
import yaml
from scipy.spatial.transform import Rotation

from kcalib.data import (
    calibration_record,
    read_calibration_file,
    read_extrinsic,
    write_calibration,
    write_calibration_files,
)
from kcalib.data.export import ros_snippets, urdf_joint
from kcalib.geometry import vec_to_transform


@pytest.fixture
def T():
    return vec_to_transform(
        torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64), torch.tensor([0.5, -0.1, 0.2], dtype=torch.float64)
    )


def test_record_states_frames_and_conventions(T):
    record = calibration_record(T)
    forward, inverse = record["T_cam_lidar"], record["T_lidar_cam"]
    assert forward["parent_frame"] == "camera" and forward["child_frame"] == "lidar"
    assert inverse["parent_frame"] == "lidar" and "p_camera = T @ p_lidar" in forward["maps"]
    np.testing.assert_allclose(
        np.array(inverse["matrix_row_major"]) @ np.array(forward["matrix_row_major"]), np.eye(4), atol=1e-12
    )
    ref = Rotation.from_matrix(T[:3, :3].numpy())
    np.testing.assert_allclose(forward["quaternion_xyzw"], ref.as_quat(), atol=1e-9)
    np.testing.assert_allclose(forward["roll_pitch_yaw_rad"], ref.as_euler("xyz"), atol=1e-9)
    assert "xyz" in forward["euler_convention"]


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".txt"])
def test_write_and_read_back(tmp_path, T, suffix):
    K = torch.tensor([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])
    path = write_calibration(tmp_path / f"calib{suffix}", T, K=K, parent="camera_2_rectified")
    assert torch.allclose(read_extrinsic(path), T.float(), atol=1e-6)
    with pytest.raises(FileExistsError, match="exists; not overwritten"):
        write_calibration(path, T, K=K)
    write_calibration(path, T, overwrite=True, K=K, parent="camera_2_rectified")
    if suffix == ".txt":  # the KITTI object layout, which every KITTI tool reads as P2 @ R0_rect @ Tr_velo_to_cam
        text = path.read_text()
        assert "Tr_velo_to_cam:" in text and "R0_rect:" in text and "P2:" in text and "camera_2_rectified" in text
        calib = read_calibration_file(path)
        assert torch.allclose(calib.K, K) and calib.camera_frame == "camera_2_rectified"
        with pytest.raises(ValueError, match="needs K"):
            write_calibration(tmp_path / "noK.txt", T)
    else:
        record = read_calibration_file(path) if suffix == ".json" else None
        if record is not None:
            assert record.camera_frame == "camera_2_rectified"


def test_write_calibration_files_writes_every_format_or_nothing(tmp_path, T):
    K = torch.tensor([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])
    paths = write_calibration_files(tmp_path / "out", T, K, parent="cam", child="velodyne", extra={"note": 1})
    for path in paths[:3]:
        assert torch.allclose(read_extrinsic(path), T.float(), atol=1e-6)
    assert json.loads(paths[0].read_text())["note"] == 1
    assert "--child-frame-id velodyne" in paths[3].read_text()
    paths[1].unlink()  # one file missing, the others present: still nothing is replaced
    before = paths[0].read_text()
    with pytest.raises(FileExistsError, match="nothing written"):
        write_calibration_files(tmp_path / "out", torch.eye(4, dtype=torch.float64), K)
    assert paths[0].read_text() == before and not paths[1].exists()
    write_calibration_files(tmp_path / "out", torch.eye(4, dtype=torch.float64), K, overwrite=True)
    assert torch.allclose(read_extrinsic(paths[0]), torch.eye(4), atol=1e-6)


def test_json_and_yaml_carry_the_camera_so_that_the_file_is_a_whole_calibration(tmp_path, T):
    from kcalib.data import read_camera, read_camera_and_extrinsic

    K = torch.tensor([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])
    D = torch.tensor([-0.28, 0.09, 1.2e-3, -8e-4, -0.012])
    paths = write_calibration_files(tmp_path / "lens", T, K, distortion=D, model="radtan")
    for path in paths[:2]:  # JSON, YAML
        camera, read = read_camera_and_extrinsic(path)
        assert torch.allclose(camera.K, K) and torch.allclose(camera.distortion, D) and camera.model == "radtan"
        assert torch.allclose(read, T.float(), atol=1e-6)
    assert read_camera(paths[2]).distortion is None  # the KITTI layout has no place for a lens
    write_calibration(tmp_path / "pinhole.yaml", T, K=K)
    assert read_camera(tmp_path / "pinhole.yaml").distortion is None
    write_calibration(tmp_path / "bare.json", T)  # no K: the extrinsic alone, as before
    assert "K" not in json.loads((tmp_path / "bare.json").read_text())
    with pytest.raises(ValueError, match="bare.json: missing K"):
        read_camera(tmp_path / "bare.json")


def test_ros_static_transform_publisher_arguments(T):
    from scipy.spatial.transform import Rotation

    args = calibration_record(T, parent="camera_2_rectified")["T_cam_lidar"]["ros_static_transform_publisher"].split()
    assert args[-2:] == ["camera_2_rectified", "lidar"]
    x, y, z, yaw, pitch, roll = (float(v) for v in args[:6])
    assert np.allclose([x, y, z], T[:3, 3].double().numpy(), atol=1e-6)
    R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()  # tf: yaw about z, then pitch, then roll
    assert np.allclose(R, T[:3, :3].double().numpy(), atol=1e-5)


def test_ros_snippets_publish_the_lidar_pose_in_the_camera_near_gimbal_lock():
    import re
    import xml.etree.ElementTree as ET

    # KITTI's camera-2 extrinsic: the optical frame's pitch against the LiDAR is about -90 deg (gimbal lock).
    R = Rotation.from_euler("xyz", [0.01, -1.5603, 1.5483]).as_matrix()
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3], T[:3, 3] = torch.from_numpy(R), torch.tensor([0.06, -0.08, -0.27], dtype=torch.float64)
    text = ros_snippets(T, "camera_2_rectified", "velodyne")
    ros1 = next(line for line in text.splitlines() if line.startswith("rosrun")).split()[3:]
    assert ros1[-2:] == ["camera_2_rectified", "velodyne"]
    assert np.allclose([float(v) for v in ros1[:3]], [0.06, -0.08, -0.27])
    assert np.allclose(Rotation.from_quat([float(v) for v in ros1[3:7]]).as_matrix(), R, atol=1e-8)
    ros2 = next(line for line in text.splitlines() if line.startswith("ros2"))
    q2 = [float(re.search(f"--{k} (\\S+)", ros2).group(1)) for k in ("qx", "qy", "qz", "qw")]
    assert np.allclose(q2, [float(v) for v in ros1[3:7]])
    assert "--frame-id camera_2_rectified --child-frame-id velodyne" in ros2
    joint = ET.fromstring(urdf_joint(T, "camera_2_rectified", "velodyne"))
    assert joint.get("type") == "fixed" and joint.find("child").get("link") == "velodyne"
    rpy = [float(v) for v in joint.find("origin").get("rpy").split()]
    assert np.allclose(Rotation.from_euler("xyz", rpy).as_matrix(), R, atol=1e-5)  # URDF: fixed-axis x, y, z


def test_read_other_layouts(tmp_path, T):
    (tmp_path / "inv.yaml").write_text(yaml.safe_dump({"T_lidar_cam": torch.linalg.inv(T).flatten().tolist()}))
    assert torch.allclose(read_extrinsic(tmp_path / "inv.yaml"), T.float(), atol=1e-6)
    (tmp_path / "bad.json").write_text(json.dumps({"K": [1, 0, 0, 0, 1, 0, 0, 0, 1]}))
    with pytest.raises(ValueError, match="holds no extrinsic"):
        read_extrinsic(tmp_path / "bad.json")
    (tmp_path / "shape.json").write_text(json.dumps({"T_cam_lidar": [1, 2, 3]}))
    with pytest.raises(ValueError, match="'T_cam_lidar' must hold 12 or 16 numbers"):
        read_extrinsic(tmp_path / "shape.json")
    with pytest.raises(ValueError, match="unknown calibration format"):
        write_calibration(tmp_path / "x.csv", T)
    with pytest.raises(FileNotFoundError):
        read_extrinsic(tmp_path / "none.json")

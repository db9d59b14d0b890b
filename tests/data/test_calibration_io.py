import json
import shutil

import pytest
import torch
import yaml

from kcalib.data import (
    KittiObjectFrames,
    read_calibration_file,
    read_camera_and_extrinsic,
    read_extrinsic,
    read_intrinsics_and_extrinsic,
    read_raw_calib,
    write_calibration,
)
from tests.conftest import kitti_K, kitti_T, require_shared_data


def test_a_kitti_object_file_means_one_extrinsic_through_every_entry_point():
    split = require_shared_data() / "kitti_object" / "training"
    path = split / "calib" / "000001.txt"
    frame = KittiObjectFrames(split, ids=["000001"])[0]
    K, T = read_intrinsics_and_extrinsic(path)  # kcalib calibrate --calib
    assert torch.equal(read_extrinsic(path), frame.T_cam_lidar)  # --init (was the raw Tr_velo_to_cam: 6 cm apart)
    assert torch.equal(T, frame.T_cam_lidar) and torch.equal(K, frame.K)
    assert read_calibration_file(path).camera_frame == "camera_2_rectified"


def test_kitti_raw_velo_to_cam_needs_its_cam_to_cam(tmp_path):
    day = require_shared_data() / "kitti_raw_calib" / "2011_09_26"
    K_raw, T_raw, _ = read_raw_calib(day)
    calib = read_calibration_file(day / "calib_velo_to_cam.txt")
    assert torch.equal(calib.T_cam_lidar, T_raw) and torch.equal(calib.K, K_raw)
    shutil.copy(day / "calib_velo_to_cam.txt", tmp_path / "calib_velo_to_cam.txt")
    with pytest.raises(ValueError, match="unrectified camera 0.*calib_cam_to_cam.txt"):
        read_extrinsic(tmp_path / "calib_velo_to_cam.txt")
    written = write_calibration(tmp_path / "result.txt", kitti_T(), K=kitti_K())  # kcalib's own .txt, read back
    assert torch.allclose(read_extrinsic(written), kitti_T(), atol=1e-6)


def test_plain_text_json_yaml_and_camera_info(tmp_path):
    T = kitti_T()
    text = "K: " + " ".join(map(str, kitti_K().flatten().tolist())) + "\nD: 0 0 0 0 0\nT: "
    (tmp_path / "rig.txt").write_text(text + " ".join(map(str, T[:3].flatten().tolist())) + "\n")
    K, T_read = read_intrinsics_and_extrinsic(tmp_path / "rig.txt")
    assert torch.allclose(K, kitti_K()) and torch.allclose(T_read, T)
    (tmp_path / "t.json").write_text(json.dumps({"K": kitti_K().tolist(), "T": T[:3].tolist()}))  # 3x4 under "T"
    assert torch.allclose(read_extrinsic(tmp_path / "t.json"), T)
    inverse = torch.linalg.inv(T.double()).float()
    (tmp_path / "t.yaml").write_text(yaml.safe_dump({"T_lidar_cam": inverse.tolist()}))
    assert torch.allclose(read_extrinsic(tmp_path / "t.yaml"), T, atol=1e-6)
    info = {
        "image_width": 1920,
        "image_height": 1200,
        "distortion_model": "plumb_bob",
        "camera_matrix": {"rows": 3, "cols": 3, "data": kitti_K().flatten().tolist()},
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [-0.12, 0.16, 7e-4, 1.4e-3, 0.0]},
    }
    (tmp_path / "camera_info.yaml").write_text(yaml.safe_dump(info))
    calib = read_calibration_file(tmp_path / "camera_info.yaml")
    assert torch.allclose(calib.K, kitti_K()) and calib.distortion_model == "plumb_bob"
    assert calib.distortion.shape == (5,) and calib.T_cam_lidar is None
    with pytest.raises(ValueError, match="camera_info.yaml: holds no extrinsic"):
        read_extrinsic(tmp_path / "camera_info.yaml")


def test_distortion_becomes_a_camera_and_is_never_dropped(tmp_path):
    T = kitti_T()
    values = " ".join(map(str, T[:3].flatten().tolist()))
    (tmp_path / "rig.txt").write_text(f"K: 700 0 960 0 700 600 0 0 1\nD: -0.12 0.16 0.0007 0.0014\nT: {values}\n")
    with pytest.raises(ValueError, match=r"rig.txt: distortion coefficients .* read_camera_and_extrinsic"):
        read_intrinsics_and_extrinsic(tmp_path / "rig.txt")  # K alone would drop the lens
    assert torch.allclose(read_extrinsic(tmp_path / "rig.txt"), T)  # the extrinsic alone does not need the lens
    camera, T_read = read_camera_and_extrinsic(tmp_path / "rig.txt")
    assert camera.model == "radtan" and camera.distortion.tolist() == pytest.approx([-0.12, 0.16, 0.0007, 0.0014])
    assert torch.allclose(T_read, T)
    (tmp_path / "fish.yaml").write_text(
        yaml.safe_dump(
            {
                "K": [400, 0, 640, 0, 400, 480, 0, 0, 1],
                "D": [0.01, -0.002, 0.0, 0.0],
                "model": "equidistant",
                "T_cam_lidar": T.flatten().tolist(),
            }
        )
    )
    assert read_camera_and_extrinsic(tmp_path / "fish.yaml")[0].model == "fisheye"
    bad = {"K": [400, 0, 640, 0, 400, 480, 0, 0, 1], "D": [0.01, -0.002, 0.0], "T": T.flatten().tolist()}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match="bad.yaml: distortion of a radtan camera must hold 4 or 5"):
        read_camera_and_extrinsic(tmp_path / "bad.yaml")


def test_bad_files_name_the_file_and_the_problem(tmp_path):
    (tmp_path / "a.txt").write_text("K: 1 2 x\n")
    with pytest.raises(ValueError, match="a.txt:1"):
        read_calibration_file(tmp_path / "a.txt")
    (tmp_path / "b.txt").write_text("foo: 1 2 3\n")
    with pytest.raises(ValueError, match="b.txt: not a calibration kcalib knows"):
        read_calibration_file(tmp_path / "b.txt")
    (tmp_path / "c.json").write_text(json.dumps({"T_cam_lidar": [[1, 0, 0, 0]] * 3 + [[1, 1, 1, 1]]}))
    with pytest.raises(ValueError, match="last row must be 0 0 0 1"):
        read_extrinsic(tmp_path / "c.json")
    with pytest.raises(ValueError, match="unknown calibration format"):
        (tmp_path / "d.csv").write_text("1,2")
        read_calibration_file(tmp_path / "d.csv")
    with pytest.raises(FileNotFoundError, match="none.yaml"):
        read_extrinsic(tmp_path / "none.yaml")


def test_a_rounded_rotation_is_snapped_to_the_nearest_with_a_warning_and_a_wrong_one_refused(tmp_path):
    import json
    import warnings

    from kcalib.geometry import vec_to_transform

    T = vec_to_transform(torch.tensor([0.3, -0.2, 1.1], dtype=torch.float64), torch.tensor([0.1, -0.2, 0.3]))
    rounded = T.numpy().round(2)  # a CAD value typed with 2 decimals: 2e-3 from orthonormal
    (tmp_path / "cad.json").write_text(json.dumps({"T_cam_lidar": rounded.tolist()}))
    with pytest.warns(UserWarning, match=r"cad.json: the rotation of 'T_cam_lidar' is 0.00\d+ from orthonormal"):
        read = read_extrinsic(tmp_path / "cad.json").double()
    R = read[:3, :3]
    assert torch.allclose(R.T @ R, torch.eye(3, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(read, T, atol=0.01)  # the nearest rotation is the one that was rounded
    (tmp_path / "exact.json").write_text(json.dumps({"T_cam_lidar": T.tolist()}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert torch.allclose(read_extrinsic(tmp_path / "exact.json").double(), T, atol=1e-6)  # silent
    scaled = T.clone()
    scaled[:3, :3] *= 1.2  # no rotation: far beyond rounding
    (tmp_path / "scaled.json").write_text(json.dumps({"T_cam_lidar": scaled.tolist()}))
    with pytest.raises(ValueError, match="must hold rotations"):
        read_extrinsic(tmp_path / "scaled.json")

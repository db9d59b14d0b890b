import numpy as np
import pytest
import torch

from kcalib.data import NuScenesKeyframe, open_frames, read_nuscenes_bin
from kcalib.geometry import lidar_to_pixels
from tests.conftest import require_shared_data


def test_one_frame_per_camera_with_intensity_scaled():
    root = require_shared_data() / "nuscenes_keyframe"
    frames = open_frames(root)
    assert isinstance(frames, NuScenesKeyframe) and len(frames) == 6
    front = frames[0]
    assert front.name == "CAM_FRONT" and front.image.shape == (3, 900, 1600)
    assert front.intensity_unit == "0-255" and 0.0 <= float(front.points[:, 3].min()) and front.points[:, 3].max() <= 1
    raw = np.fromfile(root / "LIDAR_TOP.pcd.bin", dtype=np.float32).reshape(-1, 5)
    assert torch.allclose(front.points[:, :3], torch.from_numpy(raw[:, :3]))
    uv, _, valid = lidar_to_pixels(front.points[None], front.K[None], front.T_cam_lidar[None])
    inside = valid[0] & (uv[0, :, 0] >= 0) & (uv[0, :, 0] < 1600) & (uv[0, :, 1] >= 0) & (uv[0, :, 1] < 900)
    assert 2000 < int(inside.sum()) < 8000  # the README: 3k-5k returns in each camera
    assert not torch.equal(frames[1].T_cam_lidar, front.T_cam_lidar)  # every camera its own extrinsic
    assert [f.name for f in open_frames(root, ids=["CAM_BACK"])] == ["CAM_BACK"]
    with pytest.raises(ValueError, match="no camera"):
        NuScenesKeyframe(root, cameras=["CAM_TOP"])


def test_bad_sweep_names_the_file(tmp_path):
    (tmp_path / "x.pcd.bin").write_bytes(b"\0" * 21)
    with pytest.raises(ValueError, match="x.pcd.bin: 21 bytes"):
        read_nuscenes_bin(tmp_path / "x.pcd.bin")

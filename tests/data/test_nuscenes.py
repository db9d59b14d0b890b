import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kcalib.data import NuScenesFrames, NuScenesKeyframe, open_frames, read_nuscenes_bin
from kcalib.geometry import lidar_to_pixels
from tests.conftest import require_shared_data
from tests.data.helpers import write_release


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


@pytest.fixture
def release(tmp_path):
    keyframe = require_shared_data() / "nuscenes_keyframe"
    return tmp_path / "nuscenes", keyframe, write_release(tmp_path / "nuscenes", keyframe)


def test_release_frames_project_as_the_published_extrinsic(release):
    root, keyframe, made = release
    frames = open_frames(root)
    assert isinstance(frames, NuScenesFrames) and len(frames) == 4
    assert [f.name.split("__")[1] for f in frames] == ["CAM_FRONT", "CAM_BACK"] * 2
    front = frames[0]
    # The frame carries the camera's fixed extrinsic, the same for every keyframe of that camera.
    static = np.linalg.inv(made["C"]) @ made["L"]
    assert np.allclose(front.T_cam_lidar.double().numpy(), static, atol=1e-6)
    assert torch.equal(frames[2].T_cam_lidar, front.T_cam_lidar)
    # Its scan is brought to the image's instant: projected with the fixed extrinsic, it lands where the raw scan
    # does with the keyframe's published extrinsic, which includes the car's motion between the two timestamps.
    raw = read_nuscenes_bin(keyframe / "LIDAR_TOP.pcd.bin")
    published = torch.tensor(made["P_front"], dtype=torch.float32)
    uv_release, _, valid = lidar_to_pixels(front.points[None], front.K[None], front.T_cam_lidar[None])
    uv_published, _, _ = lidar_to_pixels(raw[None], front.K[None], published[None])
    seen = valid[0] & (uv_published[0, :, 0].abs() < 2000) & (uv_published[0, :, 1].abs() < 2000)
    assert int(seen.sum()) > 1000
    assert float((uv_release[0, seen] - uv_published[0, seen]).abs().max()) < 0.05
    # The fixed and the published extrinsic differ by the motion alone: 28.8 cm forward, no rotation to speak of.
    difference = made["P_front"] @ np.linalg.inv(static)
    assert Rotation.from_matrix(difference[:3, :3]).magnitude() < np.radians(0.1)
    assert 0.28 < difference[2, 3] < 0.30
    still = NuScenesFrames(root, cameras=["CAM_FRONT"], ego_motion=False)
    assert len(still) == 2 and torch.equal(still[0].points[:, :3], raw[:, :3])


def test_release_selection_and_errors(tmp_path):
    keyframe = require_shared_data() / "nuscenes_keyframe"
    root = tmp_path / "partial"
    write_release(root, keyframe, samples=3, missing_images=1)
    with pytest.warns(UserWarning, match="1 of 6 keyframe images left out"):
        frames = NuScenesFrames(root / "v1.0-mini")  # the tables' folder works as well as the data root
    assert len(frames) == 5 and frames.missing == 1
    backs = open_frames(root, ids=["CAM_BACK"])  # only the front camera's images are missing: no warning
    assert [f.name.split("__")[1] for f in backs] == ["CAM_BACK"] * 3 and backs.missing == 0
    assert len(open_frames(root, ids=["CAM_BACK", "scene-0061"])) == 3  # a release's ids also name scenes
    with pytest.raises(ValueError, match=r"no scene \['scene-0001'\]"):
        open_frames(root, ids=["scene-0001"])
    with pytest.raises(ValueError, match=r"no camera \['CAM_TOP'\]"):
        NuScenesFrames(root, cameras=["CAM_TOP"])
    with pytest.raises(ValueError, match=r"no scene \['scene-0001'\]"):
        NuScenesFrames(root, scenes=["scene-0001"])
    (root / "v1.0-test").mkdir()
    (root / "v1.0-test" / "sample_data.json").write_text("[]")
    with pytest.raises(ValueError, match="several nuScenes versions"):
        NuScenesFrames(root)
    assert len(NuScenesFrames(root, version="v1.0-mini", cameras=["CAM_BACK"])) == 3
    (root / "v1.0-test" / "sample_data.json").unlink()
    (root / "v1.0-mini" / "ego_pose.json").unlink()
    with pytest.raises(FileNotFoundError, match="ego_pose.json"):
        NuScenesFrames(root)
    with pytest.raises(FileNotFoundError, match="no nuScenes tables"):
        NuScenesFrames(tmp_path / "elsewhere")

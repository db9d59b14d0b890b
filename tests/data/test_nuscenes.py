import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kcalib.data import NuScenesFrames, NuScenesKeyframe, open_frames, read_nuscenes_bin
from kcalib.geometry import lidar_to_pixels
from tests.conftest import require_shared_data
from tests.data.helpers import published_motion, write_release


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
    assert [f.name for f in NuScenesKeyframe(root, cameras="CAM_BACK")] == ["CAM_BACK"]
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


def test_the_published_keyframe_extrinsics_hold_one_ego_motion():
    # The keyframe's published extrinsics are nuScenes' fixed calibrations plus the car's motion between the LiDAR's
    # and each camera's timestamp: the same forward speed for all six cameras, however long each waited.
    motions = published_motion(require_shared_data() / "nuscenes_keyframe")
    for name, (motion, dt) in motions.items():
        assert Rotation.from_matrix(motion[:3, :3]).magnitude() < np.radians(0.1), name
        assert np.abs(motion[1:3, 3]).max() < 0.005, name  # forward only (ego x)
        if dt > 0.005:
            assert 9.1 < motion[0, 3] / dt < 9.4, (name, motion[0, 3] / dt)
    front, dt = motions["CAM_FRONT"]
    assert 0.32 < front[0, 3] < 0.34 and 0.035 < dt < 0.036


def test_release_frames_project_as_the_published_extrinsics(release):
    root, keyframe, to_ego = release
    frames = open_frames(root)
    assert isinstance(frames, NuScenesFrames) and len(frames) == 12
    published = NuScenesKeyframe(keyframe)
    assert [f.name.split("__")[1] for f in frames] == published.cameras * 2
    raw = read_nuscenes_bin(keyframe / "LIDAR_TOP.pcd.bin")
    for frame, reference in zip([frames[i] for i in range(6)], published, strict=True):
        # The frame carries the camera's fixed extrinsic, the same for every keyframe of that camera.
        fixed = np.linalg.inv(to_ego[reference.name]) @ to_ego["LIDAR_TOP"]
        assert np.allclose(frame.T_cam_lidar.double().numpy(), fixed, atol=1e-6)
        # Its scan is brought to the image's instant: projected with the fixed extrinsic, it lands where the raw
        # scan does with the published extrinsic, which includes the car's motion between the two timestamps.
        uv, _, valid = lidar_to_pixels(frame.points[None], frame.K[None], frame.T_cam_lidar[None])
        uv_published, _, _ = lidar_to_pixels(raw[None], reference.K[None], reference.T_cam_lidar[None])
        inside = valid[0] & (uv_published[0] >= 0).all(-1) & (uv_published[0] < 1600).all(-1)
        assert int(inside.sum()) > 1000
        assert float((uv[0, inside] - uv_published[0, inside]).abs().max()) < 0.05, reference.name
    assert torch.equal(frames[6].T_cam_lidar, frames[0].T_cam_lidar)
    still = NuScenesFrames(root, cameras=["CAM_FRONT"], ego_motion=False)
    assert len(still) == 2 and torch.equal(still[0].points[:, :3], raw[:, :3])
    assert still.camera_frame == "CAM_FRONT" and frames.camera_frame == "camera"  # the calibration files' parent


def test_release_selection_and_errors(tmp_path):
    keyframe = require_shared_data() / "nuscenes_keyframe"
    root = tmp_path / "partial"
    write_release(root, keyframe, samples=3, missing_images=1)
    with pytest.warns(UserWarning, match="1 of 18 keyframe images left out"):
        frames = NuScenesFrames(root / "v1.0-mini")  # the tables' folder works as well as the data root
    assert len(frames) == 17 and frames.missing == 1
    backs = open_frames(root, ids=["CAM_BACK"])  # only the front camera's images are missing: no warning
    assert [f.name.split("__")[1] for f in backs] == ["CAM_BACK"] * 3 and backs.missing == 0
    assert len(open_frames(root, ids=["CAM_BACK", "scene-0061"])) == 3  # a release's ids also name scenes
    assert len(NuScenesFrames(root, cameras="CAM_BACK", scenes="scene-0061")) == 3  # one name, not its letters
    with pytest.raises(ValueError, match=r"no scene \['scene-0001'\]"):
        open_frames(root, ids=["scene-0001"])
    with pytest.raises(ValueError, match="sweeps are motion-compensated already"):
        open_frames(root, deskew=True)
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

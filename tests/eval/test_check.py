import pytest
import torch

from kcalib.data import Frame, SimulatorConfig, SyntheticFrames
from kcalib.eval import evaluate_check, format_check_table
from kcalib.geometry import invert_transform


@pytest.fixture(scope="module")
def frames():
    config = SimulatorConfig(image_size=(120, 400), focal=232.0, beams=48, azimuth_step_deg=0.25)
    scenes = SyntheticFrames(3, seed=42, config=config)  # every simulated scene has its own extrinsic
    return [scenes[i] for i in range(3)]


def one_rig(frames):
    """The frames re-expressed in a LiDAR frame that makes the first frame's extrinsic everyone's."""
    T = frames[0].T_cam_lidar
    rig = []
    for f in frames:
        to_rig = invert_transform(T) @ f.T_cam_lidar
        xyz = f.points[:, :3] @ to_rig[:3, :3].T + to_rig[:3, 3]
        rig.append(Frame(f.image, torch.cat([xyz, f.points[:, 3:]], 1), f.K, T, f.name))
    return rig


def test_check_names_a_rotation_moved_by_one_degree(frames):
    report = evaluate_check(one_rig(frames), axes=("ry", "rz"), bootstrap=50)
    assert report.truth_ok, report.truth_verdicts
    assert [(m.axis, m.offset) for m in report.moves] == [("ry", -1.0), ("ry", 1.0), ("rz", -1.0), ("rz", 1.0)]
    for move in report.moves:  # the correction undoes the move, within 0.2 deg
        assert move.named and move.worst_axis == move.axis and abs(move.peak + move.offset) < 0.2, move
    assert report.named_rate == 1.0 and report.to_dict()["moves"][0]["axis"] == "ry"
    table = format_check_table(report)
    assert "ok on every observable axis" in table and "named as the worst: 4 of 4" in table


def test_check_evaluation_takes_the_cameras_of_one_rig(frames):
    from kcalib.refine import camera_rig

    mounts, T_ref = camera_rig(frames)  # three extrinsics, one unknown: the first camera's
    report = evaluate_check(frames, axes=("rz",), bootstrap=20, mounts=mounts)
    assert all(m.named for m in report.moves), format_check_table(report)


def test_check_evaluation_checks_its_arguments(frames):
    with pytest.raises(ValueError, match="axes"):
        evaluate_check(frames, axes=("yaw",))
    with pytest.raises(ValueError, match="positive"):
        evaluate_check(frames, rot_deg=0.0)
    with pytest.raises(ValueError, match="empty"):
        evaluate_check([])
    assert not torch.equal(frames[0].T_cam_lidar, frames[1].T_cam_lidar)
    with pytest.raises(ValueError, match="share one calibration"):
        evaluate_check(frames)

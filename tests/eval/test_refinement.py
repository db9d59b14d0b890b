import pytest
import torch

from kcalib.data import Frame, SimulatorConfig, SyntheticFrames
from kcalib.eval import evaluate_rig, group_by_calibration

RIG = SimulatorConfig(image_size=(90, 300), focal=174.0, beams=32, azimuth_step_deg=0.3, mount_rot_deg=0.0,
                      lever_arm_m=0.0, focal_jitter=0.0)  # fmt: skip


def test_group_by_calibration_splits_rigs():
    a, b = SyntheticFrames(2, seed=1, config=RIG)[0], SyntheticFrames(2, seed=1, config=RIG)[1]
    other = Frame(a.image, a.points, a.K, a.T_cam_lidar @ torch.diag(torch.tensor([1.0, 1.0, 1.0, 1.0])), "same")
    moved = a.T_cam_lidar.clone()
    moved[0, 3] += 0.01
    c = Frame(a.image, a.points, a.K, moved, "moved")
    groups = group_by_calibration([a, b, other, c])
    assert [len(g) for g in groups] == [3, 1] and groups[1][0].name == "moved"


@pytest.mark.slow
def test_evaluate_rig_reports_errors_success_and_winners():
    frames = [SyntheticFrames(2, seed=10, config=RIG)[i] for i in range(2)]
    report = evaluate_rig(frames, samples=1, max_rot_deg=1.0, max_trans_m=0.05, single_frame=False)
    start, result = report.summary["initial"], report.summary["multi_frame"]
    assert 0.0 < start["mean_rotation_deg"] <= 1.0
    assert {"success_1deg_5cm", "never_worse", "z_m"} <= set(result) and 0.0 <= result["never_worse"] <= 1.0
    assert sum(report.summary["winners"].values()) == 1 and report.seconds_per_refinement > 0

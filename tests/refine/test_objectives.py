import torch

from kcalib.geometry import vec_to_transform
from kcalib.refine import edge_alignment, prepare_frame
from tests.refine.conftest import rotated


def test_edge_alignment_over_real_frames_prefers_the_truth_to_gross_errors(kitti):
    # One frame alone can prefer a wrong pose (000001 scores 8 deg of yaw above the truth); the veto in
    # calibrate_rig relies on the mean over frames against errors of several degrees, which this checks.
    prepared = [prepare_frame(f) for f in kitti]
    T = kitti[0].T_cam_lidar
    poses = torch.stack([T] + [rotated(T, axis, sign * 6.0) for axis in range(3) for sign in (-1, 1)])
    scores = torch.stack([edge_alignment(obj, poses) for obj in prepared]).mean(0)
    assert scores.shape == (7,)
    assert float(scores[0]) > float(scores[1:].max()), scores


def test_edge_alignment_batches_and_counts_only_the_points_in_view(kitti):
    frame = kitti[0]
    obj = prepare_frame(frame)
    T = frame.T_cam_lidar
    other = rotated(T, 1, 3.0)
    batch = edge_alignment(obj, torch.stack([T, other]))
    assert torch.allclose(batch, torch.stack([edge_alignment(obj, T), edge_alignment(obj, other)]))
    behind = vec_to_transform(torch.zeros(3), torch.tensor([0.0, 0.0, -500.0])) @ T  # every point behind the camera
    assert float(edge_alignment(obj, behind)) == 0.0
    # Half of the scan turned out of view: the mean is over the points still inside, not diluted by the others.
    half = vec_to_transform(torch.tensor([0.0, 0.6, 0.0]), torch.zeros(3)) @ T
    assert 0.05 < float(edge_alignment(obj, half)) < 1.0

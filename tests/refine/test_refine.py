import math

import pytest
import torch

from kcalib.data import Frame, SimulatorConfig, SyntheticFrames
from kcalib.geometry import pose_errors, vec_to_transform
from kcalib.refine import OBJECTIVES, prepare_frame, refine, score


@pytest.fixture(scope="module")
def frame():
    config = SimulatorConfig(image_size=(120, 400), focal=232.0, beams=48, azimuth_step_deg=0.25)
    return SyntheticFrames(1, seed=42, config=config)[0]


def perturbed(T, degrees, metres):
    r = torch.tensor([0.6, -0.5, 0.4]) * math.radians(degrees)
    t = torch.tensor([0.5, -0.6, 0.4]) * metres
    return vec_to_transform(r, t) @ T


def test_nmi_is_highest_at_the_truth_on_a_simulated_frame(frame):
    # Only NMI has this property on the textured simulated scenes: brick textures give Canny edges everywhere, so
    # the edge objectives score some 4-degree errors above the truth (measured; see the refinement report).
    obj = prepare_frame(frame)
    truth = float(score(obj, frame.T_cam_lidar, "nmi", 4.0))
    for degrees in (1.0, 2.0, 4.0):
        assert float(score(obj, perturbed(frame.T_cam_lidar, degrees, 0.0), "nmi", 4.0)) < truth


def test_nmi_peaks_at_the_truth_on_real_kitti_frames():
    from kcalib.data import KittiObjectFrames
    from tests.conftest import require_shared_data

    kitti = KittiObjectFrames(require_shared_data() / "kitti_object" / "training", ids=["000001", "000002", "000003"])
    objs = [prepare_frame(kitti[i]) for i in range(3)]
    T = objs[0].frame.T_cam_lidar

    def total(T_):
        with torch.no_grad():
            return float(torch.stack([score(o, T_, "nmi", 4.0) for o in objs]).mean())

    truth = total(T)
    for axis in range(3):
        for degrees in (-1.0, 1.0):
            r = torch.zeros(3)
            r[axis] = math.radians(degrees)
            assert total(vec_to_transform(r, torch.zeros(3)) @ T) < truth


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_scores_are_differentiable_wrt_the_pose(frame, objective):
    obj = prepare_frame(frame)
    r = torch.zeros(3, requires_grad=True)
    value = score(obj, vec_to_transform(r, torch.zeros(3)) @ perturbed(frame.T_cam_lidar, 1.0, 0.0), objective, 4.0)
    value.backward()
    assert torch.isfinite(r.grad).all() and r.grad.abs().sum() > 0


def test_refine_nmi_reduces_a_small_error(frame):
    T_init = perturbed(frame.T_cam_lidar, 1.5, 0.0)
    result = refine([frame], T_init, objective="nmi", scales=(8.0, 4.0), steps_per_scale=25, lr=2e-3, restarts=1)
    before = pose_errors(T_init[None], frame.T_cam_lidar[None])
    after = pose_errors(result.T_cam_lidar[None], frame.T_cam_lidar[None])
    assert float(after.angle) < 0.5 * float(before.angle)
    assert result.score > result.initial_score and len(result.history) == 2
    assert result.curvature.shape == (6,) and float(result.curvature[3:].min()) > 0  # a peak in every rotation axis
    assert result.restart_spread_deg >= 0.0 and result.seconds > 0


def test_refine_bad_inputs(frame):
    with pytest.raises(ValueError, match="objective"):
        refine([frame], frame.T_cam_lidar, objective="sift")
    with pytest.raises(ValueError, match="frames is empty"):
        refine([], frame.T_cam_lidar)
    with pytest.raises(ValueError, match="T_init"):
        refine([frame], torch.eye(4) * 2)
    with pytest.raises(ValueError, match="scales"):
        refine([frame], frame.T_cam_lidar, scales=(4.0, 0.0))
    with pytest.raises(ValueError, match="steps_per_scale"):
        refine([frame], frame.T_cam_lidar, steps_per_scale=0)
    xyz_only = Frame(frame.image, frame.points[:, :3], frame.K, frame.T_cam_lidar, name="no intensity")
    with pytest.raises(ValueError, match="needs LiDAR intensity.*'no intensity' have 3 columns"):
        refine([xyz_only], frame.T_cam_lidar, objective="nmi")


def test_calibrate_and_refine_starts_from_the_best_network_estimate(frame):
    from kcalib.refine import calibrate_and_refine

    class FixedModel:
        """Stands in for a network: returns a good estimate for frame 0 and a bad one for frame 1."""

        def __init__(self, outputs):
            self.outputs = iter(outputs)

        def calibrate(self, image, points, K, T_init):
            return next(self.outputs)

    good, bad = perturbed(frame.T_cam_lidar, 0.5, 0.0), perturbed(frame.T_cam_lidar, 6.0, 0.0)
    result = calibrate_and_refine(
        FixedModel([bad, good]), [frame, frame], frame.T_cam_lidar, steps_per_scale=3, scales=(4.0,)
    )
    assert float(pose_errors(result.T_cam_lidar[None], frame.T_cam_lidar[None]).angle) < 1.0


def test_per_frame_refinement_sharpens_each_network_estimate(frame):
    from kcalib.refine import PerFrameRefinement

    class OffModel:
        """Stands in for a network whose estimate is 1.5 degrees off the truth, on every batch item."""

        def calibrate(self, image, pts, K, T_init, lengths=None):
            return perturbed(frame.T_cam_lidar, 1.5, 0.0).expand(image.shape[0], 4, 4)

    n = frame.points.shape[0]
    pts = torch.zeros(2, n, 4)
    pts[0], pts[1, : n - 50] = frame.points, frame.points[: n - 50]
    pipeline = PerFrameRefinement(OffModel(), objective="nmi", scales=(8.0, 4.0), steps_per_scale=25, lr=2e-3)
    images, Ks = frame.image.expand(2, -1, -1, -1), frame.K.expand(2, 3, 3)
    T = pipeline.calibrate(images, pts, Ks, frame.T_cam_lidar.expand(2, 4, 4), lengths=torch.tensor([n, n - 50]))
    assert T.shape == (2, 4, 4)
    before = float(pose_errors(perturbed(frame.T_cam_lidar, 1.5, 0.0)[None], frame.T_cam_lidar[None]).angle)
    assert (pose_errors(T, frame.T_cam_lidar.expand(2, 4, 4)).angle < 0.5 * before).all()
    single = pipeline.calibrate(frame.image, frame.points, frame.K, frame.T_cam_lidar, lengths=torch.tensor(n))
    assert single.shape == (4, 4) and torch.allclose(single, T[0], atol=1e-5)
    alone = PerFrameRefinement(None, objective="nmi", scales=(8.0, 4.0), steps_per_scale=25, lr=2e-3)
    start = perturbed(frame.T_cam_lidar, 1.5, 0.0)
    expected = refine([frame], start, objective="nmi", scales=(8.0, 4.0), steps_per_scale=25, lr=2e-3).T_cam_lidar
    assert torch.allclose(alone.calibrate(frame.image, frame.points, frame.K, start), expected, atol=1e-6)
    with pytest.raises(TypeError, match="calibrate"):
        PerFrameRefinement(object())
    with pytest.raises(ValueError, match="objective"):
        PerFrameRefinement(OffModel(), objective="sift")


def test_nmi_is_zero_off_the_image_and_refine_keeps_a_better_start(frame):
    obj = prepare_frame(frame)
    r = torch.zeros(3, requires_grad=True)
    away = vec_to_transform(r, torch.tensor([1000.0, 0.0, 0.0]))  # every point far left of the image
    value = score(obj, away @ frame.T_cam_lidar, "nmi", 4.0)
    value.backward()
    assert value.item() == 1.0 and score(obj, frame.T_cam_lidar, "nmi", 4.0).item() > 1.0
    assert torch.equal(r.grad, torch.zeros(3))
    # Huge steps from the truth end worse than the start: the start is returned.
    result = refine([frame], frame.T_cam_lidar, objective="nmi", scales=(4.0,), steps_per_scale=3, lr=0.5)
    assert torch.allclose(result.T_cam_lidar, frame.T_cam_lidar) and result.score == result.initial_score

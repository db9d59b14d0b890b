import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig
from kcalib.data import CalibrationDataset, Frame, collate_calibration
from kcalib.geometry import reprojection_flow, transform_to_vec, vec_to_transform
from kcalib.losses import CalibLoss, depth_map_loss, flow_loss, point_cloud_loss, transformation_loss
from tests.conftest import kitti_T, scan_points

K = torch.tensor([[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def batch():
    frames = []
    for i in range(2):
        g = torch.Generator().manual_seed(i)
        pts = torch.cat([scan_points(4000, 1, g)[0], torch.rand(4000, 1, generator=g)], 1)
        frames.append(Frame(torch.rand(3, 60, 200, generator=g), pts, K, kitti_T(), name=str(i)))
    ds = CalibrationDataset(frames, max_rot_deg=5.0, max_trans_m=0.2, seed=3)
    return collate_calibration([ds[0], ds[1]])


def predictions(batch, fraction):
    """Predictions a fraction of the way from the identity correction to the true one."""
    r, t = transform_to_vec(batch["T_target"])
    return r * fraction, t * fraction


def test_transformation_loss_value():
    r = torch.tensor([[0.1, 0.0, 0.0]])
    t = torch.tensor([[0.0, 0.3, 0.4]])
    assert torch.isclose(transformation_loss(r, t, torch.zeros(1, 3), torch.zeros(1, 3), alpha=2.0), torch.tensor(0.7))


@pytest.mark.parametrize("term", ["transformation", "depth", "point_cloud"])
def test_each_term_decreases_toward_the_truth(batch, term):
    values = []
    for fraction in (0.0, 0.5, 0.9, 1.0):
        r, t = predictions(batch, fraction)
        values.append(float(CalibLoss()(r, t, batch)[term]))
    assert values[0] > values[1] > values[2] > values[3], values
    assert values[3] < 1e-6 * max(values[0], 1.0)


def test_functional_losses_match_calib_loss(batch):
    r, t = predictions(batch, 0.5)
    T_pred = vec_to_transform(r, t) @ batch["T_init"]
    args = (batch["points"], batch["K"], T_pred, batch["T_cam_lidar"], (60, 200), batch["lengths"])
    terms = CalibLoss()(r, t, batch)
    assert torch.allclose(depth_map_loss(*args), terms["depth"])
    assert torch.allclose(point_cloud_loss(*args), terms["point_cloud"])


@pytest.mark.parametrize("term", ["transformation", "depth", "point_cloud"])
def test_gradients_reach_the_heads_through_every_term(batch, term):
    model = CalibDNN(CalibDNNConfig(image_size=(60, 200), width=8, aggregation_pool=1, head_grid=(2, 3)))
    weights = {"transformation": (1.0, 0.0, 0.0), "depth": (0.0, 1.0, 0.0), "point_cloud": (0.0, 0.0, 1.0)}[term]
    criterion = CalibLoss(*weights)
    rvec, tvec = model(batch["image"], batch["depth_dense"])
    criterion(rvec, tvec, batch)["loss"].backward()
    for head in (model.rotation_head, model.translation_head):
        assert head.fc.weight.grad is not None and head.fc.weight.grad.abs().sum() > 0


def test_schedule_keeps_lambda_d_and_reduces_the_others():
    loss = CalibLoss(decay=0.5, floor=0.2)
    assert loss.weights == {"t": 4.0, "d": 1.0, "p": 40.0}
    loss.set_epoch(1)
    assert loss.weights == {"t": 2.0, "d": 1.0, "p": 20.0}
    loss.set_epoch(10)
    assert (
        loss.weights["t"] == pytest.approx(0.8) and loss.weights["d"] == 1.0 and loss.weights["p"] == pytest.approx(8.0)
    )
    with pytest.raises(ValueError, match="lambda_p"):
        CalibLoss(lambda_p=-1.0)


@pytest.mark.parametrize("weights", [(4.0, 1.0, 40.0), (4.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
def test_every_term_is_reported_whatever_the_weights(batch, weights):
    r, t = predictions(batch, 0.5)
    terms = CalibLoss(*weights)(r, t, batch)
    assert set(terms) == {"loss", "transformation", "depth", "point_cloud", "point_cloud_skipped", "flow"}
    assert float(terms["flow"]) == 0.0  # no flow outputs given
    assert float(terms["point_cloud_skipped"]) == 0.0


def test_flow_loss_is_the_end_point_error_against_the_true_flow(batch):
    depth, K_b, T = batch["depth_dense"], batch["K"].float(), batch["T_target"].float()
    truth, valid = reprojection_flow(depth, K_b, T)
    assert float(flow_loss(truth, depth, K_b, T)) < 1e-3
    shifted = truth + torch.tensor([3.0, 4.0]).view(1, 2, 1, 1)
    assert float(flow_loss(shifted, depth, K_b, T)) == pytest.approx(5.0, abs=1e-3)
    assert float(flow_loss(torch.zeros_like(truth), depth, K_b, T)) > 1.0  # the miscalibration moves pixels


def test_flow_refinement_terms_reach_the_decoder_heads_and_trunks(batch):
    config = CalibDNNConfig(image_size=(60, 200), width=8, fusion_stage=1, correlation_radius=2, aggregation_pool=1,
                            head_grid=(2, 3), flow_refinement=True)  # fmt: skip
    model = CalibDNN(config)
    outputs = model(batch["image"], batch["depth_dense"], batch["K"], return_all=True)
    terms = CalibLoss(lambda_d=0.0, lambda_p=0.0, lambda_f=0.5)(outputs["rvec"], outputs["tvec"], batch, outputs)
    assert float(terms["flow"].detach()) > 0
    r_gt, t_gt = transform_to_vec(batch["T_target"].float())
    final_only = transformation_loss(outputs["rvec"], outputs["tvec"], r_gt, t_gt)
    assert float(terms["transformation"]) > float(final_only)  # the heads' own term is added
    terms["loss"].backward()
    for module in (model.flow_decoder[-1], model.rotation_head.fc, model.translation_head.fc, model.depth.conv1,
                   model.rgb.conv1):  # fmt: skip
        assert module.weight.grad is not None and module.weight.grad.abs().sum() > 0

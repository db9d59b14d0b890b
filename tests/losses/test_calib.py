import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig
from kcalib.data import CalibrationDataset, Frame, collate_calibration
from kcalib.geometry import transform_to_vec, vec_to_transform
from kcalib.losses import CalibLoss, depth_map_loss, point_cloud_loss, transformation_loss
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
    assert set(terms) == {"loss", "transformation", "depth", "point_cloud", "point_cloud_skipped"}
    assert float(terms["point_cloud_skipped"]) == 0.0

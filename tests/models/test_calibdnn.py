import math

import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig
from kcalib.geometry import Camera, vec_to_transform
from kcalib.models import ResNet18Trunk
from tests.conftest import kitti_T, scan_points

SMALL = CalibDNNConfig(image_size=(64, 192), width=8, aggregation_pool=1, head_grid=(2, 3))
K = torch.tensor([[100.0, 0.0, 95.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])


def torchvision_like_state(width=64):
    """A state dict with torchvision resnet18's names and shapes, made by the test (no download)."""
    trunk = ResNet18Trunk(3, width)
    state = {k: torch.randn_like(v) if v.is_floating_point() else v for k, v in trunk.state_dict().items()}
    state["fc.weight"], state["fc.bias"] = torch.randn(1000, 8 * width), torch.randn(1000)
    return state


def test_backbone_weights_load_into_both_branches(tmp_path):
    state = torchvision_like_state()
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    model = CalibDNN(CalibDNNConfig(image_size=(64, 192)), backbone_weights=path)
    assert torch.equal(model.rgb.layer3[1].conv2.weight, state["layer3.1.conv2.weight"])
    assert torch.equal(model.depth.layer1[0].bn1.running_mean, state["layer1.0.bn1.running_mean"])
    assert torch.allclose(model.depth.conv1.weight, state["conv1.weight"].mean(1, keepdim=True))
    with pytest.raises(ValueError, match="width 8"):
        CalibDNN(SMALL).load_backbone_weights(state)
    with pytest.raises(FileNotFoundError, match="backbone weights not found"):
        CalibDNN(SMALL, backbone_weights=tmp_path / "none.pth")


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_forward_shapes(batch):
    model = CalibDNN(SMALL).eval()
    rvec, tvec = model(torch.rand(batch, 3, 64, 192), torch.rand(batch, 1, 64, 192) * 40)
    assert rvec.shape == tvec.shape == (batch, 3) and torch.isfinite(rvec).all() and torch.isfinite(tvec).all()


def test_paper_default_configuration():
    model = CalibDNN()
    assert model.config.image_size == (375, 1242) and model.config.width == 64 and model.config.dropout == 0.5
    assert 25e6 < model.num_parameters < 40e6
    assert isinstance(model.rotation_head.dropout, torch.nn.Dropout)


def test_forward_bad_inputs():
    model = CalibDNN(SMALL)
    with pytest.raises(ValueError, match="image must have shape"):
        model(torch.rand(1, 1, 64, 192), torch.rand(1, 1, 64, 192))
    with pytest.raises(ValueError, match="depth must have shape"):
        model(torch.rand(1, 3, 64, 192), torch.rand(1, 1, 32, 192))


def test_calibrate_batches_unbatched_and_restores_mode():
    model = CalibDNN(SMALL)
    model.train()
    pts = torch.cat([scan_points(800, 1)[0], torch.rand(800, 1)], 1)
    T = model.calibrate(torch.rand(3, 64, 192), pts, K, kitti_T())
    assert T.shape == (4, 4) and model.training and not T.requires_grad
    T_b = model.calibrate(
        torch.rand(2, 3, 64, 192), pts.expand(2, -1, -1), K.expand(2, 3, 3), kitti_T().expand(2, 4, 4)
    )
    assert T_b.shape == (2, 4, 4)
    assert model.calibrate(torch.rand(3, 64, 192), pts, K, kitti_T(), grad=True).requires_grad


def test_calibrate_prediction_matches_forward_on_prepared_inputs():
    torch.manual_seed(0)
    model = CalibDNN(SMALL).eval()
    pts = torch.cat([scan_points(800, 1)[0], torch.rand(800, 1)], 1)
    image = torch.rand(3, 64, 192)
    T_init = kitti_T()
    net_image, net_depth = model.prepare_inputs(image[None], pts[None], K[None], T_init[None])
    assert (net_depth > 0).sum() > 100
    with torch.no_grad():
        rvec, tvec = model(net_image, net_depth)
    assert torch.allclose(model.calibrate(image, pts, K, T_init), vec_to_transform(rvec, tvec)[0] @ T_init, atol=1e-6)


def test_calibrate_resizes_with_k():
    model = CalibDNN(SMALL).eval()
    pts = torch.cat([scan_points(800, 1)[0], torch.rand(800, 1)], 1)
    big_K = torch.tensor([[200.0, 0.0, 191.5], [0.0, 200.0, 63.5], [0.0, 0.0, 1.0]])
    small_img, small_depth = model.prepare_inputs(torch.rand(1, 3, 64, 192), pts[None], K[None], kitti_T()[None])
    big_img, big_depth = model.prepare_inputs(torch.rand(1, 3, 128, 384), pts[None], big_K[None], kitti_T()[None])
    assert big_img.shape == small_img.shape and torch.allclose(big_depth, small_depth)


def test_calibrate_takes_a_camera_and_draws_the_depth_through_its_lens():
    torch.manual_seed(0)
    model = CalibDNN(SMALL).eval()
    pts = torch.cat([scan_points(800, 1)[0], torch.rand(800, 1)], 1)
    big_K = torch.tensor([[200.0, 0.0, 191.5], [0.0, 200.0, 63.5], [0.0, 0.0, 1.0]])
    lens = Camera(big_K, torch.tensor([-0.3, 0.1, 0.0, 0.0]), image_size=(128, 384))
    image = torch.rand(3, 128, 384)
    _, through_lens = model.prepare_inputs(image[None], pts[None], lens, kitti_T()[None])
    _, expected = model.prepare_inputs(torch.rand(1, 3, 64, 192), pts[None], lens.resized((64, 192)), kitti_T()[None])
    _, pinhole = model.prepare_inputs(image[None], pts[None], big_K[None], kitti_T()[None])
    assert torch.equal(through_lens, expected) and not torch.equal(through_lens, pinhole)
    T = model.calibrate(image, pts, lens, kitti_T())
    assert T.shape == (4, 4) and not torch.allclose(T, model.calibrate(image, pts, big_K, kitti_T()))


def test_calibrate_bad_inputs():
    model = CalibDNN(SMALL)
    pts = scan_points(100, 1)[0]
    with pytest.raises(ValueError, match="T_init"):
        model.calibrate(torch.rand(3, 64, 192), pts, K, torch.eye(4) * 2)
    with pytest.raises(ValueError, match="K"):
        model.calibrate(torch.rand(3, 64, 192), pts, torch.eye(4), kitti_T())
    with pytest.raises(ValueError, match="image must have shape"):
        model.calibrate(torch.rand(64, 192), pts, K, kitti_T())


def test_save_load_roundtrip(tmp_path):
    model = CalibDNN(SMALL)
    for p in model.parameters():
        p.data.normal_()
    path = tmp_path / "m.pt"
    model.save(path)
    with pytest.raises(FileExistsError):
        model.save(path)
    loaded = CalibDNN.load(path)
    assert loaded.config == model.config
    x, d = torch.rand(2, 3, 64, 192), torch.rand(2, 1, 64, 192) * 30
    model.eval(), loaded.eval()
    assert all(torch.equal(a, b) for a, b in zip(model(x, d), loaded(x, d), strict=True))
    torch.save({"format": "other"}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="not a CalibDNN checkpoint"):
        CalibDNN.load(tmp_path / "bad.pt")


def test_gradients_reach_both_branches():
    model = CalibDNN(SMALL)
    rvec, tvec = model(torch.rand(2, 3, 64, 192), torch.rand(2, 1, 64, 192) * 30)
    (rvec.square().sum() + tvec.square().sum()).backward()
    assert model.rgb.conv1.weight.grad.abs().sum() > 0 and model.depth.conv1.weight.grad.abs().sum() > 0
    assert math.isfinite(float(model.translation_head.fc.weight.grad.abs().sum()))


@pytest.mark.parametrize("fusion_stage", [0, 1, 2, 3, 4])
def test_fusion_stage_shapes_and_backbone_loading(fusion_stage):
    config = CalibDNNConfig(image_size=(64, 192), fusion_stage=fusion_stage, aggregation_pool=1, head_grid=(2, 3))
    model = CalibDNN(config)
    assert len(model.joint) == 4 - fusion_stage and not hasattr(model.rgb, f"layer{fusion_stage + 1}")
    state = torchvision_like_state()
    model.load_backbone_weights(state)  # the separate stages take ImageNet weights; the shared ones keep He init
    assert torch.equal(model.depth.bn1.running_mean, state["bn1.running_mean"])
    if fusion_stage >= 1:
        assert torch.equal(model.rgb.layer1[1].conv2.weight, state["layer1.1.conv2.weight"])
    rvec, tvec = model.eval()(torch.rand(2, 3, 64, 192), torch.rand(2, 1, 64, 192) * 40)
    assert rvec.shape == tvec.shape == (2, 3)
    with pytest.raises(ValueError, match="fusion_stage"):
        CalibDNNConfig(fusion_stage=5)


@pytest.mark.parametrize("fusion_stage", [1, 4])
def test_correlation_fusion(fusion_stage):
    config = CalibDNNConfig(
        image_size=(64, 192),
        width=8,
        fusion_stage=fusion_stage,
        correlation_radius=2,
        aggregation_pool=1,
        head_grid=(2, 3),
    )
    model = CalibDNN(config)
    first = model.joint[0][0] if fusion_stage < 4 else model.aggregate[0]
    assert first.conv1.in_channels == 2 * model.rgb.out_channels + 25
    rvec, tvec = model(torch.rand(2, 3, 64, 192), torch.rand(2, 1, 64, 192) * 30)
    (rvec.square().sum() + tvec.square().sum()).backward()
    assert model.rgb.conv1.weight.grad.abs().sum() > 0 and model.depth.conv1.weight.grad.abs().sum() > 0
    assert CalibDNN.from_checkpoint(model.checkpoint()).config.correlation_radius == 2
    with pytest.raises(ValueError, match="correlation_radius"):
        CalibDNNConfig(correlation_radius=-1)


def test_edge_alignment_volume_joins_the_fused_features():
    config = CalibDNNConfig(
        image_size=(64, 192), width=8, fusion_stage=1, edge_alignment_radius=3, aggregation_pool=1, head_grid=(2, 3)
    )
    model = CalibDNN(config)
    assert model.joint[0][0].conv1.in_channels == 2 * model.rgb.out_channels + 14
    rvec, tvec = model(torch.rand(2, 3, 64, 192), 5.0 + 30.0 * torch.rand(2, 1, 64, 192))
    assert rvec.shape == tvec.shape == (2, 3)
    assert CalibDNN.from_checkpoint(model.checkpoint()).config.edge_alignment_radius == 3
    with pytest.raises(ValueError, match="edge_alignment_radius"):
        CalibDNNConfig(edge_alignment_radius=-2)


def test_old_configurations_load_and_removed_options_are_named():
    from kcalib.models import load_default_model

    old = {**SMALL.__dict__, "depth_encoding": "linear", "near_depth": 2.0, "densify_mode": "max", "extra": {}}
    assert CalibDNNConfig.from_dict(old) == SMALL  # what checkpoints before 0.1.0 hold
    with pytest.raises(ValueError, match="removed option densify_mode"):
        CalibDNNConfig.from_dict({**SMALL.__dict__, "densify_mode": "min"})
    assert load_default_model().config.fit == "resize"  # the shipped checkpoints name the removed options

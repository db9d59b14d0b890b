import pytest
import torch

from kcalib.geometry import pose_from_flow, project_points, reprojection_flow, transform_points, vec_to_transform
from kcalib.geometry.camera import backproject_depth

K = torch.tensor([[[120.0, 0.0, 31.5], [0.0, 120.0, 11.5], [0.0, 0.0, 1.0]]])


def random_depth(batch=2, h=24, w=64, seed=0, holes=True):
    generator = torch.Generator().manual_seed(seed)
    depth = 3.0 + 30.0 * torch.rand(batch, 1, h, w, generator=generator)
    if holes:
        depth[torch.rand(depth.shape, generator=generator) < 0.4] = 0.0
    return depth


def motions(dtype=torch.float32):
    rvec = torch.tensor([[0.08, -0.12, 0.1], [0.0, 0.02, -0.05]], dtype=dtype)
    tvec = torch.tensor([[0.2, -0.1, 0.25], [-0.05, 0.15, -0.2]], dtype=dtype)
    return vec_to_transform(rvec, tvec)


def test_reprojection_flow_matches_projecting_the_moved_points():
    depth, T = random_depth(), motions()
    flow, valid = reprojection_flow(depth, K.expand(2, 3, 3), T)
    points, lengths = backproject_depth(depth, K.expand(2, 3, 3))
    for b in range(2):
        moved = transform_points(T[b : b + 1], points[b : b + 1, : lengths[b]])
        uv = project_points(moved, K)[0][0]
        rows, cols = (depth[b, 0] > 0).nonzero(as_tuple=True)  # row-major, as backproject_depth packs them
        expected = uv - torch.stack([cols, rows], dim=-1).float()
        assert torch.allclose(flow[b, :, rows, cols].T, expected, atol=1e-3)
    assert torch.equal(valid, depth > 0)
    assert flow[~valid.expand(-1, 2, -1, -1)].abs().max() == 0


def test_reprojection_flow_of_the_identity_is_zero_and_points_behind_are_invalid():
    depth = random_depth()
    flow, valid = reprojection_flow(depth, K.expand(2, 3, 3), torch.eye(4).expand(2, 4, 4))
    assert flow.abs().max() < 1e-4
    back = torch.eye(4).repeat(2, 1, 1)
    back[:, 2, 3] = -100.0  # every point moves behind the camera
    _, valid = reprojection_flow(depth, K.expand(2, 3, 3), back)
    assert not valid.any()


@pytest.mark.parametrize("stride", [1, 2])
def test_pose_from_flow_recovers_the_motion(stride):
    depth, T = random_depth(), motions()
    flow, valid = reprojection_flow(depth, K.expand(2, 3, 3), T)
    estimate = pose_from_flow(depth, K.expand(2, 3, 3), flow, valid.float(), stride=stride)
    assert torch.allclose(estimate, T, atol=1e-3)  # 4 Gauss-Newton steps: ~0.3 mm


def test_pose_from_flow_ignores_pixels_of_zero_weight():
    depth, T = random_depth(), motions()
    flow, valid = reprojection_flow(depth, K.expand(2, 3, 3), T)
    weight = valid.float()
    flow[:, :, :8] += 25.0  # corrupt the top third ...
    weight[:, :, :8] = 0.0  # ... and give it no weight
    assert torch.allclose(pose_from_flow(depth, K.expand(2, 3, 3), flow, weight), T, atol=1e-3)
    assert not torch.allclose(pose_from_flow(depth, K.expand(2, 3, 3), flow, valid.float()), T, atol=1e-2)


def test_pose_from_flow_gradcheck():
    depth = random_depth(batch=1, h=6, w=8, holes=False).double()
    Kd = torch.tensor([[[20.0, 0.0, 3.5], [0.0, 20.0, 2.5], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    flow = torch.randn(1, 2, 6, 8, dtype=torch.float64, requires_grad=True)
    weight = torch.rand(1, 1, 6, 8, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f, w: pose_from_flow(depth, Kd, f, w, iterations=2), (flow, weight))


def test_flow_functions_name_bad_arguments():
    depth = random_depth()
    with pytest.raises(ValueError, match="depth"):
        reprojection_flow(depth[:, 0], K.expand(2, 3, 3), motions())
    with pytest.raises(ValueError, match="flow"):
        pose_from_flow(depth, K.expand(2, 3, 3), torch.zeros(2, 3, 24, 64), torch.ones_like(depth))
    with pytest.raises(ValueError, match="weight"):
        pose_from_flow(depth, K.expand(2, 3, 3), torch.zeros(2, 2, 24, 64), torch.ones(2, 1, 24, 63))
    with pytest.raises(ValueError, match="stride"):
        pose_from_flow(depth, K.expand(2, 3, 3), torch.zeros(2, 2, 24, 64), torch.ones_like(depth), stride=0)

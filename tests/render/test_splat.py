import math

import pytest
import torch

from kcalib.geometry import Camera, vec_to_transform
from kcalib.render import SoftSplatRasterizer, depth_map, soft_depth_map
from tests.conftest import kitti_T, scan_points

K_TINY = torch.tensor([[8.0, 0.0, 3.5], [0.0, 8.0, 2.5], [0.0, 0.0, 1.0]], dtype=torch.float64)


def tiny_cloud():
    """Six points at distinct sub-pixel positions of a 6x8 image, two of them sharing pixels."""
    return torch.tensor(
        [
            [
                [0.1, 0.05, 2.0],
                [-0.3, 0.2, 3.0],
                [0.33, -0.21, 4.0],
                [0.12, 0.07, 2.6],
                [-0.05, -0.1, 1.5],
                [0.4, 0.3, 5.0],
            ]
        ],
        dtype=torch.float64,
    )


@pytest.mark.parametrize("stencil", [2, 4])
def test_soft_depth_gradcheck_points(stencil):
    pts = tiny_cloud().requires_grad_()

    def fn(p):
        return soft_depth_map(
            p, K_TINY[None], torch.eye(4, dtype=torch.float64)[None], (6, 8), sigma=0.4, tau=0.5, stencil=stencil
        )

    assert torch.autograd.gradcheck(fn, (pts,), atol=1e-6)


def test_soft_depth_gradcheck_pose_through_a_lens():
    pts = tiny_cloud()
    lenses = [
        Camera(K_TINY, torch.tensor([-0.2, 0.05, 0.01, -0.01, 0.02], dtype=torch.float64)),
        Camera(K_TINY, torch.tensor([0.05, -0.02, 0.01, 0.0], dtype=torch.float64), "fisheye"),
    ]
    params = torch.tensor([0.02, -0.03, 0.01, 0.05, -0.02, 0.1], dtype=torch.float64, requires_grad=True)
    for lens in lenses:

        def fn(x, lens=lens):
            return soft_depth_map(pts, lens, vec_to_transform(x[:3], x[3:])[None], (6, 8), sigma=0.3, tau=0.3)

        assert torch.autograd.gradcheck(fn, (params,), atol=1e-6)
        # the lens moves the splats: not the pinhole picture
        assert not torch.allclose(
            fn(params)[0], soft_depth_map(pts, K_TINY[None], torch.eye(4)[None].double(), (6, 8), sigma=0.3, tau=0.3)[0]
        )


def test_soft_depth_gradcheck_pose():
    pts = tiny_cloud()
    params = torch.tensor([0.02, -0.03, 0.01, 0.05, -0.02, 0.1], dtype=torch.float64, requires_grad=True)

    def fn(x):
        T = vec_to_transform(x[:3], x[3:])[None]
        return soft_depth_map(pts, K_TINY[None], T, (6, 8), sigma=0.3, tau=0.3)

    assert torch.autograd.gradcheck(fn, (params,), atol=1e-6)


def test_soft_depth_gradients_nonzero_wrt_pose_and_points(gen):
    pts = scan_points(2000, 1, gen).requires_grad_()
    K = torch.tensor([[[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]]])
    rvec = torch.zeros(1, 3, requires_grad=True)
    T = vec_to_transform(rvec, torch.zeros(1, 3)) @ kitti_T()[None]
    depth, alpha = soft_depth_map(pts, K, T, (60, 200))
    target = depth.detach() * 1.05
    ((depth - target) ** 2).mean().backward()
    assert rvec.grad.abs().sum() > 0 and pts.grad.abs().sum() > 0
    assert torch.isfinite(rvec.grad).all() and torch.isfinite(pts.grad).all()


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_soft_depth_approaches_hard_zbuffer(batch, gen):
    pts = scan_points(3000, batch, gen, torch.float64)
    K = torch.tensor([[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]], dtype=torch.float64).expand(batch, 3, 3)
    T = kitti_T(torch.float64).expand(batch, 4, 4)
    hard = depth_map(pts, K, T, (60, 200))
    errors = []
    for sigma, tau in ((0.3, 0.5), (0.03, 0.05), (1e-9, 1e-3)):
        soft, alpha = soft_depth_map(pts, K, T, (60, 200), sigma=sigma, tau=tau)
        assert soft.shape == alpha.shape == (batch, 1, 60, 200)
        errors.append(float((soft - hard).abs().mean()))
    assert errors[0] > errors[1] > errors[2], errors
    soft, alpha = soft_depth_map(pts, K, T, (60, 200), sigma=1e-9, tau=1e-3)
    occupied = hard > 0
    # Near the limit: covered pixels hold the nearest depth, empty ones stay empty (two points within a few
    # millimetres of depth in one pixel may still blend, hence the tolerance).
    assert torch.allclose(soft[occupied], hard[occupied], atol=1e-2)
    assert float(alpha[~occupied].max()) < 1e-6 and float(alpha[occupied].min()) > 1 - 1e-5


def test_soft_depth_uncovered_is_zero_and_shapes():
    pts = torch.tensor([[0.0, 0.0, 5.0]])
    K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]])
    depth, alpha = soft_depth_map(pts, K, torch.eye(4), (3, 5))
    assert depth.shape == alpha.shape == (1, 3, 5)
    assert depth[0, 0, 0] == 0.0 and 0.5 < float(alpha[0, 1, 2]) < 1.0
    assert math.isclose(float(depth[0, 1, 2] / alpha[0, 1, 2]), 5.0, rel_tol=1e-6)


def test_soft_depth_lengths_and_module(gen):
    pts = scan_points(300, 2, gen)
    K = torch.tensor([[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]]).expand(2, 3, 3)
    T = kitti_T().expand(2, 4, 4)
    raster = SoftSplatRasterizer((60, 200))
    full, _ = raster(pts, K, T)
    padded = pts.clone()
    padded[1, 100:] = float("inf")
    part, _ = raster(padded, K, T, lengths=torch.tensor([300, 100]))
    ref, _ = raster(pts[1:, :100], K[1:], T[1:])
    assert torch.allclose(part[1:], ref) and torch.allclose(part[:1], full[:1])
    assert "sigma=0.25" in repr(raster)


def test_soft_depth_memory_is_per_tap(gen):
    # 120k points at 1242x375 must not allocate N x H x W (that would be 223 GB).
    pts = scan_points(120_000, 1, gen)
    K = torch.tensor([[[721.5, 0.0, 609.5], [0.0, 721.5, 172.8], [0.0, 0.0, 1.0]]])
    depth, _ = soft_depth_map(pts, K, kitti_T()[None], (375, 1242))
    assert depth.shape == (1, 1, 375, 1242)


def test_soft_depth_bad_inputs():
    pts = torch.tensor([[0.0, 0.0, 5.0]])
    K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="sigma"):
        soft_depth_map(pts, K, torch.eye(4), (3, 5), sigma=0.0)
    with pytest.raises(ValueError, match="tau"):
        soft_depth_map(pts, K, torch.eye(4), (3, 5), tau=float("nan"))
    with pytest.raises(ValueError, match="stencil"):
        soft_depth_map(pts, K, torch.eye(4), (3, 5), stencil=3)
    with pytest.raises(ValueError, match="non-finite"):
        soft_depth_map(torch.tensor([[0.0, float("nan"), 5.0]]), K, torch.eye(4), (3, 5))

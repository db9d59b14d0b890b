import math

import cv2
import numpy as np
import pytest
import torch
from kornia.geometry.linalg import transform_points as kornia_transform_points

from kcalib.geometry import (
    Camera,
    backproject_depth,
    lidar_to_pixels,
    project_points,
    transform_points,
    vec_to_transform,
)
from tests.conftest import kitti_K, kitti_T, scan_points


def random_T(batch, gen, dtype=torch.float64):
    r = torch.randn(batch, 3, generator=gen, dtype=dtype) * 0.3
    return vec_to_transform(r, torch.randn(batch, 3, generator=gen, dtype=dtype))


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_transform_points_matches_kornia(batch, gen):
    T = random_T(batch, gen)
    pts = torch.randn(batch, 50, 3, generator=gen, dtype=torch.float64)
    out = transform_points(T, pts)
    assert out.shape == (batch, 50, 3)
    assert torch.allclose(out, kornia_transform_points(T, pts), atol=1e-12)


def test_transform_points_ignores_intensity(gen):
    T = random_T(1, gen)
    pts = torch.randn(1, 10, 4, generator=gen, dtype=torch.float64)
    assert torch.allclose(transform_points(T, pts), transform_points(T, pts[..., :3]))


def test_transform_points_gradcheck(gen):
    T = random_T(2, gen)
    pts = torch.randn(2, 5, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    t = T[:, :3, 3].clone().requires_grad_()

    def fn(pts, t):
        full = T.clone()
        full[:, :3, 3] = t
        return transform_points(full, pts)

    assert torch.autograd.gradcheck(fn, (pts, t))


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_project_points_matches_opencv(batch, gen):
    K = kitti_K(torch.float64).expand(batch, 3, 3).clone()
    pts = torch.randn(batch, 40, 3, generator=gen, dtype=torch.float64)
    pts[..., 2] = pts[..., 2].abs() * 10 + 1.0
    uv, z, valid = project_points(pts, K)
    assert uv.shape == (batch, 40, 2) and z.shape == (batch, 40) and valid.all()
    for b in range(batch):
        ref, _ = cv2.projectPoints(pts[b].numpy(), np.zeros(3), np.zeros(3), K[b].numpy(), None)
        np.testing.assert_allclose(uv[b].numpy(), ref[:, 0], atol=1e-8)


def test_project_points_masks_points_behind_camera():
    K = kitti_K()[None]
    pts = torch.tensor([[[1.0, 1.0, 5.0], [1.0, 1.0, -5.0], [0.0, 0.0, 0.0], [0.5, 0.5, 1e-4]]])
    uv, z, valid = project_points(pts, K)
    assert valid.tolist() == [[True, False, False, False]]
    assert torch.isfinite(uv[0, 0]).all() and torch.isnan(uv[0, 1:]).all()
    assert torch.equal(z, pts[..., 2])


def test_project_points_gradient_finite_behind_camera():
    K = kitti_K(torch.float64)[None]
    pts = torch.tensor([[[1.0, 1.0, 5.0], [1.0, 1.0, -5.0], [1.0, 1.0, 0.0]]], dtype=torch.float64, requires_grad=True)
    uv, _, valid = project_points(pts, K)
    uv[valid].sum().backward()
    assert torch.isfinite(pts.grad).all()
    assert pts.grad[0, 1:].abs().sum() == 0


def test_project_points_gradcheck(gen):
    K = kitti_K(torch.float64)[None]
    pts = torch.tensor([[[1.0, -1.0, 5.0], [2.0, 0.5, 10.0]]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: project_points(p, K)[0], (pts,))


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_lidar_to_pixels_equals_transform_then_project(batch, gen):
    pts = scan_points(300, batch, gen, torch.float64)
    T = kitti_T(torch.float64) @ random_T(batch, gen)
    T[:, :3, 3] *= 0.1
    K = kitti_K(torch.float64).expand(batch, 3, 3)
    uv_a, z_a, valid_a = lidar_to_pixels(pts, K, T)
    uv_b, z_b, valid_b = project_points(transform_points(T, pts), K)
    assert torch.equal(valid_a, valid_b)
    assert torch.allclose(z_a, z_b, atol=1e-10)
    assert torch.allclose(uv_a[valid_a], uv_b[valid_b], atol=1e-8)


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_backproject_depth_inverts_projection(batch, gen):
    K = torch.tensor([[50.0, 0.0, 15.5], [0.0, 40.0, 10.0], [0.0, 0.0, 1.0]], dtype=torch.float64).expand(batch, 3, 3)
    depth = torch.rand(batch, 1, 20, 32, generator=gen, dtype=torch.float64) * 10 + 1
    depth[torch.rand(depth.shape, generator=gen) < 0.7] = 0.0
    points, lengths = backproject_depth(depth, K)
    assert lengths.tolist() == (depth > 0).flatten(1).sum(1).tolist()
    assert points.shape == (batch, int(lengths.max()), 3)
    uv, z, valid = project_points(points, K)
    for b in range(batch):
        n = int(lengths[b])
        rows, cols = (depth[b, 0] > 0).nonzero(as_tuple=True)
        # Row-major order, pixel centres on integers: projecting back gives exactly the pixel indices.
        assert torch.allclose(uv[b, :n, 0], cols.double(), atol=1e-9)
        assert torch.allclose(uv[b, :n, 1], rows.double(), atol=1e-9)
        assert torch.allclose(z[b, :n], depth[b, 0, rows, cols])
        assert (points[b, n:] == 0).all()


def test_backproject_depth_gradcheck():
    K = torch.tensor([[[5.0, 0.0, 1.0], [0.0, 5.0, 1.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    hole = torch.tensor([[[[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]]], dtype=torch.float64)
    values = torch.tensor([[[[1.0, 5.0, 2.0], [5.0, 3.0, 5.0]]]], dtype=torch.float64, requires_grad=True)
    # Perturb only the valid pixels (the holes stay 0), so the set of back-projected points stays fixed.
    assert torch.autograd.gradcheck(lambda d: backproject_depth(d * hole, K)[0], (values,))


def test_bad_inputs():
    K = kitti_K()[None]
    with pytest.raises(ValueError, match="pts_cam"):
        project_points(torch.zeros(1, 5, 2), K)
    with pytest.raises(ValueError, match="K must have shape"):
        project_points(torch.zeros(1, 5, 3), torch.eye(4)[None])
    singular = K.clone()
    singular[0, 0, 0] = 0.0
    with pytest.raises(ValueError, match="focal"):
        project_points(torch.zeros(1, 5, 3), singular)
    rank_deficient = torch.tensor([[[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    with pytest.raises(ValueError, match="singular"):
        project_points(torch.zeros(1, 5, 3), rank_deficient)
    with pytest.raises(ValueError, match="batch size"):
        project_points(torch.zeros(2, 5, 3), K)
    with pytest.raises(ValueError, match="T must have shape"):
        transform_points(torch.eye(3)[None], torch.zeros(1, 5, 3))
    with pytest.raises(TypeError, match="pts"):
        transform_points(torch.eye(4)[None], torch.zeros(1, 5, 3, dtype=torch.int32))
    with pytest.raises(ValueError, match="depth must have shape"):
        backproject_depth(torch.zeros(1, 2, 4, 4), K)
    with pytest.raises(ValueError, match="non-finite"):
        backproject_depth(torch.full((1, 1, 4, 4), float("nan")), K)


# Coefficients of real lenses: a wide automotive camera (OpenCV's rational model), a fisheye (KB4).
RADTAN = [-0.28, 0.09, 1.2e-3, -8e-4, -0.012, 0.05, -0.02, 0.004, 1e-3, -5e-4, 8e-4, 2e-4, 0.002, -0.001]
FISHEYE = [0.02, -0.01, 0.004, -0.001]


def _lens_points(gen, n=400, spread=0.6):
    z = torch.rand(n, generator=gen, dtype=torch.float64) * 18 + 2
    xy = (torch.rand(n, 2, generator=gen, dtype=torch.float64) * 2 - 1) * spread * z[:, None]
    return torch.cat([xy, z[:, None]], dim=1)


def _K(dtype=torch.float64):
    return torch.tensor([[1400.0, 0.0, 959.5], [0.0, 1380.0, 599.5], [0.0, 0.0, 1.0]], dtype=dtype)


# The real lens of the issue (k1 k2 p1 p2) and a 5-coefficient set with a strong k3, on a 1920x1200 camera.
ISSUE_LENSES = [[-0.12, 0.16, 7e-4, 1.4e-3], [-0.12, 0.16, 7e-4, 1.4e-3, 0.43]]


@pytest.mark.parametrize("D", ISSUE_LENSES)
def test_real_lens_projection_matches_opencv_to_1e4_px_over_a_1920x1200_image(D):
    K = _K()
    camera = Camera(K, torch.tensor(D, dtype=torch.float64), image_size=(1200, 1920))
    # rays through a 97 x 61 grid over the whole image (corners included), 3 to 40 m away
    u, v = torch.meshgrid(torch.linspace(0, 1919, 97), torch.linspace(0, 1199, 61), indexing="xy")
    xy = camera.undistort(torch.stack([u, v], -1).reshape(1, -1, 2).double())[0]
    z = torch.linspace(3.0, 40.0, xy.shape[0], dtype=torch.float64)
    pts = torch.cat([xy * z[:, None], z[:, None]], 1)
    expected, _ = cv2.projectPoints(pts.numpy(), np.zeros(3), np.zeros(3), K.numpy(), np.array(D))
    uv, _, valid = project_points(pts[None], camera)
    assert valid.all() and np.abs(uv[0].numpy() - expected[:, 0]).max() < 1e-4
    # In float32 (what frames carry) rounding alone reaches ~1e-4 px at u ~ 1900 px (float32 spacing 1.2e-4 there).
    uv32, _, _ = project_points(pts[None].float(), camera.to(torch.float32))
    assert np.abs(uv32[0].double().numpy() - expected[:, 0]).max() < 5e-4


@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_radtan_projection_matches_opencv(n, gen):
    pts = _lens_points(gen)
    D = torch.tensor(RADTAN[:n], dtype=torch.float64)
    uv, z, valid = project_points(pts[None], Camera(_K(), D, "plumb_bob"))
    expected, _ = cv2.projectPoints(pts.numpy(), np.zeros(3), np.zeros(3), _K().numpy(), D.numpy())
    assert valid.all()
    assert np.abs(uv[0].numpy() - expected[:, 0]).max() < 1e-6


def test_fisheye_projection_matches_opencv(gen):
    pts = _lens_points(gen, spread=1.5)  # up to 56 deg off axis
    D = torch.tensor(FISHEYE, dtype=torch.float64)
    K = torch.tensor([[600.0, 0.0, 639.5], [0.0, 600.0, 479.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    uv, _, valid = project_points(pts[None], Camera(K, D, "equidistant"))
    expected, _ = cv2.fisheye.projectPoints(pts.numpy()[:, None], np.zeros(3), np.zeros(3), K.numpy(), D.numpy())
    assert valid.all()
    assert np.abs(uv[0].numpy() - expected[:, 0]).max() < 1e-6


def test_lens_fold_is_found_and_points_beyond_it_are_invalid():
    camera = Camera(_K(), torch.tensor([-0.4, 0.0, 0.0, 0.0], dtype=torch.float64))
    # r (1 + k1 r^2) stops rising where 1 + 3 k1 r^2 = 0
    assert float(camera.max_radius) == pytest.approx(1 / math.sqrt(1.2), abs=5e-3)
    pts = torch.tensor([[[0.5, 0.0, 1.0], [1.5, 0.0, 1.0], [0.0, 0.0, -1.0]]], dtype=torch.float64)
    uv, _, valid = project_points(pts, camera)
    assert valid.tolist() == [[True, False, False]] and torch.isnan(uv[0, 1:]).all()
    assert math.isinf(float(Camera(_K(), torch.tensor([0.0, 0.0, 0.0, 0.0])).max_radius))
    assert not Camera(_K(), torch.zeros(5, dtype=torch.float64)).is_distorted  # all-zero coefficients: pinhole


def test_lidar_to_pixels_with_a_lens_equals_transform_then_project_and_has_gradients(gen):
    pts = _lens_points(gen, n=30)[None].clone()
    T = vec_to_transform(torch.tensor([[0.01, -0.02, 0.03]], dtype=torch.float64), torch.full((1, 3), 0.05).double())
    camera = Camera(_K(), torch.tensor(RADTAN[:8], dtype=torch.float64))
    uv, z, valid = lidar_to_pixels(pts, camera, T)
    uv_ref, z_ref, _ = project_points(transform_points(T, pts), camera)
    assert valid.all() and torch.allclose(uv, uv_ref) and torch.allclose(z, z_ref)
    pinhole = lidar_to_pixels(pts, Camera(_K()), T)[0]
    assert torch.equal(pinhole, lidar_to_pixels(pts, _K()[None], T)[0])  # no distortion: today's fast path
    for lens in (camera, Camera(_K(), torch.tensor(FISHEYE, dtype=torch.float64), "fisheye")):
        small = pts[:, :5].clone().requires_grad_(True)
        torch.autograd.gradcheck(lambda p, lens=lens: lidar_to_pixels(p, lens, T)[0], (small,))


def test_camera_checks_its_arguments():
    with pytest.raises(ValueError, match="model must be one of"):
        Camera(_K(), torch.zeros(4), "omnidirectional")
    with pytest.raises(ValueError, match="fisheye camera must hold 4 coefficients"):
        Camera(_K(), torch.ones(5), "fisheye")
    with pytest.raises(ValueError, match="radtan camera must hold 4 or 5 or 8 or 12 or 14"):
        Camera(_K(), torch.ones(6))
    camera = Camera(_K(), torch.tensor(RADTAN[:5]), image_size=(1200, 1920))
    half = camera.resized((600, 960))
    assert half.image_size == (600, 960) and float(half.K[0, 0]) == 700.0
    assert torch.equal(half.distortion, camera.distortion)


@pytest.mark.parametrize(("model", "D"), [("radtan", RADTAN[:8]), ("fisheye", FISHEYE)])
def test_undistort_inverts_distort(model, D, gen):
    camera = Camera(_K(), torch.tensor(D, dtype=torch.float64), model)
    xy = (torch.rand(1, 200, 2, generator=gen, dtype=torch.float64) * 2 - 1) * 0.6
    assert torch.allclose(camera.undistort(camera.batched(1).distort(xy)), xy, atol=1e-9)

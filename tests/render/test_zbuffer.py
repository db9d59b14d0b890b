import numpy as np
import pytest
import torch

from kcalib.geometry import Camera, project_points, transform_points, vec_to_transform
from kcalib.render import densify_depth, depth_map, window_max, window_min
from tests.conftest import kitti_K, kitti_T, scan_points

H, W = 60, 200
K_SMALL = torch.tensor([[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]])


def brute_force_depth(pts, K, T, hw):
    """Independent reference: a Python loop over the points, pixel = round-half-up of (u, v)."""
    h, w = hw
    out = np.zeros((h, w))
    p = transform_points(T[None].double(), pts[None].double())
    uv, z, valid = project_points(p, K[None].double())
    for (u, v), depth, ok in zip(uv[0].tolist(), z[0].tolist(), valid[0].tolist(), strict=True):
        if not ok:
            continue
        col, row = int(np.floor(u + 0.5)), int(np.floor(v + 0.5))
        if 0 <= col < w and 0 <= row < h and (out[row, col] == 0 or depth < out[row, col]):
            out[row, col] = depth
    return out


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_depth_map_matches_brute_force(batch, gen):
    pts = scan_points(3000, batch, gen)
    T = kitti_T().expand(batch, 4, 4)
    K = K_SMALL.expand(batch, 3, 3)
    out = depth_map(pts, K, T, (H, W))
    assert out.shape == (batch, 1, H, W)
    for b in range(batch):
        ref = brute_force_depth(pts[b], K[b], T[b], (H, W))
        assert (ref > 0).sum() > 100
        np.testing.assert_allclose(out[b, 0].numpy(), ref, rtol=1e-5)


def test_depth_map_through_a_lens_matches_opencv_projection(gen):
    import cv2

    pts = scan_points(3000, 1, gen)[0].double()
    T = kitti_T().double().reshape(4, 4)
    D = np.array([-0.3, 0.1, 0.002, -0.001, -0.02])
    camera = Camera(K_SMALL.double(), torch.from_numpy(D), image_size=(H, W))
    out = depth_map(pts, camera, T, (H, W))[0].numpy()
    cam = transform_points(T[None], pts[None])[0].numpy()
    # OpenCV folds points beyond the lens' fold (here 56 deg off axis) back into the image; kcalib drops them.
    radius = np.hypot(cam[:, 0], cam[:, 1]) / np.maximum(cam[:, 2], 1e-9)
    front = (cam[:, 2] > 1e-3) & (radius < float(camera.max_radius))
    uv, _ = cv2.projectPoints(cam[front], np.zeros(3), np.zeros(3), K_SMALL.double().numpy(), D)
    ref = np.zeros((H, W))
    for (u, v), depth in zip(uv[:, 0], cam[front, 2], strict=True):
        col, row = int(np.floor(u + 0.5)), int(np.floor(v + 0.5))
        if 0 <= col < W and 0 <= row < H and (ref[row, col] == 0 or depth < ref[row, col]):
            ref[row, col] = depth
    assert (ref > 0).sum() > 100
    assert (out != ref).sum() <= 2  # points within 1e-9 px of a pixel border may round apart
    assert not np.array_equal(out, depth_map(pts, K_SMALL.double(), T, (H, W))[0].numpy())


def test_depth_map_unbatched_and_float64(gen):
    pts = scan_points(500, 1, gen, torch.float64)[0]
    out = depth_map(pts, K_SMALL.double(), kitti_T(torch.float64), (H, W))
    assert out.shape == (1, H, W) and out.dtype == torch.float64
    np.testing.assert_allclose(
        out[0].numpy(), brute_force_depth(pts, K_SMALL.double(), kitti_T(torch.float64), (H, W)), rtol=1e-9
    )


def test_depth_map_nearest_point_wins():
    K = torch.tensor([[10.0, 0.0, 1.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]])
    pts = torch.tensor([[0.0, 0.0, 7.0], [0.0, 0.0, 2.0], [0.0, 0.0, 4.0], [0.0, 0.0, -1.0]])
    out = depth_map(pts, K, torch.eye(4), (3, 3))
    assert out[0, 1, 1] == 2.0 and (out > 0).sum() == 1


def test_depth_map_pixel_convention_edges():
    K = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    # u = -0.5 belongs to pixel 0, u = 1.49 to pixel 1, u = 2.5 is outside a 3-pixel-wide image.
    pts = torch.tensor([[-0.5, 0.0, 1.0], [1.49 * 2, 0.0, 2.0], [2.5 * 3, 0.0, 3.0]])
    out = depth_map(pts, K, torch.eye(4), (1, 3))
    assert out.tolist() == [[[1.0, 2.0, 0.0]]]


def test_depth_map_lengths_ignore_padding(gen):
    pts = scan_points(400, 2, gen)
    lengths = torch.tensor([400, 150])
    padded = pts.clone()
    padded[1, 150:] = float("nan")  # padding may hold anything; it must not be drawn nor rejected
    out = depth_map(padded, K_SMALL.expand(2, 3, 3), kitti_T().expand(2, 4, 4), (H, W), lengths=lengths)
    ref = depth_map(pts[1:, :150], K_SMALL[None], kitti_T()[None], (H, W))
    assert torch.equal(out[1:], ref)
    assert torch.equal(out[:1], depth_map(pts[:1], K_SMALL[None], kitti_T()[None], (H, W)))


def test_depth_map_kitti_size_and_intensity(gen):
    pts = torch.cat([scan_points(5000, 1, gen), torch.rand(1, 5000, 1, generator=gen)], dim=-1)
    out = depth_map(pts, kitti_K()[None], kitti_T()[None], (375, 1242))
    assert out.shape == (1, 1, 375, 1242) and (out > 0).sum() > 500 and out.max() <= 40.0 + 1


def test_depth_map_bad_inputs(gen):
    pts = scan_points(10, 1, gen)
    K, T = K_SMALL[None], kitti_T()[None]
    nan_pts = pts.clone()
    nan_pts[0, 3, 1] = float("nan")
    with pytest.raises(ValueError, match="pts holds 1 non-finite"):
        depth_map(nan_pts, K, T, (H, W))
    with pytest.raises(ValueError, match="pts must have shape"):
        depth_map(pts[..., :2], K, T, (H, W))
    with pytest.raises(ValueError, match="no points"):
        depth_map(pts[:, :0], K, T, (H, W))
    with pytest.raises(ValueError, match="T_cam_lidar.*rotations"):
        depth_map(pts, K, T * torch.tensor([2.0, 1.0, 1.0, 1.0])[:, None], (H, W))
    with pytest.raises(ValueError, match="K must have batch size 1"):
        depth_map(pts, K.expand(2, 3, 3), T, (H, W))
    with pytest.raises(ValueError, match="image_size"):
        depth_map(pts, K, T, (0, W))
    with pytest.raises(TypeError, match="image_size"):
        depth_map(pts, K, T, 5)
    with pytest.raises(ValueError, match="lengths must lie"):
        depth_map(pts, K, T, (H, W), lengths=torch.tensor([11]))
    with pytest.raises(TypeError, match="lengths must hold integers"):
        depth_map(pts, K, T, (H, W), lengths=torch.tensor([1.0]))


def test_densify_max_and_min():
    d = torch.zeros(1, 1, 5, 5)
    d[0, 0, 2, 2] = 10.0  # far background point
    d[0, 0, 2, 3] = 2.0  # near foreground point
    dense_max = densify_depth(d, 3, "max")
    dense_min = densify_depth(d, 3, "min")
    assert dense_max[0, 0, 2, 3] == 10.0  # max-pool: the background wins at the occlusion edge
    assert dense_min[0, 0, 2, 2] == 2.0  # min-pool: the nearest valid depth wins
    assert dense_max[0, 0, 0, 0] == 0.0 and dense_min[0, 0, 0, 0] == 0.0
    assert (dense_max > 0).sum() == (dense_min > 0).sum() == 12
    assert torch.equal(densify_depth(d, 1), d)


def test_densify_bad_inputs():
    with pytest.raises(ValueError, match="kernel_size"):
        densify_depth(torch.zeros(1, 1, 4, 4), 4)
    with pytest.raises(ValueError, match="mode"):
        densify_depth(torch.zeros(1, 1, 4, 4), 3, "mean")
    with pytest.raises(ValueError, match="depth must have shape"):
        densify_depth(torch.zeros(4, 4), 3)


def test_depth_map_under_miscalibration_moves_points(gen):
    pts = scan_points(3000, 1, gen)
    T = kitti_T()[None]
    T_rand = vec_to_transform(torch.tensor([[0.0, 0.05, 0.0]]), torch.zeros(1, 3))
    a = depth_map(pts, K_SMALL[None], T, (H, W))
    b = depth_map(pts, K_SMALL[None], T_rand @ T, (H, W))
    assert not torch.equal(a, b) and abs(int((a > 0).sum()) - int((b > 0).sum())) < 0.5 * int((a > 0).sum())


@pytest.mark.parametrize("kernel_size", [1, 3, 5, (1, 7), (3, 1), 9])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_window_max_and_min_match_max_pool(kernel_size, dtype, gen):
    x = torch.rand(2, 3, 11, 17, generator=gen, dtype=dtype)
    x[x < 0.7] = float("inf")  # empty pixels of a z-buffer
    k = (kernel_size, kernel_size) if isinstance(kernel_size, int) else kernel_size
    padding = (k[0] // 2, k[1] // 2)
    assert torch.equal(window_min(x, kernel_size), -torch.nn.functional.max_pool2d(-x, k, 1, padding))
    y = torch.randn(2, 3, 11, 17, generator=gen, dtype=dtype)
    assert torch.equal(window_max(y, kernel_size), torch.nn.functional.max_pool2d(y, k, 1, padding))


def test_window_max_takes_any_leading_shape_and_windows_wider_than_the_image():
    x = torch.tensor([[0.0, 2.0, 1.0], [5.0, 0.0, 0.0]])
    assert torch.equal(window_max(x, 7), torch.full((2, 3), 5.0))
    assert torch.equal(window_max(x, (1, 3)), torch.tensor([[2.0, 2.0, 2.0], [5.0, 5.0, 0.0]]))


def test_window_max_gradient(gen):
    x = torch.rand(1, 1, 5, 6, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: window_max(t, 3), (x,))


def test_window_max_names_bad_arguments():
    with pytest.raises(ValueError, match="kernel_size"):
        window_max(torch.zeros(4, 4), 4)
    with pytest.raises(ValueError, match="kernel_size"):
        window_min(torch.zeros(4, 4), (3, 3, 3))
    with pytest.raises(ValueError, match="x must be a floating tensor"):
        window_max(torch.zeros(4, 4, dtype=torch.long), 3)
    with pytest.raises(ValueError, match="x must be a floating tensor"):
        window_max(torch.zeros(4), 3)

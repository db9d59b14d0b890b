import math
from pathlib import Path

import pytest
import torch

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def kitti_K(dtype=torch.float32):
    return torch.tensor([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]], dtype=dtype)


def kitti_T(dtype=torch.float32):
    """A KITTI-like T_cam_lidar: Velodyne x forward / y left / z up -> camera x right / y down / z forward."""
    return torch.tensor(
        [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27], [0.0, 0.0, 0.0, 1.0]], dtype=dtype
    )


def random_rotation_vectors(n, generator, dtype=torch.float64):
    """Random axis-angle vectors including zero, tiny and near-pi angles."""
    axis = torch.randn(n, 3, generator=generator, dtype=dtype)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    angle = torch.rand(n, 1, generator=generator, dtype=dtype) * math.pi
    angle[0] = 0.0
    angle[1] = 1e-7
    angle[2] = math.pi - 1e-6
    angle[3] = math.pi - 1e-3
    return axis * angle


def scan_points(n=2000, batch=1, generator=None, dtype=torch.float32):
    """A small 360-degree LiDAR-like cloud (ranges 2-40 m), shape (B, N, 3), in the Velodyne frame."""
    g = generator or torch.Generator().manual_seed(0)
    azimuth = torch.rand(batch, n, generator=g, dtype=dtype) * 2 * math.pi
    rng = 2.0 + torch.rand(batch, n, generator=g, dtype=dtype) * 38.0
    height = torch.rand(batch, n, generator=g, dtype=dtype) * 4.0 - 1.7
    return torch.stack([rng * torch.cos(azimuth), rng * torch.sin(azimuth), height], dim=-1)


@pytest.fixture
def gen():
    return torch.Generator().manual_seed(1234)


def require_shared_data():
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real KITTI sample data not found at {SHARED_DATA} (only present in the project checkout)")
    return SHARED_DATA


def edge_distance(frame, T):
    """Mean distance (px) from LiDAR range-jump pixels to the nearest Canny edge of the image: lower = aligned."""
    import numpy as np
    from scipy.ndimage import distance_transform_edt
    from skimage import feature

    from kcalib.render import depth_map

    edges = feature.canny(frame.image.mean(0).numpy(), sigma=1.5)
    dist = distance_transform_edt(~edges)
    depth = depth_map(frame.points, frame.K, T, frame.image_size)[0].numpy()
    valid = depth > 0
    jump = np.zeros_like(valid)
    jump[:, 1:] = valid[:, 1:] & valid[:, :-1] & (np.abs(depth[:, 1:] - depth[:, :-1]) > 1.0)
    return float(dist[jump].mean())

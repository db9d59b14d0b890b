import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from kcalib.geometry import raise_elevation, surface_incidence


def _spherical(p):
    xyz = p[..., :3].double()
    return xyz.norm(dim=-1), torch.atan2(xyz[..., 1], xyz[..., 0]), torch.atan2(xyz[..., 2], xyz[..., :2].norm(dim=-1))


def test_raise_elevation_adds_the_angle_and_keeps_range_azimuth_and_the_other_columns():
    g = torch.Generator().manual_seed(0)
    points = torch.cat([torch.randn(2, 500, 3, generator=g) * 20, torch.rand(2, 500, 2, generator=g)], -1)
    raised = raise_elevation(points, 0.3)
    assert raised.shape == points.shape and raised.dtype == points.dtype
    (r0, a0, e0), (r1, a1, e1) = _spherical(points), _spherical(raised)
    torch.testing.assert_close(r1, r0, atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(a1, a0, atol=1e-5, rtol=0)
    torch.testing.assert_close(e1 - e0, torch.full_like(e0, math.radians(0.3)), atol=2e-5, rtol=0)
    assert torch.equal(raised[..., 3:], points[..., 3:])
    torch.testing.assert_close(raise_elevation(raised, -0.3), points, atol=1e-4, rtol=1e-5)


def test_raise_elevation_is_a_rotation_about_each_points_horizontal_normal():
    # Reference: scipy rotates each point about the horizontal axis perpendicular to its azimuth.
    g = torch.Generator().manual_seed(1)
    points = torch.randn(200, 3, generator=g, dtype=torch.float64) * 10
    degrees = -0.7
    azimuth = torch.atan2(points[:, 1], points[:, 0])
    axes = torch.stack([azimuth.sin(), -azimuth.cos(), torch.zeros_like(azimuth)], 1).numpy()  # horizontal x up
    expected = Rotation.from_rotvec(axes * math.radians(degrees)).apply(points.numpy())
    torch.testing.assert_close(raise_elevation(points, degrees), torch.from_numpy(expected), atol=1e-9, rtol=0)


def test_raise_elevation_leaves_points_on_the_vertical_axis_and_is_differentiable():
    on_axis = torch.tensor([[0.0, 0.0, 4.0], [0.0, 0.0, -2.0]])
    assert torch.equal(raise_elevation(on_axis, 5.0), on_axis)
    points = torch.tensor([[5.0, 1.0, 0.5], [-3.0, 2.0, -1.0]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: raise_elevation(p, 0.4), (points,))


def test_raise_elevation_names_what_is_wrong():
    with pytest.raises(TypeError, match="points"):
        raise_elevation(torch.zeros(3, 3, dtype=torch.int64), 0.2)
    with pytest.raises(ValueError, match="at least 3 columns"):
        raise_elevation(torch.zeros(3, 2), 0.2)
    with pytest.raises(ValueError, match="degrees must be finite"):
        raise_elevation(torch.zeros(3, 3), math.nan)


def test_surface_incidence_is_one_on_a_sphere_about_the_sensor_and_zero_along_a_ray():
    g = torch.Generator().manual_seed(2)
    directions = torch.randn(3000, 3, generator=g)
    sphere = directions / directions.norm(dim=1, keepdim=True) * 8.0  # every normal along its ray
    cos = surface_incidence(sphere)
    assert cos.shape == (3000,) and cos.dtype == torch.float32
    assert float(cos.min()) > 0.99
    # A plane that holds the sensor (z = 0 about the origin): every ray lies in it, every normal is across it.
    plane = torch.cat([torch.rand(2000, 2, generator=g) * 20 - 10, torch.zeros(2000, 1)], 1)
    assert float(surface_incidence(plane).max()) < 1e-3


def test_surface_incidence_matches_the_angle_of_a_tilted_plane_and_ignores_extra_columns():
    # Reference: a wall 10 m ahead turned by 30 deg about the vertical; near its middle the ray is about the x axis.
    g = torch.Generator().manual_seed(3)
    uv = torch.rand(4000, 2, generator=g) * 0.6 - 0.3
    normal = torch.tensor([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    along = torch.tensor([-normal[1], normal[0], 0.0])
    wall = torch.tensor([10.0, 0.0, 0.0]) + uv[:, :1] * along + uv[:, 1:] * torch.tensor([0.0, 0.0, 1.0])
    with_intensity = torch.cat([wall, torch.rand(4000, 1, generator=g)], 1)
    cos = surface_incidence(with_intensity)
    ray = wall / wall.norm(dim=1, keepdim=True)
    torch.testing.assert_close(cos, (ray @ normal).abs(), atol=1e-4, rtol=0)
    turned = wall @ torch.from_numpy(Rotation.from_euler("z", 40, degrees=True).as_matrix()).float().T
    torch.testing.assert_close(surface_incidence(turned), cos, atol=1e-4, rtol=0)  # the scene turned about the sensor


def test_surface_incidence_argument_errors_and_tiny_clouds():
    assert torch.equal(surface_incidence(torch.ones(5, 3)), torch.zeros(5))  # fewer points than a plane fit needs
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\+\)"):
        surface_incidence(torch.ones(10, 2))
    with pytest.raises(ValueError, match="neighbours must be >= 3"):
        surface_incidence(torch.ones(10, 3), neighbours=2)
    with pytest.raises(TypeError, match="points must be a floating-point tensor"):
        surface_incidence(torch.ones(10, 3, dtype=torch.long))

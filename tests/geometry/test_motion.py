import math

import pytest
import torch
from kornia.geometry.liegroup import Se3

from kcalib.geometry import deskew_points, rigid_twist, sweep_time_offsets


def _measured_while_moving(P, twist, period, counter_clockwise=True):
    """Where a LiDAR moving with body twist ``twist`` (pose ``exp(t * twist)`` in the frame of the reference instant
    t = 0) measures the static points ``P``: when its beam, turning at 2 pi / period from azimuth 0 at t = 0, sweeps
    over them (solved per point by fixed-point iteration)."""
    omega = 2 * math.pi / period * (1 if counter_clockwise else -1)
    t = torch.zeros(len(P), dtype=torch.float64)
    for _ in range(50):
        pose = Se3.exp(-t[:, None] * twist).matrix().detach()
        seen = (pose[:, :3, :3] @ P[:, :, None])[:, :, 0] + pose[:, :3, 3]
        t = torch.atan2(seen[:, 1], seen[:, 0]) / omega
    return seen, t


def test_deskew_brings_a_moving_sweep_to_the_reference_instant():
    generator = torch.Generator().manual_seed(0)
    azimuth = (torch.rand(500, generator=generator, dtype=torch.float64) - 0.5) * math.radians(340)
    distance = 3 + 40 * torch.rand(500, generator=generator, dtype=torch.float64)
    height = torch.rand(500, generator=generator, dtype=torch.float64) * 4 - 2
    P = torch.stack([distance * azimuth.cos(), distance * azimuth.sin(), height], 1)
    twist = torch.tensor([15.0, 0.3, -0.1, 0.01, -0.02, 0.4], dtype=torch.float64)  # 15 m/s, turning left
    for ccw in (True, False):
        seen, t = _measured_while_moving(P, twist, 0.1, ccw)
        assert float((seen - P).norm(dim=1).max()) > 0.5  # the distortion is large ...
        offsets = sweep_time_offsets(seen, 0.1, counter_clockwise=ccw)
        torch.testing.assert_close(offsets, t, atol=1e-9, rtol=0)
        fixed = deskew_points(seen, twist[:3], twist[3:], offsets)
        assert float((fixed - P).norm(dim=1).max()) < 1e-6  # ... and removed
        wrong_way = deskew_points(seen, twist[:3], twist[3:], -offsets)
        assert float((wrong_way - P).norm(dim=1).max()) > 1.0  # the direction of rotation matters


def test_sweep_offsets_and_intensity():
    pts = torch.tensor([[10.0, 0.0, 0.0, 0.1], [0.0, 10.0, 1.0, 0.2], [-10.0, -1e-3, 0.0, 0.3]])
    # ahead, left, just right of the seam behind (measured first counter-clockwise, last clockwise)
    offsets = sweep_time_offsets(pts, period_s=0.2, counter_clockwise=True)
    torch.testing.assert_close(offsets, torch.tensor([0.0, 0.05, -0.1 + 1e-4 * 0.2 / (2 * math.pi)]), atol=1e-6, rtol=0)
    torch.testing.assert_close(sweep_time_offsets(pts)[:2], torch.tensor([0.0, -0.025]))  # clockwise by default
    # A reference azimuth of 90 degrees (the beam faces left when the camera fires) moves the left point to 0.
    assert abs(float(sweep_time_offsets(pts, reference_azimuth=math.pi / 2)[1])) < 1e-7
    moved = deskew_points(pts, torch.tensor([5.0, 0.0, 0.0]), torch.zeros(3), offsets)
    torch.testing.assert_close(moved[:, 3], pts[:, 3])  # intensity is kept
    torch.testing.assert_close(moved[1, :3], torch.tensor([0.25, 10.0, 1.0]))


def test_rigid_twist_matches_finite_differences_of_the_poses():
    T_b_a = Se3.exp(torch.tensor([[0.8, -0.3, 0.8, 0.02, -0.01, 0.3]], dtype=torch.float64)).matrix()[0].detach()
    v_a, w_a = (
        torch.tensor([12.0, 0.5, -0.2], dtype=torch.float64),
        torch.tensor([0.05, -0.1, 0.6], dtype=torch.float64),
    )
    v_b, w_b = rigid_twist(v_a, w_a, T_b_a)
    dt = 1e-6
    step_a = Se3.exp(dt * torch.cat([v_a, w_a])[None]).matrix()[0].detach()
    step_b = T_b_a @ step_a @ torch.linalg.inv(T_b_a)  # b's motion over dt, in b's frame
    numeric = Se3.from_matrix(step_b[None]).log()[0].detach() / dt
    torch.testing.assert_close(torch.cat([v_b, w_b]), numeric, atol=1e-4, rtol=1e-6)


def test_deskew_gradcheck_and_input_checks():
    pts = torch.tensor([[5.0, -2.0, 0.5], [3.0, 4.0, -1.0]], dtype=torch.float64, requires_grad=True)
    v = torch.tensor([8.0, 0.1, 0.0], dtype=torch.float64, requires_grad=True)
    w = torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64, requires_grad=True)
    offsets = torch.tensor([-0.01, 0.02], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda p, v, w: deskew_points(p, v, w, offsets), (pts, v, w))
    with pytest.raises(ValueError, match=r"points must be \(N, 3\+\)"):
        sweep_time_offsets(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="period_s must be > 0"):
        sweep_time_offsets(torch.zeros(4, 3), period_s=0.0)
    with pytest.raises(ValueError, match=r"velocity must be \(3,\)"):
        deskew_points(torch.zeros(2, 3), torch.zeros(2), torch.zeros(3), torch.zeros(2))
    with pytest.raises(ValueError, match=r"time_offsets must be \(2,\)"):
        deskew_points(torch.zeros(2, 3), torch.zeros(3), torch.zeros(3), torch.zeros(3))
    with pytest.raises(TypeError, match="angular_velocity must be a torch.Tensor"):
        rigid_twist(torch.zeros(3), [0.0, 0.0, 1.0], torch.eye(4))


@pytest.mark.parametrize("turn_rate", [0.0, 1e-9, 0.3, 40.0])
def test_deskew_matches_one_se3_exponential_per_point(turn_rate):
    generator = torch.Generator().manual_seed(1)
    pts = torch.randn(300, 4, generator=generator, dtype=torch.float64) * 20
    v = torch.tensor([11.0, -0.4, 0.2], dtype=torch.float64)
    w = torch.tensor([0.2, -0.1, 1.0], dtype=torch.float64)
    w = w / w.norm() * turn_rate
    dt = (torch.rand(300, generator=generator, dtype=torch.float64) - 0.5) * 0.1
    reference = Se3.exp(dt[:, None] * torch.cat([v, w])).matrix().detach()
    expected = (reference[:, :3, :3] @ pts[:, :3, None])[:, :, 0] + reference[:, :3, 3]
    torch.testing.assert_close(deskew_points(pts, v, w, dt)[:, :3], expected, atol=1e-9, rtol=1e-9)
    single = deskew_points(pts.float(), v.float(), w.float(), dt.float())
    assert single.dtype == torch.float32 and float((single[:, :3].double() - expected).abs().max()) < 1e-4

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kcalib.geometry import geodesic_error, pose_errors, vec_to_transform
from tests.conftest import random_rotation_vectors


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_geodesic_error_is_the_angle(batch, gen):
    r = random_rotation_vectors(max(batch, 4), gen)[:batch]
    R = vec_to_transform(r, torch.zeros_like(r))[:, :3, :3]
    eye = torch.eye(3, dtype=torch.float64).expand(batch, 3, 3)
    err = geodesic_error(R, eye)
    assert err.shape == (batch,)
    assert torch.allclose(err, torch.rad2deg(r.norm(dim=-1)), atol=1e-6)


def test_geodesic_error_matches_scipy_and_frobenius_log(gen):
    r1, r2 = random_rotation_vectors(32, gen), random_rotation_vectors(32, gen).flip(0)
    R1 = vec_to_transform(r1, torch.zeros_like(r1))[:, :3, :3]
    R2 = vec_to_transform(r2, torch.zeros_like(r2))[:, :3, :3]
    ref = (Rotation.from_matrix(R1.numpy()).inv() * Rotation.from_matrix(R2.numpy())).magnitude()
    np.testing.assert_allclose(geodesic_error(R1, R2).numpy(), np.degrees(ref), atol=1e-6)
    # The paper's definition, (1/sqrt 2) ||log(R1^T R2)||_F, via scipy's matrix log on a few well-conditioned pairs.
    from scipy.linalg import logm

    for i in range(4, 10):
        log = logm(R1[i].numpy().T @ R2[i].numpy()).real
        assert abs(np.degrees(np.linalg.norm(log) / math.sqrt(2)) - float(geodesic_error(R1[i], R2[i]))) < 1e-5


def test_geodesic_error_gradient_finite_at_zero():
    r = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    R = vec_to_transform(r, torch.zeros(1, 3, dtype=torch.float64))[:, :3, :3]
    geodesic_error(R, torch.eye(3, dtype=torch.float64)[None]).sum().backward()
    assert torch.isfinite(r.grad).all()


def test_geodesic_error_gradcheck():
    r = torch.tensor([[0.2, -0.1, 0.4]], dtype=torch.float64, requires_grad=True)

    def fn(r):
        return geodesic_error(
            vec_to_transform(r, torch.zeros_like(r))[:, :3, :3], torch.eye(3, dtype=torch.float64)[None]
        )

    assert torch.autograd.gradcheck(fn, (r,))


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_pose_errors_against_scipy(batch, gen):
    r = torch.randn(batch, 3, generator=gen, dtype=torch.float64) * 0.2
    t = torch.randn(batch, 3, generator=gen, dtype=torch.float64)
    T_pred = vec_to_transform(r, t)
    T_gt = vec_to_transform(
        torch.randn(batch, 3, generator=gen, dtype=torch.float64) * 0.2, torch.zeros(batch, 3, dtype=torch.float64)
    )
    e = pose_errors(T_pred, T_gt)
    R_err = T_pred[:, :3, :3].transpose(1, 2) @ T_gt[:, :3, :3]
    ref = np.abs(Rotation.from_matrix(R_err.numpy()).as_euler("xyz", degrees=True))
    np.testing.assert_allclose(torch.stack([e.roll, e.pitch, e.yaw], -1).numpy(), ref, atol=1e-6)
    np.testing.assert_allclose(torch.stack([e.x, e.y, e.z], -1).numpy(), (t - T_gt[:, :3, 3]).abs().numpy())
    assert torch.allclose(e.translation, (t - T_gt[:, :3, 3]).norm(dim=-1))
    assert torch.allclose(e.angle, geodesic_error(T_pred[:, :3, :3], T_gt[:, :3, :3]))
    assert all(f.shape == (batch,) for f in e)


def test_pose_errors_single_axis():
    T = vec_to_transform(torch.tensor([0.0, math.radians(3.0), 0.0]), torch.tensor([0.0, 0.0, -0.2]))
    e = pose_errors(T, torch.eye(4))
    assert abs(float(e.pitch) - 3.0) < 1e-4 and float(e.roll) < 1e-4 and float(e.yaw) < 1e-4
    assert abs(float(e.z) - 0.2) < 1e-6 and float(e.x) == 0.0


def test_bad_inputs():
    with pytest.raises(ValueError, match="R_pred"):
        geodesic_error(torch.eye(4), torch.eye(3))
    with pytest.raises(ValueError, match="R_gt"):
        geodesic_error(torch.eye(3), 2 * torch.eye(3))
    with pytest.raises(ValueError, match="T_gt"):
        pose_errors(torch.eye(4), torch.eye(3))

import math

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kcalib.geometry import (
    extrinsic_change,
    invert_transform,
    random_miscalibration,
    transform_to_vec,
    vec_to_transform,
)
from tests.conftest import random_rotation_vectors


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_vec_to_transform_shapes(batch, gen):
    r = torch.randn(batch, 3, generator=gen)
    t = torch.randn(batch, 3, generator=gen)
    T = vec_to_transform(r, t)
    assert T.shape == (batch, 4, 4)
    assert torch.equal(T[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(batch, 4))
    assert torch.equal(T[:, :3, 3], t)


def test_vec_to_transform_unbatched_and_leading_dims(gen):
    assert vec_to_transform(torch.zeros(3), torch.zeros(3)).shape == (4, 4)
    assert vec_to_transform(torch.zeros(2, 3, 3), torch.zeros(2, 3, 3)).shape == (2, 3, 4, 4)


def test_vec_to_transform_matches_opencv_and_scipy(gen):
    r = random_rotation_vectors(64, gen)
    R = vec_to_transform(r, torch.zeros_like(r))[:, :3, :3].numpy()
    for i in range(len(r)):
        R_cv, _ = cv2.Rodrigues(r[i].numpy())
        np.testing.assert_allclose(R[i], R_cv, atol=1e-9)
    np.testing.assert_allclose(R, Rotation.from_rotvec(r.numpy()).as_matrix(), atol=1e-9)


def test_transform_to_vec_roundtrip_and_reference(gen):
    r = random_rotation_vectors(64, gen)
    t = torch.randn(64, 3, generator=gen, dtype=torch.float64)
    r2, t2 = transform_to_vec(vec_to_transform(r, t))
    assert torch.allclose(t2, t)
    # Away from pi the vector is unique; at pi the axis sign is ambiguous, so compare the rotations there.
    ref = torch.from_numpy(Rotation.from_matrix(vec_to_transform(r, t)[:, :3, :3].numpy()).as_rotvec())
    far = r.norm(dim=-1) < math.pi - 1e-2
    assert torch.allclose(r2[far], r[far], atol=1e-9)
    assert torch.allclose(r2[far], ref[far], atol=1e-9)
    R_back = vec_to_transform(r2, t2)[:, :3, :3]
    assert torch.allclose(R_back, vec_to_transform(r, t)[:, :3, :3], atol=1e-5)
    for i in range(len(r)):
        r_cv, _ = cv2.Rodrigues(vec_to_transform(r, t)[i, :3, :3].numpy())
        assert np.allclose(cv2.Rodrigues(r_cv)[0], vec_to_transform(r2[i], t2[i])[:3, :3].numpy(), atol=1e-5), (
            f"rotation {i} differs from OpenCV's"
        )


def test_vec_to_transform_gradcheck(gen):
    r = (torch.randn(2, 3, generator=gen, dtype=torch.float64) * 0.5).requires_grad_()
    t = torch.randn(2, 3, generator=gen, dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(vec_to_transform, (r, t))


def test_transform_to_vec_gradcheck(gen):
    T = vec_to_transform(torch.tensor([[0.3, -0.2, 0.1]], dtype=torch.float64), torch.ones(1, 3, dtype=torch.float64))
    R = T[:, :3, :3].clone().requires_grad_()

    def fn(R):
        full = torch.cat([torch.cat([R, T[:, :3, 3:]], -1), T[:, 3:]], -2)
        return transform_to_vec(full)[0]

    # Perturbations leave SO(3) slightly; the check tolerance on rigidity absorbs gradcheck's eps = 1e-6.
    assert torch.autograd.gradcheck(fn, (R,), eps=1e-7, atol=1e-5)


@pytest.mark.parametrize("batch", [1, 2, 5])
def test_invert_transform(batch, gen):
    T = vec_to_transform(
        random_rotation_vectors(max(batch, 4), gen)[:batch], torch.randn(batch, 3, generator=gen, dtype=torch.float64)
    )
    eye = torch.eye(4, dtype=torch.float64).expand(batch, 4, 4)
    assert torch.allclose(invert_transform(T) @ T, eye, atol=1e-12)
    assert torch.allclose(invert_transform(T), torch.linalg.inv(T), atol=1e-12)


def test_invert_transform_gradcheck(gen):
    T = vec_to_transform(torch.tensor([[0.3, -0.2, 0.1]], dtype=torch.float64), torch.ones(1, 3, dtype=torch.float64))
    t = T[:, :3, 3].clone().requires_grad_()

    def fn(t):
        full = T.clone()
        full[:, :3, 3] = t
        return invert_transform(full)

    assert torch.autograd.gradcheck(fn, (t,))


def test_random_miscalibration_ranges_and_seed():
    T = random_miscalibration(2000, max_rot_deg=10.0, max_trans_m=0.25, generator=torch.Generator().manual_seed(0))
    r, t = transform_to_vec(T)
    r_deg = torch.rad2deg(r)
    assert r_deg.abs().max() <= 10.0 + 1e-4 and r_deg.abs().max() > 9.9
    assert t.abs().max() <= 0.25 and t.abs().max() > 0.249
    # Uniform per component: mean |x| is half the bound.
    assert abs(float(r_deg.abs().mean()) - 5.0) < 0.2
    assert abs(float(t.abs().mean()) - 0.125) < 0.005
    again = random_miscalibration(2000, generator=torch.Generator().manual_seed(0))
    assert torch.equal(T, again)
    other = random_miscalibration(2000, generator=torch.Generator().manual_seed(1))
    assert not torch.equal(T, other)


def test_random_miscalibration_dtype_device():
    T = random_miscalibration(3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    assert T.dtype == torch.float64 and T.shape == (3, 4, 4)
    assert random_miscalibration(0).shape == (0, 4, 4)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"batch": -1}, "batch"),
        ({"batch": 2, "max_rot_deg": -1.0}, "max_rot_deg"),
        ({"batch": 2, "max_trans_m": float("nan")}, "max_trans_m"),
    ],
)
def test_random_miscalibration_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        random_miscalibration(**kwargs)


def test_bad_inputs():
    with pytest.raises(ValueError, match="rvec"):
        vec_to_transform(torch.zeros(2, 4), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="same shape"):
        vec_to_transform(torch.zeros(2, 3), torch.zeros(3, 3))
    with pytest.raises(TypeError, match="tvec"):
        vec_to_transform(torch.zeros(3), torch.zeros(3, dtype=torch.int64))
    with pytest.raises(TypeError, match="T must be a torch.Tensor"):
        invert_transform(np.eye(4))
    not_rigid = torch.eye(4)
    not_rigid[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotations"):
        invert_transform(not_rigid)
    bad_row = torch.eye(4)
    bad_row[3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        transform_to_vec(bad_row)
    nan = torch.eye(4)
    nan[0, 3] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        transform_to_vec(nan)


def test_extrinsic_change_is_the_rotation_and_translation_step_between_two_extrinsics():
    start = vec_to_transform(torch.tensor([0.1, -0.2, 0.3]), torch.tensor([0.5, -0.2, 1.0])).double()
    turn = Rotation.from_rotvec([0.01, -0.02, 0.005]).as_matrix()
    moved = start.clone()
    moved[:3, :3] = torch.from_numpy(turn) @ start[:3, :3]
    moved[:3, 3] += torch.tensor([0.03, 0.0, -0.04], dtype=torch.float64)
    change = extrinsic_change(start, moved)
    expected = [3.0, 0.0, -4.0, *np.degrees([0.01, -0.02, 0.005])]
    assert [change[k] for k in ("tx", "ty", "tz", "rx", "ry", "rz")] == pytest.approx(expected, abs=1e-6)
    assert change["translation"] == pytest.approx(5.0) and change["angle"] == pytest.approx(
        math.degrees(math.sqrt(0.01**2 + 0.02**2 + 0.005**2))
    )
    with pytest.raises(ValueError, match="T_from and T_to must be"):
        extrinsic_change(start[None], moved)

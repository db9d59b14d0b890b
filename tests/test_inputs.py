import logging

import numpy as np
import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig
from kcalib.data import Frame
from kcalib.inputs import as_image, normalize_intensity
from kcalib.refine import RigObjective
from tests.conftest import kitti_K, kitti_T


def test_as_image_converts_what_pil_and_opencv_give():
    array = np.random.default_rng(0).integers(0, 256, (4, 6, 3), dtype=np.uint8)
    image = as_image(array)
    assert image.shape == (3, 4, 6) and image.dtype == torch.float32
    assert torch.allclose(image[:, 1, 2], torch.from_numpy(array[1, 2]).float() / 255)
    assert as_image(torch.from_numpy(array)[None]).shape == (1, 3, 4, 6)
    assert torch.allclose(as_image(array.astype(np.uint16) * 257), image, atol=1e-6)
    same = torch.rand(3, 4, 6)
    assert as_image(same) is same


def test_as_image_rejects_floats_outside_unit_range_and_bad_shapes():
    with pytest.raises(ValueError, match=r"image holds floats in \[0, 200\].*divide it by 255"):
        as_image(torch.tensor([0.0, 200.0]).repeat(3, 2, 1))
    with pytest.raises(ValueError, match="3 colour channels"):
        as_image(torch.rand(4, 5, 6))
    with pytest.raises(TypeError, match="numpy array"):
        as_image([[1, 2, 3]])


@pytest.mark.parametrize(("scale", "unit"), [(1.0, "0-1"), (255.0, "0-255"), (65535.0, "0-65535")])
def test_normalize_intensity_detects_the_unit(scale, unit):
    pts = torch.rand(100, 4, generator=torch.Generator().manual_seed(0))
    pts[0, 3], pts[1, 3] = 0.0, 1.0
    scaled = pts.clone()
    scaled[:, 3] *= scale
    out, found = normalize_intensity(scaled)
    assert found == unit and torch.allclose(out, pts, atol=1e-6)
    assert torch.equal(scaled[:, 3], pts[:, 3] * scale)  # the caller's tensor is left alone


def test_constant_and_missing_intensity_are_reported(caplog):
    pts = torch.ones(10, 4)
    with caplog.at_level(logging.WARNING, logger="kcalib"):
        out, unit = normalize_intensity(pts, "points of frame 'c'")
    assert unit == "constant" and torch.equal(out, pts)
    assert normalize_intensity(torch.zeros(5, 3))[1] == "none"


def test_frames_and_calibrate_take_user_inputs():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (48, 160, 3), dtype=np.uint8)
    pts = np.concatenate([rng.uniform([2, -5, -1], [30, 5, 1], (500, 3)), rng.uniform(0, 255, (500, 1))], 1)
    K = kitti_K() / 8
    K[2, 2] = 1.0
    frame = Frame(image, pts.astype(np.float32), K, kitti_T())
    assert frame.image.shape == (3, 48, 160) and frame.intensity_unit == "0-255" and frame.points[:, 3].max() <= 1
    model = CalibDNN(CalibDNNConfig(image_size=(48, 160), width=4, aggregation_pool=1, head_grid=(1, 2)))
    T = model.calibrate(image, pts.astype(np.float32), K.numpy(), kitti_T().numpy())
    assert T.shape == (4, 4)
    with pytest.raises(ValueError, match="divide it by 255"):
        model.calibrate(torch.from_numpy(image).permute(2, 0, 1).float(), torch.from_numpy(pts).float(), K, kitti_T())


def test_nmi_objective_is_not_flat_with_0_255_intensity():
    from kcalib.data import SimulatorConfig, SyntheticFrames
    from kcalib.geometry import vec_to_transform

    frame = SyntheticFrames(1, seed=3, config=SimulatorConfig(image_size=(120, 400), focal=232.0, beams=48))[0]
    pts = frame.points.clone()
    pts[:, 3] = (pts[:, 3] * 255).round()
    loud = Frame(frame.image, pts, frame.K, frame.T_cam_lidar)
    moved = vec_to_transform(torch.tensor([0.02, 0.0, 0.0]), torch.zeros(3)) @ frame.T_cam_lidar
    for f in (frame, loud):
        scores = RigObjective([f], f.T_cam_lidar).scores(torch.stack([f.T_cam_lidar, moved]), 2.0)
        assert scores[0, 0] > scores[1, 0]

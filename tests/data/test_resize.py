import pytest
import torch

from kcalib.data import (
    pad_frame,
    resize_frame,
)
from kcalib.geometry import lidar_to_pixels
from tests.data.helpers import synthetic_frames


def test_resize_keeps_projection_consistent():
    frame = synthetic_frames(1, size=(60, 200))[0]
    small = resize_frame(frame, (30, 100))
    uv, _, valid = lidar_to_pixels(frame.points[None], frame.K[None], frame.T_cam_lidar[None])
    uv2, _, _ = lidar_to_pixels(small.points[None], small.K[None], small.T_cam_lidar[None])
    assert torch.allclose(uv2[valid], (uv[valid] + 0.5) * 0.5 - 0.5, atol=1e-3)
    padded = pad_frame(frame, (64, 210))
    assert padded.image.shape == (3, 64, 210) and torch.equal(padded.K, frame.K)
    with pytest.raises(ValueError, match="smaller than the image"):
        pad_frame(frame, (50, 210))


@pytest.mark.parametrize("fit", ["resize", "pad"])
def test_training_samples_and_calibrate_see_the_same_inputs(fit):
    from kcalib import CalibDNN, CalibDNNConfig
    from kcalib.data import CalibrationDataset

    frame = synthetic_frames(1, size=(60, 200))[0]
    config = CalibDNNConfig(image_size=(64, 208) if fit == "pad" else (32, 96), width=4, densify_kernel=3, fit=fit)
    identity = (torch.tensor([0]), torch.eye(4, dtype=torch.float64)[None])
    dataset = CalibrationDataset([frame], config.image_size, densify_kernel=3, fit=fit, perturbations=identity)
    sample = dataset[0]
    image, depth = CalibDNN(config).prepare_inputs(
        frame.image[None], frame.points[None], frame.K[None], frame.T_cam_lidar[None]
    )
    assert torch.equal(image[0], sample["image"]) and torch.equal(depth[0], sample["depth_dense"])
    assert (depth > 0).sum() > 50

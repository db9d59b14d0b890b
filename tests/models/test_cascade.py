import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig, Cascade
from kcalib.geometry import invert_transform
from tests.conftest import kitti_T, scan_points

SMALL = CalibDNNConfig(image_size=(64, 192), width=8, aggregation_pool=1, head_grid=(2, 3))
K = torch.tensor([[100.0, 0.0, 95.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])


def test_cascade_composes_stages(tmp_path):
    stages = [CalibDNN(SMALL).eval() for _ in range(2)]
    cascade = Cascade(stages)
    assert cascade.config is stages[0].config  # the first stage sets the input size
    pts = torch.cat([scan_points(800, 1)[0], torch.rand(800, 1)], 1)
    image = torch.rand(3, 64, 192)
    T_final, history = cascade.calibrate(image, pts, K, kitti_T(), return_stages=True)
    T0 = stages[0].calibrate(image, pts, K, kitti_T())
    assert torch.allclose(history[0], T0) and torch.allclose(T_final, stages[1].calibrate(image, pts, K, T0))
    # The paper's composition: T_final^-1-style product of the stage corrections.
    dT0 = T0 @ invert_transform(kitti_T())
    dT1 = T_final @ invert_transform(T0)
    assert torch.allclose(dT1 @ dT0 @ kitti_T(), T_final, atol=1e-5)
    cascade.save(tmp_path / "c.pt")
    again = Cascade.load(tmp_path / "c.pt")
    assert len(again) == 2 and torch.allclose(again.calibrate(image, pts, K, kitti_T()), T_final, atol=1e-6)
    with pytest.raises(ValueError, match="at least one"):
        Cascade([])

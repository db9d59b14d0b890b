import pytest
import torch

from kcalib.data import Frame
from kcalib.eval import pose_sensitivity

SIZE = (48, 160)
K = torch.tensor([[60.0, 0.0, 79.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]])


def wall(depth):
    """A dense fronto-parallel wall filling the view, points given in the camera frame (T_cam_lidar = I)."""
    x, y = torch.meshgrid(torch.linspace(-4, 4, 600) * depth, torch.linspace(-1.5, 1.5, 250) * depth, indexing="ij")
    pts = torch.stack([x.flatten(), y.flatten(), torch.full((x.numel(),), float(depth)), torch.ones(x.numel())], 1)
    return Frame(torch.zeros(3, *SIZE), pts, K, torch.eye(4), name=f"wall-{depth}")


def test_a_near_wall_shows_forward_shifts_and_hides_lateral_ones():
    near = pose_sensitivity([wall(2.0)], SIZE)  # 12.5 cm forward: 6% deeper everywhere
    assert near["z"] > 0.95 and near["x"] < 0.05 and near["y"] < 0.05
    far = pose_sensitivity([wall(10.0)], SIZE)  # 1.25%: below the 5% threshold
    assert far["z"] < 0.05
    assert set(near) == {"roll", "pitch", "yaw", "x", "y", "z"}


def test_checks_its_arguments():
    with pytest.raises(ValueError, match="frames"):
        pose_sensitivity([], SIZE)
    with pytest.raises(ValueError, match="threshold"):
        pose_sensitivity([wall(2.0)], SIZE, threshold=1.5)

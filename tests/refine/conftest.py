import math

import pytest
import torch

from kcalib.data import SimulatorConfig, SyntheticFrames
from kcalib.geometry import vec_to_transform
from tests.conftest import require_shared_data


@pytest.fixture(scope="module")
def frame():
    config = SimulatorConfig(image_size=(120, 400), focal=232.0, beams=48, azimuth_step_deg=0.25)
    return SyntheticFrames(1, seed=42, config=config)[0]


@pytest.fixture(scope="module")
def kitti():
    from kcalib.data import KittiObjectFrames

    split = require_shared_data() / "kitti_object" / "training"
    source = KittiObjectFrames(split, ids=["000001", "000002", "000003"])
    return [source[i] for i in range(len(source))]


def rotated(T, axis, degrees):
    r = torch.zeros(3)
    r[axis] = math.radians(degrees)
    return vec_to_transform(r, torch.zeros(3)) @ T


class WrongNetwork:
    """A 'network' whose estimate is always 8 degrees off."""

    def calibrate(self, image, points, K, T_init):
        return rotated(T_init, 0, 8.0)

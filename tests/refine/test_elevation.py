import dataclasses
import math

import pytest
import torch

from kcalib.data import Frame, SimulatorConfig, SyntheticFrames
from kcalib.geometry import raise_elevation, vec_to_transform
from kcalib.refine import SearchStage, camera_rig
from kcalib.refine.elevation import elevation_profile


@pytest.fixture(scope="module")
def around():
    """Three simulated frames with their LiDAR frames turned 0, 120 and 240 deg: cameras looking every way."""
    config = SimulatorConfig(image_size=(120, 400), focal=232.0, beams=48, azimuth_step_deg=0.25)
    scenes = SyntheticFrames(3, seed=300, config=config)
    frames = []
    for i in range(3):
        f = scenes[i]
        turn = vec_to_transform(torch.tensor([0.0, 0.0, math.radians(120.0 * i)]), torch.zeros(3))
        points = f.points.clone()
        points[:, :3] = f.points[:, :3] @ torch.linalg.inv(turn)[:3, :3].T
        frames.append(Frame(f.image, points, f.K, f.T_cam_lidar @ turn, f"camera {i}"))
    return frames


def test_the_elevation_profile_finds_beams_that_sit_too_low(around):
    mounts, T = camera_rig(around)
    stage = SearchStage(1.0, 0.2, 0.02, generations=3, population=16, coarse=False)
    low = [dataclasses.replace(f, points=raise_elevation(f.points, -0.5)) for f in around]
    profile = elevation_profile(low, T, mounts=mounts, degrees=(-0.5, 0.0, 0.5), stage=stage)
    assert profile.best_deg == 0.5 and profile.significant and profile.gain > 0
    assert profile.poses.shape == (3, 4, 4) and profile.to_dict()["best_deg"] == 0.5
    assert profile.gains[1] == 0.0 and profile.gains[2] == profile.gain == max(profile.gains)
    clean = elevation_profile(around, T, mounts=mounts, degrees=(-0.5, 0.0, 0.5), stage=stage)
    assert clean.best_deg == 0.0 and not clean.significant and clean.gain == 0.0
    with pytest.raises(ValueError, match="must include 0"):
        elevation_profile(around, T, mounts=mounts, degrees=(-0.5, 0.5))


def test_the_check_suggests_the_total_offset_over_what_was_given():
    from kcalib.cli._rig import say_elevation
    from kcalib.refine import ElevationProfile

    found = ElevationProfile([-0.1, 0.0, 0.1], [1.0, 1.001, 1.003], torch.zeros(3, 4, 4), 0.1, True)
    said = say_elevation(found, 0.2)
    assert "-0.1: -1.00, +0.0: +0.00, +0.1: +2.00" in said and "calibrate again with --lidar-elevation 0.3" in said
    weak = ElevationProfile([-0.1, 0.0, 0.1], [1.0, 1.001, 1.0012], torch.zeros(3, 4, 4), 0.1, False)
    assert "no elevation offset fits significantly better (best +0.1 deg)" in say_elevation(weak, 0.0)

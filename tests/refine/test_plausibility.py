import warnings

import pytest
import torch

from kcalib.data import Frame
from kcalib.geometry import random_miscalibration
from kcalib.refine import (
    SearchStage,
    calibrate_rig,
    camera_rig,
    column_coverage,
    health_check,
    implausible_extrinsic,
    lidar_up_in_camera,
)
from tests.conftest import require_shared_data


def test_a_kitti_calibration_given_inverted_is_named_and_its_right_start_is_not():
    from kcalib.data import KittiObjectFrames

    split = require_shared_data() / "kitti_object" / "training"
    frames = [KittiObjectFrames(split, ids=["000000"])[0]]
    T = frames[0].T_cam_lidar
    assert implausible_extrinsic(frames, T) is None
    assert float(column_coverage(frames, T)[0]) > 0.95
    inverted = torch.linalg.inv(T.double()).float()
    assert float(column_coverage(frames, inverted)[0]) < 0.35  # the rings stand on end
    reason = implausible_extrinsic(frames, inverted)
    assert reason.startswith("it puts the scans over 29% of the images' columns") and "camera -> LiDAR" in reason
    # Never a start within the paper's range.
    starts = random_miscalibration(24, 10.0, 0.25, torch.Generator().manual_seed(0)) @ T
    assert all(implausible_extrinsic(frames, start) is None for start in starts)


def test_an_upside_down_camera_is_named_where_the_columns_are_all_covered():
    from kcalib.data import NuScenesKeyframe

    source = NuScenesKeyframe(require_shared_data() / "nuscenes_keyframe")
    frames = [source[i] for i in range(len(source))]
    mounts, T_front = camera_rig(frames)
    assert lidar_up_in_camera(frames, T_front, mounts).min() > 0.99
    assert implausible_extrinsic(frames, T_front, mounts) is None
    inverted = torch.linalg.inv(T_front.double()).float()  # looks backwards, upside down: every column covered
    assert float(column_coverage(frames, inverted, mounts).min()) > 0.9
    reason = implausible_extrinsic(frames, inverted, mounts)
    assert "z axis (up on common LiDARs) down in the camera (-1.00 up)" in reason and "camera -> LiDAR" in reason


def _ring_frame():
    K = torch.tensor([[100.0, 0.0, 127.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
    g = torch.Generator().manual_seed(0)
    azimuth = torch.rand(6000, generator=g) * 2 * torch.pi - torch.pi
    height = torch.rand(6000, generator=g) * 2 - 1.5
    distance = 4 + 4 * torch.rand(6000, generator=g)
    pts = torch.stack([distance * azimuth.cos(), distance * azimuth.sin(), height, torch.rand(6000, generator=g)], 1)
    to_camera = torch.tensor([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0.0], [0, 0, 0, 1]])  # KITTI's axes
    return Frame(torch.rand(3, 64, 256, generator=g), pts, K, to_camera)


def test_only_scans_that_see_all_around_are_judged_by_their_coverage():
    frame = _ring_frame()
    ahead = frame.points[:, 0] > 2.0
    narrow = Frame(frame.image, frame.points[ahead], frame.K, frame.T_cam_lidar)  # a LiDAR that sees ahead only
    sideways = torch.tensor([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # up kept, looks along +y
    assert float(column_coverage([narrow], sideways)[0]) < 0.5
    assert implausible_extrinsic([narrow], sideways) is None
    looking_up = frame.T_cam_lidar.T  # the ring lands on one row of a camera looking up
    assert implausible_extrinsic([frame], looking_up).startswith("it puts the scans over")


def test_calibrate_rig_and_the_check_warn_once_about_an_inverted_start():
    frame = _ring_frame()
    inverted = torch.linalg.inv(frame.T_cam_lidar)
    quick = (SearchStage(2.0, 1.0, 0.05, generations=2, population=8, coarse=True),)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        calibrate_rig([frame], inverted, stages=quick, ascent_steps=0, check=True)
    said = [str(w.message) for w in caught if "right extrinsic" in str(w.message)]
    assert len(said) == 1 and said[0].startswith("T_init: it puts the scans over")  # the check does not repeat it
    with pytest.warns(UserWarning, match="T_cam_lidar: it puts the scans over .*the verdicts around it say nothing"):
        health_check([frame], inverted, pair_steps=0, bootstrap=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        health_check([frame], frame.T_cam_lidar, pair_steps=0, bootstrap=0)  # a right one: silent


def test_a_translation_in_millimetres_is_named():
    frame = _ring_frame()
    in_mm = frame.T_cam_lidar.clone()
    in_mm[:3, 3] = torch.tensor([20.0, -80.0, -270.0])  # KITTI's lever arm, in millimetres
    reason = implausible_extrinsic([frame], in_mm)
    assert reason.startswith("it puts the LiDAR 282 m from the camera") and "millimetres or centimetres" in reason
    in_m = frame.T_cam_lidar.clone()
    in_m[:3, 3] = torch.tensor([0.02, -0.08, -0.27])
    assert implausible_extrinsic([frame], in_m) is None

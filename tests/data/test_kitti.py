import shutil

import numpy as np
import pytest
import torch
from skimage import io

from kcalib.data import (
    CalibrationDataset,
    KittiObjectFrames,
    KittiRawFrames,
    evenly_spaced,
    open_frames,
    read_calib_file,
    read_object_calib,
    read_raw_calib,
    read_velodyne_bin,
)
from kcalib.geometry import lidar_to_pixels, vec_to_transform
from tests.conftest import edge_distance, require_shared_data


@pytest.fixture(scope="module")
def kitti():
    return KittiObjectFrames(require_shared_data() / "kitti_object" / "training")


def test_object_frames_load(kitti):
    assert len(kitti) == 7
    frame = kitti[1]
    assert frame.image.shape == (3, 375, 1242) and 0.0 <= float(frame.image.min()) and float(frame.image.max()) <= 1.0
    assert frame.points.shape[1] == 4 and frame.points.shape[0] > 100_000
    assert frame.K.shape == (3, 3) and frame.T_cam_lidar.shape == (4, 4)
    assert kitti[0].image.shape == (3, 370, 1224)  # the other recording day


def test_projection_matches_kitti_formula(kitti):
    """K @ T_cam_lidar[:3] must equal P2 @ R0_rect @ Tr_velo_to_cam (the baseline folded, not dropped)."""
    calib = read_calib_file(kitti.root / "calib" / "000001.txt")
    P2 = calib["P2"].reshape(3, 4)
    R0 = np.eye(4)
    R0[:3, :3] = calib["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3] = calib["Tr_velo_to_cam"].reshape(3, 4)
    K, T = read_object_calib(kitti.root / "calib" / "000001.txt")
    np.testing.assert_allclose((K.double() @ T.double()[:3]).numpy(), P2 @ R0 @ Tr, rtol=1e-6, atol=1e-4)


def test_ground_truth_projection_is_aligned(kitti):
    for frame in (kitti[1], kitti[0]):
        uv, z, valid = lidar_to_pixels(frame.points[None], frame.K[None], frame.T_cam_lidar[None])
        h, w = frame.image_size
        inside = valid & (uv[..., 0] >= -0.5) & (uv[..., 0] < w - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] < h - 0.5)
        front = frame.points[:, 0] > 5.0  # points ahead of the car, within the camera's field of view
        in_fov = front & (frame.points[:, 1].abs() < frame.points[:, 0] * 0.6) & (frame.points[:, 2] > -2.5)
        assert float(inside[0][in_fov].float().mean()) > 0.8


def test_edges_align_better_at_ground_truth_than_perturbed(kitti):
    frame = kitti[1]
    truth = edge_distance(frame, frame.T_cam_lidar)
    g = torch.Generator().manual_seed(0)
    worse = 0
    for _ in range(6):
        r = (torch.rand(3, generator=g) * 2 - 1) * np.radians(5.0)
        T = vec_to_transform(r, torch.zeros(3)) @ frame.T_cam_lidar
        worse += edge_distance(frame, T) > truth
    assert worse >= 5


def test_raw_calibration_matches_object_calibration_of_same_day(kitti):
    K_raw, T_raw, size = read_raw_calib(require_shared_data() / "kitti_raw_calib" / "2011_09_26")
    K_obj, T_obj = read_object_calib(kitti.root / "calib" / "000001.txt")
    assert size == (375, 1242)
    assert torch.allclose(K_raw, K_obj) and torch.allclose(T_raw, T_obj, atol=1e-5)
    _, T_other = read_object_calib(kitti.root / "calib" / "000000.txt")
    assert (T_other - T_raw).abs().max() > 1e-3  # the other day's calibration differs


def test_dataset_on_real_frames(kitti):
    ds = CalibrationDataset(kitti, image_size=(375, 1242), fit="pad")
    sample = ds[0]  # frame 000000 (1224x370) padded to 1242x375
    assert sample["image"].shape == (3, 375, 1242) and sample["image"][:, 370:].abs().sum() == 0
    assert torch.allclose(sample["T_target"] @ sample["T_init"], sample["T_cam_lidar"], atol=1e-5)


def test_bad_files(tmp_path):
    scan = tmp_path / "bad.bin"
    scan.write_bytes(b"\0" * 20)
    with pytest.raises(ValueError, match="bad.bin.*multiple of 16"):
        read_velodyne_bin(scan)
    nan_scan = tmp_path / "nan.bin"
    np.array([[1, 2, 3, 0], [np.nan, 0, 0, 0]], dtype=np.float32).tofile(nan_scan)
    with pytest.raises(ValueError, match="nan.bin: 1 of 2 points"):
        read_velodyne_bin(nan_scan)
    with pytest.raises(FileNotFoundError, match="missing.bin"):
        read_velodyne_bin(tmp_path / "missing.bin")
    calib = tmp_path / "calib.txt"
    calib.write_text("P2: 1 0 0 0 0 1 0 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 x\n")
    with pytest.raises(ValueError, match=r"calib.txt:2: malformed calibration line for 'R0_rect'"):
        read_object_calib(calib)
    calib.write_text("P2: 1 0 0 0 0 1 0 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(ValueError, match="missing 'Tr_velo_to_cam'"):
        read_object_calib(calib)
    calib.write_text("P2: 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(ValueError, match="'P2' must hold 12 numbers"):
        read_object_calib(calib)
    with pytest.raises(FileNotFoundError, match="not a KITTI object split"):
        KittiObjectFrames(tmp_path)
    with pytest.raises(FileNotFoundError, match="calib_cam_to_cam"):
        KittiRawFrames(tmp_path, "drive")


def test_image_calibration_mismatch(tmp_path, kitti):
    import shutil

    root = tmp_path / "split"
    for sub in ("calib", "velodyne", "image_2"):
        (root / sub).mkdir(parents=True)
    shutil.copy(kitti.root / "calib" / "000001.txt", root / "calib" / "000001.txt")
    shutil.copy(kitti.root / "velodyne" / "000001.bin", root / "velodyne" / "000001.bin")

    io.imsave(root / "image_2" / "000001.png", np.zeros((100, 300, 3), np.uint8), check_contrast=False)
    with pytest.raises(ValueError, match="principal point .* outside the 300x100 image"):
        KittiObjectFrames(root)[0]


def test_raw_layout_loader(tmp_path):
    shared = require_shared_data()
    date = tmp_path / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    (drive / "image_02" / "data").mkdir(parents=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        shutil.copy(shared / "kitti_raw_calib" / "2011_09_26" / name, date / name)
    obj = shared / "kitti_object" / "training"
    shutil.copy(obj / "velodyne" / "000001.bin", drive / "velodyne_points" / "data" / "0000000000.bin")
    shutil.copy(obj / "image_2" / "000001.png", drive / "image_02" / "data" / "0000000000.png")
    frames = KittiRawFrames(date, drive.name)
    assert len(frames) == 1 and frames[0].image.shape == (3, 375, 1242)
    shutil.copy(obj / "image_2" / "000000.png", drive / "image_02" / "data" / "0000000000.png")
    with pytest.raises(ValueError, match=r"image is \(370, 1224\) but S_rect_02 says \(375, 1242\)"):
        frames[0]


def _oxts_record(vf=0.0, pitch=0.0, wz=0.0):
    values = [0.0] * 30
    values[4], values[8], values[19] = pitch, vf, wz
    return " ".join(f"{v:.6f}" for v in values) + "\n"


def _raw_day(root, drives=("2011_09_26_drive_0001_sync",), frames=("000001", "000002", "000003"), oxts=None):
    """A KITTI raw recording day: the real 2011_09_26 calibration, object frames of that day as a drive's frames,
    and, when ``oxts`` (one record's text) is given, the IMU calibration and that record for every frame."""
    shared = require_shared_data()
    date = root / "2011_09_26"
    date.mkdir(parents=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt") + (("calib_imu_to_velo.txt",) if oxts else ()):
        shutil.copy(shared / "kitti_raw_calib" / "2011_09_26" / name, date / name)
    obj = shared / "kitti_object" / "training"
    for drive in drives:
        (date / drive / "velodyne_points" / "data").mkdir(parents=True)
        (date / drive / "image_02" / "data").mkdir(parents=True)
        if oxts:
            (date / drive / "oxts" / "data").mkdir(parents=True)
        for k, frame in enumerate(frames):
            shutil.copy(obj / "velodyne" / f"{frame}.bin", date / drive / "velodyne_points" / "data" / f"{k:010d}.bin")
            if oxts:
                (date / drive / "oxts" / "data" / f"{k:010d}.txt").write_text(oxts)
            shutil.copy(obj / "image_2" / f"{frame}.png", date / drive / "image_02" / "data" / f"{k:010d}.png")
    return date


def test_open_frames_finds_a_kitti_raw_drive(tmp_path):
    date = _raw_day(tmp_path)
    drive = date / "2011_09_26_drive_0001_sync"
    for root in (drive, date):  # the drive folder, or its recording day when that holds one drive
        frames = open_frames(root)
        assert isinstance(frames, KittiRawFrames) and len(frames) == 3
    assert frames[1].name == "2011_09_26_drive_0001_sync/0000000001"
    # The raw day's calibration is the object split's for the same day (KITTI publishes both).
    object_calib = read_object_calib(require_shared_data() / "kitti_object" / "training" / "calib" / "000001.txt")
    torch.testing.assert_close(frames[0].T_cam_lidar, object_calib[1], atol=1e-4, rtol=0)
    chosen = open_frames(drive, ids=["0000000002"])
    assert [f.name[-10:] for f in chosen] == ["0000000002"]
    with pytest.raises(
        ValueError, match=r"no scan for frame id\(s\) 0000000007 \(ids run from 0000000000 to 0000000002\)"
    ):
        open_frames(drive, ids=["0000000007"])


def test_open_frames_keeps_frames_spread_over_the_drive(tmp_path):
    drive = _raw_day(tmp_path) / "2011_09_26_drive_0001_sync"
    spread = open_frames(drive, max_frames=2)
    assert len(spread) == 2 and spread.camera_frame == "camera_2_rectified"
    assert [f.name[-10:] for f in spread] == ["0000000000", "0000000002"]  # first and last, not the first two
    assert len(open_frames(drive, max_frames=10)) == 3
    with pytest.raises(ValueError, match="max_frames must be >= 1, got 0"):
        open_frames(drive, max_frames=0)
    assert evenly_spaced(10, 4) == [0, 3, 6, 9] and evenly_spaced(3, None) == [0, 1, 2]
    from kcalib.data import FrameSelection

    with pytest.raises(IndexError, match=r"indices \[3\] are outside the source's 3 frames"):
        FrameSelection(open_frames(drive), [0, 3])
    with pytest.raises(ValueError, match="keep must be >= 1, got 0"):
        evenly_spaced(5, 0)


def test_kitti_raw_layout_errors_say_what_is_wrong(tmp_path):
    date = _raw_day(tmp_path, drives=("2011_09_26_drive_0001_sync", "2011_09_26_drive_0002_sync"), frames=("000001",))
    with pytest.raises(
        ValueError, match="holds 2 KITTI raw drives .*drive_0001_sync, 2011_09_26_drive_0002_sync.*give one"
    ):
        open_frames(date)
    lonely = tmp_path / "elsewhere" / "2011_09_26_drive_0001_sync"
    shutil.copytree(date / "2011_09_26_drive_0001_sync", lonely)
    with pytest.raises(ValueError, match="recording-day folder .* has no calib_cam_to_cam.txt"):
        open_frames(lonely)
    extract = date / "2011_09_26_drive_0003_extract" / "velodyne_points" / "data"
    extract.mkdir(parents=True)
    (extract / "0000000000.txt").write_text("1 2 3 0.5\n")
    with pytest.raises(ValueError, match="unsynced '_extract' drive; use the '_sync' one"):
        KittiRawFrames(date, "2011_09_26_drive_0003_extract")


def test_kitti_raw_scans_are_brought_to_the_camera_instant(tmp_path):
    from kcalib.data import read_oxts_twist
    from kcalib.geometry import sweep_time_offsets

    date = _raw_day(tmp_path, frames=("000001",), oxts=_oxts_record(vf=10.0))
    drive = "2011_09_26_drive_0001_sync"
    moved, measured = KittiRawFrames(date, drive, deskew=True), KittiRawFrames(date, drive)
    assert moved.deskewed and not measured.deskewed  # as measured unless asked
    assert open_frames(date / drive, deskew=True).deskewed and not open_frames(date / drive).deskewed
    raw, fixed = measured[0].points, moved[0].points
    offsets = sweep_time_offsets(raw)
    # 10 m/s forward: a point measured dt after the camera fired lay 10 * dt further ahead at that instant.
    torch.testing.assert_close(fixed[:, 0] - raw[:, 0], 10.0 * offsets, atol=2e-3, rtol=0)
    assert float((fixed[:, 1:3] - raw[:, 1:3]).abs().max()) < 0.01 and torch.equal(fixed[:, 3], raw[:, 3])
    right_ahead = (raw[:, 1] < -5) & (raw[:, 0] > 5)  # clockwise: measured about 12 ms after the camera fired
    assert float((fixed[right_ahead, 0] - raw[right_ahead, 0]).mean()) > 0.08

    pitched = date / drive / "oxts" / "data" / "0000000000.txt"
    pitched.write_text(_oxts_record(vf=10.0, pitch=0.1, wz=0.2))
    velocity, turn_rate = read_oxts_twist(pitched)  # nose down 0.1 rad: the level velocity has an upward part
    torch.testing.assert_close(velocity, torch.tensor([10 * np.cos(0.1), 0.0, 10 * np.sin(0.1)], dtype=torch.float64))
    torch.testing.assert_close(turn_rate, torch.tensor([0.0, 0.0, 0.2], dtype=torch.float64))
    pitched.write_text("1 2 3\n")
    with pytest.raises(ValueError, match="holds 30 numbers, this one 3"):
        moved[0]
    pitched.unlink()
    with pytest.raises(FileNotFoundError, match="OXTS record not found"):
        moved[0]


def test_kitti_raw_deskew_needs_the_motion_files(tmp_path):
    date = _raw_day(tmp_path, frames=("000001",))
    with pytest.raises(FileNotFoundError, match="deskew=True needs .*calib_imu_to_velo.txt and the OXTS records"):
        KittiRawFrames(date, "2011_09_26_drive_0001_sync", deskew=True)
    with pytest.raises(ValueError, match="deskewing needs a KITTI raw drive"):
        open_frames(require_shared_data() / "kitti_object" / "training", deskew=True)

import json

import numpy as np
import pytest
import torch
from rosbags.typesys import Stores, get_typestore

from kcalib.cli import main
from kcalib.data import BagError, BagFrames, open_bag, open_frames, read_extrinsic, write_bag
from kcalib.data.bag import _closest_gap_ns, _pair, decode_image, decode_points
from tests.conftest import require_shared_data

RIG = ["000001", "000002", "000003", "000004", "000005", "000114"]  # one calibration day (2011_09_26)
TYPES = get_typestore(Stores.ROS2_HUMBLE).types


def _kitti_frames(ids):
    source = open_frames(require_shared_data() / "kitti_object" / "training", ids=ids)
    return [source[i] for i in range(len(source))]


def _bag_path(tmp_path, version):
    return tmp_path / ("run.bag" if version == "ros1" else f"run_{version}")


@pytest.mark.parametrize(("version", "compressed"), [("ros1", False), ("ros2", False), ("mcap", True)])
def test_bag_round_trip_gives_the_same_arrays(tmp_path, version, compressed):
    frames = _kitti_frames(RIG[:2])
    path = write_bag(
        _bag_path(tmp_path, version),
        frames,
        version=version,
        compressed=compressed,
        camera_frame="camera_2_rectified",
        lidar_frame="velodyne",
    )
    bag = BagFrames(path, "/camera/image_raw", "/lidar/points", T_cam_lidar=frames[0].T_cam_lidar, progress=False)
    assert len(bag) == 2
    for original, read in zip(frames, bag, strict=True):
        assert torch.equal(read.image, original.image)  # PNG and raw rgb8 are lossless
        assert torch.equal(read.points, original.points)
        assert torch.equal(read.K, original.K)  # from the CameraInfo beside the image topic
    report = bag.report
    counts = (report.images, report.scans, report.pairs, report.unmatched_images, report.unmatched_scans)
    assert counts == (2, 2, 2, 0, 0)
    assert report.camera_frame == "camera_2_rectified" and report.lidar_frame == "velodyne"
    assert report.intrinsics_from == "/camera/camera_info" and report.median_offset_ms == pytest.approx(3.0)


def test_max_frames_spreads_over_the_bag_and_names_frames_by_stamp(tmp_path):
    frames = _kitti_frames(RIG[:1]) * 7
    path = write_bag(tmp_path / "run", frames, period_s=0.1, offset_s=0.0)
    bag = BagFrames(path, "/camera/image_raw", "/lidar/points", frames[0].T_cam_lidar, max_frames=3, progress=False)
    assert [bag[i].name for i in range(len(bag))] == ["1.000000000", "1.300000000", "1.600000000"]
    assert bag.report.pairs == 7 and bag.report.selected == 3


def test_bag_errors_name_the_topic_and_the_problem(tmp_path):
    frames = _kitti_frames(RIG[:1])
    T = frames[0].T_cam_lidar
    path = write_bag(tmp_path / "run", frames, offset_s=0.03, camera_info_topic=None)
    with pytest.raises(BagError, match=r"points topic /velodyne_points is not in the bag \(topics: /camera/image_raw"):
        BagFrames(path, "/camera/image_raw", "/velodyne_points", T, K=frames[0].K, progress=False)
    with pytest.raises(BagError, match="image topic /lidar/points holds sensor_msgs/msg/PointCloud2"):
        BagFrames(path, "/lidar/points", "/lidar/points", T, K=frames[0].K, progress=False)
    with pytest.raises(BagError, match=r"within 20 ms \(closest: 30.0 ms\)"):
        BagFrames(path, "/camera/image_raw", "/lidar/points", T, K=frames[0].K, progress=False)
    with pytest.raises(BagError, match="no K given and no CameraInfo topic"):
        BagFrames(path, "/camera/image_raw", "/lidar/points", T, tolerance_s=0.05, progress=False)
    with pytest.raises(BagError, match="no extrinsic to start from"):
        open_bag(path, "/camera/image_raw", "/lidar/points", progress=False)


def test_open_bag_takes_k_and_the_start_from_calibration_files(tmp_path):
    frames = _kitti_frames(RIG[:1])
    calib = require_shared_data() / "kitti_object" / "training" / "calib" / "000001.txt"
    path = write_bag(tmp_path / "run", frames, camera_info_topic=None)
    (tmp_path / "init.yaml").write_text("T: [1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0]\n")
    bag = open_bag(path, "/camera/image_raw", "/lidar/points", calib=calib, init=tmp_path / "init.yaml", progress=False)
    assert torch.equal(bag.K, frames[0].K) and bag.report.intrinsics_from == "the given K"
    assert bag[0].T_cam_lidar[0, 3] == 0.5
    bag = open_bag(path, "/camera/image_raw", "/lidar/points", calib=calib, progress=False)
    assert torch.equal(bag[0].T_cam_lidar, read_extrinsic(calib))


def test_pairing_uses_each_message_once_and_counts_the_rest():
    images = np.array([0, 100, 200, 300]) * 1_000_000
    scans = np.array([5, 8, 150, 305, 900]) * 1_000_000
    pairs = _pair(images, scans, tolerance_ns=20_000_000)
    assert pairs == [(0, 0), (3, 3)]  # scan 1 loses image 0 to the closer scan 0; scans 2 and 4 have none in 20 ms
    rng = np.random.default_rng(0)
    for _ in range(50):  # the closest gap of the "no pair" message, by binary search, against the full table
        a, b = rng.integers(0, 10**9, rng.integers(1, 20)), rng.integers(0, 10**9, rng.integers(1, 20))
        assert _closest_gap_ns(a, b) == np.abs(b[:, None] - a[None, :]).min()


def _cloud(fields, point_step, rows, width, height=1, row_step=None, bigendian=False):
    PointField = TYPES["sensor_msgs/msg/PointField"]
    header = TYPES["std_msgs/msg/Header"](stamp=TYPES["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="l")
    return TYPES["sensor_msgs/msg/PointCloud2"](
        header=header,
        height=height,
        width=width,
        fields=[PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=bigendian,
        point_step=point_step,
        row_step=row_step or point_step * width,
        data=np.frombuffer(rows, dtype=np.uint8),
        is_dense=False,
    )


def test_point_cloud_fields_by_name_any_step_padding_and_no_returns():
    # An Ouster-like layout: x y z, a gap, uint16 reflectivity at 20, ring, 32-byte points, rows padded to 80 bytes.
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "reflectivity", "ring"],
            "formats": ["<f4"] * 3 + ["<u2", "<u2"],
            "offsets": [0, 4, 8, 20, 22],
            "itemsize": 32,
        }
    )
    table = np.zeros((2, 2), dtype=dtype)
    table["x"], table["y"], table["z"] = [[1, 2], [3, np.nan]], 5, 6
    table["reflectivity"] = [[10, 200], [300, 7]]
    rows = b"".join(table[r].tobytes() + b"\0" * 16 for r in range(2))
    fields = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("reflectivity", 20, 4), ("ring", 22, 4)]
    points, dropped = decode_points(_cloud(fields, 32, rows, width=2, height=2, row_step=80))
    assert dropped == 1
    assert points.tolist() == [[1, 5, 6, 10], [2, 5, 6, 200], [3, 5, 6, 300]]
    big = np.array([(1.5, -2.0, 3.0)], dtype=">f4")
    points, _ = decode_points(_cloud([("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12, big.tobytes(), 1, bigendian=True))
    assert points.tolist() == [[1.5, -2.0, 3.0, 0.0]]  # no intensity field: zeros
    with pytest.raises(BagError, match="/ouster/points: PointCloud2 has fields .*needs x, y and z"):
        decode_points(_cloud([("x", 0, 7), ("y", 4, 7)], 8, b"\0" * 8, 1), "/ouster/points")
    with pytest.raises(BagError, match="does not fit"):
        decode_points(_cloud([("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12, b"\0" * 20, 2))


def _image(encoding, pixels, step=None):
    height, width = pixels.shape[:2]
    step = step or pixels[0].nbytes
    rows = b"".join(pixels[r].tobytes() + b"\0" * (step - pixels[r].nbytes) for r in range(height))
    header = TYPES["std_msgs/msg/Header"](stamp=TYPES["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="c")
    return TYPES["sensor_msgs/msg/Image"](
        header=header,
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=step,
        data=np.frombuffer(rows, dtype=np.uint8),
    )


def test_image_encodings_are_converted_to_rgb():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3) * 10
    expected = torch.from_numpy(rgb.transpose(2, 0, 1).astype(np.float32) / 255)
    assert torch.equal(decode_image(_image("rgb8", rgb)), expected)
    assert torch.equal(decode_image(_image("bgr8", rgb[..., ::-1].copy(), step=12)), expected)
    bgra = np.concatenate([rgb[..., ::-1], np.full((2, 3, 1), 255, np.uint8)], axis=2)
    assert torch.equal(decode_image(_image("bgra8", bgra)), expected)
    mono = np.array([[0, 65535]], dtype="<u2")
    assert decode_image(_image("mono16", mono)).tolist() == [[[0.0, 1.0]]] * 3
    with pytest.raises(BagError, match="/cam: image encoding 'bayer_rggb8' is not supported"):
        decode_image(_image("bayer_rggb8", rgb[..., 0].copy()), "/cam")


def test_bag_frames_equal_the_folder_frames_for_both_generations(tmp_path):
    frames = _kitti_frames(RIG)
    for version in ("ros1", "ros2"):
        bag = BagFrames(
            write_bag(_bag_path(tmp_path, version), frames, version=version),
            "/camera/image_raw",
            "/lidar/points",
            frames[0].T_cam_lidar,
            progress=False,
        )
        assert len(bag) == len(frames)
        for original, read in zip(frames, bag, strict=True):
            assert torch.equal(read.image, original.image) and torch.equal(read.points, original.points)


@pytest.mark.slow
def test_calibrate_from_bags_gives_the_folder_result(tmp_path, capsys):
    """The issue's goal: ROS 1 and ROS 2 bags of 6 KITTI frames calibrate to the folder's extrinsic."""
    root = require_shared_data() / "kitti_object" / "training"
    frames = _kitti_frames(RIG)
    (tmp_path / "images").mkdir()
    (tmp_path / "scans").mkdir()
    for name in RIG:
        (tmp_path / "images" / f"{name}.png").symlink_to(root / "image_2" / f"{name}.png")
        (tmp_path / "scans" / f"{name}.bin").symlink_to(root / "velodyne" / f"{name}.bin")
    calib = str(root / "calib" / "000001.txt")
    common = ["--init", calib, "--no-network"]
    assert (
        main(
            [
                "calibrate",
                "--image",
                str(tmp_path / "images"),
                "--points",
                str(tmp_path / "scans"),
                "--calib",
                calib,
                *common,
                "--out",
                str(tmp_path / "folder"),
            ]
        )
        == 0
    )
    expected = json.loads((tmp_path / "folder" / "T_cam_lidar.json").read_text())["T_cam_lidar"]["matrix_row_major"]
    for version in ("ros1", "ros2"):
        path = write_bag(_bag_path(tmp_path, version), frames, version=version, lidar_frame="velodyne")
        out = tmp_path / f"out_{version}"
        assert (
            main(
                [
                    "calibrate",
                    "--bag",
                    str(path),
                    "--image-topic",
                    "/camera/image_raw",
                    "--points-topic",
                    "/lidar/points",
                    *common,
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        record = json.loads((out / "T_cam_lidar.json").read_text())
        assert np.allclose(record["T_cam_lidar"]["matrix_row_major"], expected, atol=1e-6)
        assert record["T_cam_lidar"]["child_frame"] == "velodyne" and record["bag"]["pairs"] == 6
        assert "--child-frame-id velodyne" in (out / "T_cam_lidar_ros.txt").read_text()
    assert "6 pairs within 20 ms" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("model", "D"), [("radtan", (-0.3, 0.1, 5e-4, -3e-4, -0.02)), ("fisheye", (0.03, -0.01, 0, 0))]
)
def test_camera_info_distortion_becomes_the_frames_lens(tmp_path, model, D):
    from dataclasses import replace

    from kcalib.data import SimulatorConfig, SyntheticFrames

    config = replace(SimulatorConfig(image_size=(60, 96), focal=50.0, beams=16), distortion=D, camera_model=model)
    frames = [SyntheticFrames(1, seed=0, config=config)[0]]
    path = write_bag(tmp_path / "run", frames)
    bag = BagFrames(path, "/camera/image_raw", "/lidar/points", frames[0].T_cam_lidar, progress=False)
    read = bag[0]
    assert read.camera.model == model and torch.allclose(read.distortion, frames[0].distortion)
    assert "distortion" in bag.report.intrinsics_from


def test_check_and_eval_refine_read_bags_and_bad_topics_are_one_line(tmp_path, capsys):
    frames = _kitti_frames(RIG[:2])
    path = write_bag(tmp_path / "run.bag", frames, version="ros1", lidar_frame="velodyne")
    calib = str(require_shared_data() / "kitti_object" / "training" / "calib" / "000001.txt")
    topics = ["--bag", str(path), "--image-topic", "/camera/image_raw", "--points-topic", "/lidar/points"]
    assert main(["check", *topics, "--calib", calib, "--out", str(tmp_path / "check")]) == 0
    report = json.loads((tmp_path / "check" / "check.json").read_text())
    assert set(report["axes"]) == {"tx", "ty", "tz", "rx", "ry", "rz"}
    assert (tmp_path / "check" / "1.003000000_edges.png").stat().st_size > 5000
    assert (
        main(
            [
                "eval-refine",
                *topics,
                "--calib",
                calib,
                "--samples",
                "1",
                "--max-rot-deg",
                "0.5",
                "--max-trans-m",
                "0.02",
                "--no-single",
                "--out",
                str(tmp_path / "er"),
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "er" / "refine_metrics.json").read_text())["frames"] == 2
    assert (
        main(["refine", *topics, "--calib", calib, "--restarts", "0", "--steps", "2", "--out", str(tmp_path / "r")])
        == 0
    )
    record = json.loads((tmp_path / "r" / "T_cam_lidar.json").read_text())
    assert record["T_cam_lidar"]["child_frame"] == "velodyne" and record["refinement"]["frames"] == 2
    capsys.readouterr()
    bad = ["--bag", str(path), "--image-topic", "/camera/image_raw", "--points-topic", "/velodyne_points"]
    assert main(["check", *bad, "--calib", calib, "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "points topic /velodyne_points is not in the bag" in err[0]

"""Frames (KITTI object/raw, nuScenes, generic folders, ROS bags) and the miscalibration dataset CalibDNN trains on."""

from kcalib.data.bag import BagError, BagFrames, BagReport, open_bag, write_bag
from kcalib.data.calibration_io import (
    Calibration,
    read_calibration_file,
    read_camera,
    read_camera_and_extrinsic,
    read_extrinsic,
    read_intrinsics_and_extrinsic,
)
from kcalib.data.dataset import CalibrationDataset, collate_calibration, load_perturbations, save_perturbations
from kcalib.data.export import calibration_record, write_calibration, write_calibration_files
from kcalib.data.folder import FolderFrames, open_frames, open_image_scan_pairs, pair_by_stem, read_pcd, read_scan
from kcalib.data.frame import Frame, FrameSelection, evenly_spaced, kitti_cam2_extrinsic, repeated_scenes
from kcalib.data.kitti import (
    KittiObjectFrames,
    KittiRawFrames,
    find_kitti_raw_drive,
    read_calib_file,
    read_image,
    read_imu_to_velo,
    read_object_calib,
    read_oxts_twist,
    read_raw_calib,
    read_velodyne_bin,
    write_kitti_object,
)
from kcalib.data.nuscenes import NuScenesFrames, NuScenesKeyframe, find_nuscenes_tables, read_nuscenes_bin
from kcalib.data.resize import NetworkInputs, pad_frame, prepare_network_inputs, resize_frame
from kcalib.data.synthetic import SimulatorConfig, SyntheticFrames, split_seed

__all__ = [
    "BagError",
    "BagFrames",
    "BagReport",
    "Calibration",
    "CalibrationDataset",
    "FolderFrames",
    "Frame",
    "FrameSelection",
    "KittiObjectFrames",
    "KittiRawFrames",
    "NetworkInputs",
    "NuScenesFrames",
    "NuScenesKeyframe",
    "SimulatorConfig",
    "SyntheticFrames",
    "calibration_record",
    "collate_calibration",
    "evenly_spaced",
    "find_kitti_raw_drive",
    "find_nuscenes_tables",
    "kitti_cam2_extrinsic",
    "load_perturbations",
    "open_bag",
    "open_frames",
    "open_image_scan_pairs",
    "pad_frame",
    "pair_by_stem",
    "prepare_network_inputs",
    "read_calib_file",
    "read_calibration_file",
    "read_camera",
    "read_camera_and_extrinsic",
    "read_extrinsic",
    "read_image",
    "read_imu_to_velo",
    "read_intrinsics_and_extrinsic",
    "read_nuscenes_bin",
    "read_object_calib",
    "read_oxts_twist",
    "read_pcd",
    "read_raw_calib",
    "read_scan",
    "read_velodyne_bin",
    "repeated_scenes",
    "resize_frame",
    "save_perturbations",
    "split_seed",
    "write_bag",
    "write_calibration",
    "write_calibration_files",
    "write_kitti_object",
]

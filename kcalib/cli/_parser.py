"""The argument parser of every ``kcalib`` command."""

from __future__ import annotations

import argparse

from kcalib.cli._evaluate import cmd_eval, cmd_eval_check, cmd_eval_refine
from kcalib.cli._model import cmd_cascade, cmd_demo, cmd_synth, cmd_train
from kcalib.cli._rig import cmd_calibrate, cmd_check, cmd_refine

TRAIN_EXAMPLES = """examples:
  kcalib train --preset cpu-small --out runs/cpu-small          # simulated data, 2 CPU cores, <= 30 min
  kcalib train --preset cpu-small --out runs/cpu-small --resume # continue a killed run where it stopped
  kcalib train --preset paper --data /data/kitti/training --out runs/paper --device cuda
  torchrun --nproc_per_node=2 -m kcalib.cli train --preset cpu-small --out runs/ddp
  kcalib train --preset cpu-small --max-rot-deg 2 --max-trans-m 0.1 --init-from runs/stage0/model.pt --out runs/stage1
  kcalib train --preset cpu-small-fine --out runs/fine  # a 2nd stage: kcalib cascade A/model.pt runs/fine/model.pt
  kcalib train --preset cpu-small --set model.fusion_stage=4 --set lambda_p=0 --out runs/late-fusion  # any setting
"""


REFINE_OBJECTIVES = ("nmi", "edges", "soft_edges")  # kcalib.refine.OBJECTIVES, without importing torch to parse


CHECK_AXES = ("tx", "ty", "tz", "rx", "ry", "rz")  # kcalib.refine.AXES, likewise


VETO_RESTARTS, RESTART_POSES = 3, 40  # kcalib.refine.search's, likewise


def _add_output_options(p: argparse.ArgumentParser, default: str | None = None, what: str = "output folder") -> None:
    if default is None:
        p.add_argument("--out", required=True, help=what)
    else:
        p.add_argument("--out", default=default, help=f"{what} (default: {default})")
    p.add_argument("--force", action="store_true", help="replace existing outputs (never done without it)")


def _add_frame_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        help="a KITTI object split or raw drive, a nuScenes keyframe or release (v1.0-*), or a folder (see "
        "kcalib.data.open_frames)",
    )
    p.add_argument(
        "--ids",
        nargs="*",
        help="KITTI frame ids, or nuScenes camera names (and a release's scene names) (default: all)",
    )


def _add_truth_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", help="a KITTI object split or raw drive, a nuScenes keyframe or release, or a folder")
    p.add_argument("--calib", help="with --bag: the calibration (K and/or the true extrinsic)")
    p.add_argument(
        "--ids",
        nargs="*",
        help="KITTI frame ids, or nuScenes camera names (and a release's scene names) (default: all; the largest "
        "calibration group is used)",
    )


def _add_bag_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("ROS bags (ROS 1 .bag or a ROS 2 sqlite3/MCAP folder; read with rosbags, no ROS needed)")
    g.add_argument("--bag", help="read the frames from this bag instead of files")
    g.add_argument("--image-topic", help="sensor_msgs/Image or CompressedImage topic")
    g.add_argument("--points-topic", help="sensor_msgs/PointCloud2 topic")
    g.add_argument(
        "--camera-info-topic",
        help="sensor_msgs/CameraInfo topic for K (default: --calib's K, else the CameraInfo beside the image topic)",
    )
    g.add_argument("--tolerance-ms", type=float, default=20.0, help="largest image/scan stamp difference of a pair")
    p.add_argument(
        "--max-frames",
        type=int,
        help="keep at most this many frames of --data or pairs of --bag, spread evenly from first to last",
    )
    p.add_argument(
        "--deskew",
        action="store_true",
        help="--data is a KITTI raw drive: bring each scan to the instant of its image with the drive's OXTS "
        "velocities (not measured on a real drive here; see kcalib.data.KittiRawFrames)",
    )
    p.add_argument(
        "--lidar-elevation",
        type=float,
        default=0.0,
        metavar="DEG",
        help="raise every LiDAR point's elevation by DEG first, for a LiDAR whose beams sit too low or high "
        "(kcalib.geometry.raise_elevation; KITTI's HDL-64E is known to need about 0.205)",
    )


def _add_camera_rig_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--camera-rig",
        action="store_true",
        help="the frames are cameras of one rig around one LiDAR (e.g. a nuScenes keyframe), their camera-to-camera "
        f"poses taken from their calibrations: {what}",
    )


def _add_pictures_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--pictures",
        type=int,
        default=8,
        metavar="N",
        help=f"{what} of at most N frames, spread evenly over them (default 8; 0: none)",
    )


def _add_grid_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--grid-candidates",
        type=int,
        metavar="N",
        help="the N best poses of a 5-deg rotation grid about the start join the candidates (default: 3 when the "
        "cameras look around, with --camera-rig two cameras 90 deg or more apart, else 0; kcalib.refine.rotation_grid)",
    )


def _add_veto_restarts_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--veto-restarts",
        type=int,
        default=VETO_RESTARTS,
        metavar="N",
        help="when the frames cannot see the search result's rotation (a false maximum), ascend the "
        f"{RESTART_POSES} poses of a rotation grid about the start that every frame scores well and search again "
        "from their best ends whose rotation the frames see, up to N times "
        f"(default {VETO_RESTARTS}; each costs about the search's time again; 0: keep the start; "
        "kcalib.refine.calibrate_rig's veto_restarts)",
    )


_SEARCH_SPLIT = (
    "the local search weighs the points nearer and farther than M metres alike, a histogram each, then Z is placed "
    "on all points (kcalib.refine.calibrate_rig's range_split_m"
)
_CHECK_SPLIT = (
    "the check weighs the points nearer and farther than M metres alike, a histogram each, and scores the tz sweeps "
    "on all points (kcalib.refine.health_check's range_split_m"
)


def _add_range_split_option(p: argparse.ArgumentParser, what: str = _SEARCH_SPLIT) -> None:
    p.add_argument(
        "--range-split",
        type=float,
        metavar="M",
        help=f"with 3 or more frames, {what}; default 15; 0: one histogram)",
    )


def _add_reach_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--reach",
        nargs=2,
        type=float,
        metavar=("DEG", "M"),
        help="how far from the start the answer may lie along each axis, degrees and metres: the start's uncertainty "
        "(default 12 deg, 0.3 m: the paper's +-10 deg / +-0.25 m and a margin); a start known better deserves a "
        "smaller reach, which keeps the search off false maxima farther out (kcalib.refine.calibrate_rig's "
        "max_rot_deg, max_trans_m)",
    )


def _add_hold_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--hold",
        nargs="+",
        default=(),
        choices=("tx", "ty", "tz"),
        metavar="AXIS",
        help=f"translation axes (tx, ty, tz; camera frame, z forward) {what}",
    )


def _add_refine_options(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--refine", nargs="?", const="nmi", choices=REFINE_OBJECTIVES, help=f"{what}; default nmi")
    p.add_argument("--refine-steps", type=int, default=40, help="optimiser steps per coarse-to-fine scale")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of every ``kcalib`` command."""
    parser = argparse.ArgumentParser(prog="kcalib", description="CalibDNN LiDAR-camera extrinsic calibration.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "train",
        help="train a CalibDNN model",
        epilog=TRAIN_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--preset",
        default="cpu-small",
        help="paper, cpu-small (default), cpu-small-fine (a second cascade stage) or cpu-small-late",
    )
    p.add_argument("--out", required=True, help="output folder (metrics.csv, last.pt, model.pt)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    p.add_argument("--data", help='"synthetic", a KITTI object split, or a folder (see kcalib.data.FolderFrames)')
    p.add_argument("--epochs", type=int)
    p.add_argument("--samples-per-epoch", type=int)
    p.add_argument("--num-scenes", type=int, help="simulated training scenes")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--weight-decay", type=float, help="L2 regularisation (the paper uses it on RELLIS-3D)")
    p.add_argument("--max-rot-deg", type=float, help="miscalibration range, degrees per rotation-vector component")
    p.add_argument("--max-trans-m", type=float, help="miscalibration range, metres per translation component")
    p.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--init-from", help="initialise the weights from this model checkpoint (cascade stages)")
    p.add_argument("--seed", type=int)
    p.add_argument("--device", help="cpu, cuda or auto")
    p.add_argument("--workers", type=int, help="DataLoader workers")
    p.add_argument("--checkpoint-every", type=int, help="also checkpoint every N steps")
    p.add_argument("--max-steps", type=int, help="stop after this many optimizer steps in total")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override any setting of kcalib.train.TrainConfig, or model.<setting> of CalibDNNConfig "
        "(value as JSON); repeatable",
    )
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "eval",
        help="evaluate a model on a fixed test set (paper metrics, JSON/CSV, figures)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""examples:
  kcalib eval --out runs/eval-sim                                  # shipped checkpoint, 200 simulated samples
  kcalib eval --data ../shared/data/kitti_object/training --samples 70 --out runs/eval-kitti
  kcalib eval --model runs/cpu-small/model.pt --perturbations runs/eval-sim/perturbations.csv --out runs/eval2
  kcalib eval --model kcalib/checkpoints/cpu-small.pt --refine --out runs/eval-sim-refined   # network, then NMI
  kcalib eval --model kcalib/checkpoints/cpu-small.pt --refine --no-network --out runs/eval-sim-nmi   # NMI alone
""",
    )
    p.add_argument("--model", help="CalibDNN or Cascade checkpoint (default: the shipped cpu-small model)")
    p.add_argument("--data", default="synthetic", help='"synthetic" (held-out scenes), a KITTI split or a folder')
    p.add_argument("--scenes", type=int, default=40, help="simulated test scenes")
    p.add_argument("--samples", type=int, default=200, help="test pairs (frames taken in turn)")
    p.add_argument("--perturbations", help="CSV of fixed perturbations (as written by a previous eval)")
    p.add_argument("--max-rot-deg", type=float, default=10.0)
    p.add_argument("--max-trans-m", type=float, default=0.25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=4)
    _add_refine_options(p, "after the network, refine each sample on its own frame (no training)")
    p.add_argument(
        "--refine-scales",
        type=float,
        nargs="+",
        default=[4.0, 2.0, 1.0],
        help="coarse-to-fine smoothing, pixels (fine: the network estimate is close)",
    )
    p.add_argument(
        "--no-network",
        action="store_true",
        help="with --refine: refine from the perturbed start (--model sets the input size)",
    )
    _add_output_options(p)
    p.set_defaults(func=cmd_eval)

    raw = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser(
        "demo",
        help="calibrate a simulated, randomly miscalibrated rig: the shipped model on one frame, then the rig search",
        epilog="example:\n  kcalib demo --seed 3 --out demo",
        formatter_class=raw,
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model", help="CalibDNN or cascade checkpoint (default: the shipped model)")
    p.add_argument(
        "--frames",
        type=int,
        default=4,
        help="simulated frames of one rig for the rig calibration (kcalib.refine.calibrate_rig, the network's "
        "estimates among its candidates); 0: the network alone (default: 4)",
    )
    _add_output_options(p, "kcalib-demo")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "calibrate",
        help="calibrate your own frame(s)",
        formatter_class=raw,
        epilog="""examples:
  kcalib calibrate --image 000001.png --points 000001.bin --calib calib/000001.txt --out result
  kcalib calibrate --image images/ --points scans/ --calib calib.yaml --init T_init.json --out results
  kcalib calibrate --image images/ --points scans/ --calib calib.yaml --per-frame --out per-frame
  kcalib calibrate --data ../shared/data/nuscenes_keyframe --camera-rig --out rig   # six cameras, one LiDAR
  kcalib calibrate --data 2011_09_26/2011_09_26_drive_0005_sync --max-frames 20 --out drive5   # KITTI raw drive
  kcalib calibrate --bag run.bag --image-topic /camera/image_raw --points-topic /velodyne_points \\
      --init T_init.yaml --max-frames 20 --out result          # K from the bag's /camera/camera_info

A folder of frames (or a bag) gives one extrinsic for the rig (T_cam_lidar.json/.yaml/.txt), the ROS commands and
URDF joint that publish it (T_cam_lidar_ros.txt), the health check of it (check.json, check.png) and an overlay
and an edge picture of up to 8 frames (--pictures).
""",
    )
    p.add_argument("--image", help="image file, or a folder of images")
    p.add_argument("--points", help="scan (.bin/.npy/.pcd/.ply), or a folder of scans (matched by name)")
    p.add_argument(
        "--data",
        help="instead of --image/--points/--calib: a KITTI object split or raw drive, a folder of frames, a "
        "nuScenes keyframe or a nuScenes release (v1.0-* tables and samples/), whose calibration is the start",
    )
    p.add_argument(
        "--ids",
        nargs="*",
        help="with --data: KITTI frame ids, or nuScenes camera names (and a release's scene names) (default: all)",
    )
    _add_camera_rig_option(p, "with --data, one extrinsic (the first camera's; --init) is searched")
    p.add_argument(
        "--calib",
        help="K and T_cam_lidar: KITTI object/raw .txt, K:/D:/T: text, or JSON/YAML (see kcalib.data.calibration_io);"
        " or a calib/ folder with one file per frame, matched by name (with --bag: optional, K and/or the start)",
    )
    p.add_argument("--init", help="initial T_cam_lidar (JSON/YAML/KITTI txt); default: the one in --calib")
    p.add_argument("--model")
    p.add_argument(
        "--per-frame",
        action="store_true",
        help="the network's estimate for every frame on its own, instead of one extrinsic for the rig",
    )
    p.add_argument("--no-network", action="store_true", help="search from --init alone (no network candidates)")
    _add_grid_option(p)
    _add_veto_restarts_option(p)
    _add_hold_option(p, "kept at --init's value, e.g. a lever arm measured on the rig; the rest is searched")
    _add_reach_option(p)
    _add_range_split_option(p)
    p.add_argument(
        "--restarts",
        type=int,
        default=0,
        metavar="N",
        help="N extra runs of the local search, each with its own draws; the best end by the search's score is kept "
        "(each costs about the search's time again; kcalib.refine.calibrate_rig's restarts)",
    )
    _add_pictures_option(p, "the overlay and edge pictures (the frames that score the result below the start first)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search")
    _add_output_options(p, "kcalib-calibration")
    _add_bag_options(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser(
        "check",
        help="is this extrinsic right? the score around it along each axis, with a verdict",
        formatter_class=raw,
        epilog="""examples:
  kcalib check --data ../shared/data/kitti_object/training --ids 000001 000002 000003 --out check
  kcalib check --data my_rig_folder --calib result/T_cam_lidar.json --out check
  kcalib check --image images/ --points scans/ --calib result/T_cam_lidar.yaml --out check   # K and T in --calib
  kcalib check --bag run_ros2/ --image-topic /cam/image --points-topic /points --calib result/T_cam_lidar.yaml \\
      --max-frames 10 --out check
""",
    )
    _add_frame_options(p)
    p.add_argument("--image", help="instead of --data: an image file, or a folder of images (with --points, --calib)")
    p.add_argument("--points", help="with --image: a scan, or a folder of scans (matched by name)")
    p.add_argument(
        "--calib",
        help="T_cam_lidar to check (JSON/YAML/KITTI txt); default: the data's calibration; with --image/--points the "
        "calibration file (K, lens and the extrinsic to check) or a calib/ folder, as kcalib calibrate takes it",
    )
    p.add_argument("--blur", type=float, default=1.0, help="image blur of the check, pixels")
    p.add_argument(
        "--elevation-profile",
        action="store_true",
        help="also score LiDAR elevation offsets of -0.6..0.6 deg, each at its own best extrinsic nearby "
        "(kcalib.refine.elevation_profile; for cameras that look around, --camera-rig; about 1 s per offset)",
    )
    _add_range_split_option(p, _CHECK_SPLIT)
    _add_camera_rig_option(p, "checked as one extrinsic, the first camera's (--calib)")
    _add_pictures_option(p, "the edge pictures")
    _add_output_options(p, "kcalib-check")
    _add_bag_options(p)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser(
        "refine",
        help="refine an extrinsic over frames that share it (no training)",
        formatter_class=raw,
        epilog="""examples:
  kcalib refine --data ../shared/data/kitti_object/training --ids 000001 000002 000003 --init T.json --out r
  kcalib refine --data my_rig_folder --model runs/cpu-small/model.pt --out r   # CalibDNN first, then refine
""",
    )
    _add_frame_options(p)
    p.add_argument("--init", help="initial T_cam_lidar (JSON/YAML/KITTI txt); default: the data's calibration")
    p.add_argument("--calib", help="with --bag: a calibration file with K and/or the starting extrinsic")
    p.add_argument("--model", help="run this CalibDNN on every frame first and refine from its best estimate")
    p.add_argument("--objective", default="nmi", choices=REFINE_OBJECTIVES)
    p.add_argument("--restarts", type=int, default=2, help="extra perturbed starts (their spread is reported)")
    p.add_argument("--steps", type=int, default=40, help="optimiser steps per coarse-to-fine scale")
    _add_output_options(p, "kcalib-refinement")
    _add_bag_options(p)
    p.set_defaults(func=cmd_refine)

    p = sub.add_parser(
        "eval-refine",
        help="measure refinement on fixed miscalibrations of one calibration",
        formatter_class=raw,
        epilog="""examples:
  kcalib eval-refine --data ../shared/data/kitti_object/training --ids 000001 000002 000003 000004 000005 \\
      --samples 8 --max-rot-deg 2 --max-trans-m 0.1 --out runs/dev-small          # the fixed protocol, small start
  kcalib eval-refine --data ../shared/data/kitti_object/training --out runs/refine-small
  kcalib eval-refine --data ../shared/data/kitti_object/training --max-rot-deg 10 --max-trans-m 0.25 \\
      --model runs/cpu-small/model.pt --out runs/refine-paper
  kcalib eval-refine --bag run.bag --image-topic /cam/image --points-topic /points --calib truth.yaml \\
      --max-frames 6 --out runs/refine-bag                     # --calib: the extrinsic taken as the truth
  kcalib eval-refine --data ../shared/data/nuscenes_keyframe --camera-rig --samples 8 --out runs/refine-nuscenes
""",
    )
    _add_truth_options(p)
    p.add_argument(
        "--method",
        default="rig",
        choices=("rig", "ascent"),
        help="rig: kcalib.refine.calibrate_rig (default); ascent: gradient ascent (kcalib.refine.refine)",
    )
    p.add_argument("--samples", type=int, default=10)
    p.add_argument("--max-rot-deg", type=float, default=2.0)
    p.add_argument("--max-trans-m", type=float, default=0.1)
    p.add_argument("--objective", default="nmi", choices=REFINE_OBJECTIVES)
    p.add_argument(
        "--restarts",
        type=int,
        default=0,
        help="extra runs: of the local search from the winning candidate (rig; calibrate_rig's restarts), or extra "
        "perturbed starts (refine)",
    )
    p.add_argument("--steps", type=int, default=40, help="optimiser steps per coarse-to-fine scale")
    p.add_argument("--model", help="start from this CalibDNN's per-frame estimates")
    p.add_argument("--no-single", action="store_true", help="skip the single-frame refinements")
    _add_grid_option(p)
    _add_veto_restarts_option(p)
    _add_hold_option(p, "taken as known: every start has the truth's value there, and the calibration holds it")
    _add_reach_option(p)
    _add_range_split_option(p)
    _add_camera_rig_option(p, "one unknown, the first camera's extrinsic")
    p.add_argument("--seed", type=int, default=0)
    _add_output_options(p)
    _add_bag_options(p)
    p.set_defaults(func=cmd_eval_refine)

    p = sub.add_parser(
        "eval-check",
        help="does kcalib check tell the true calibration from one moved along an axis?",
        formatter_class=raw,
        epilog="""examples:
  kcalib eval-check --data ../shared/data/kitti_object/training --ids 000001 000002 000003 000004 000005 --out ec
  kcalib eval-check --bag run.bag --image-topic /cam/image --points-topic /points --calib truth.yaml --out ec
""",
    )
    _add_truth_options(p)
    p.add_argument("--rot-deg", type=float, default=1.0, help="rotation move per axis, degrees")
    p.add_argument("--trans-m", type=float, default=0.05, help="translation move per axis, metres")
    p.add_argument("--blur", type=float, default=1.0, help="image blur of the check, pixels")
    p.add_argument("--axes", nargs="+", default=list(CHECK_AXES), choices=CHECK_AXES, help="axes to move (default all)")
    _add_range_split_option(p, _CHECK_SPLIT)
    _add_camera_rig_option(p, "the first camera's extrinsic is moved")
    p.add_argument("--seed", type=int, default=0)
    _add_output_options(p)
    _add_bag_options(p)
    p.set_defaults(func=cmd_eval_check)

    p = sub.add_parser(
        "cascade",
        help="join trained models into one cascade checkpoint (applied in the given order)",
        formatter_class=raw,
        epilog="""example:
  kcalib cascade runs/stage0/model.pt runs/stage1/model.pt --out runs/cascade.pt
  kcalib eval --model runs/cascade.pt --out runs/eval-cascade
""",
    )
    p.add_argument("stages", nargs="+", help="CalibDNN checkpoints (model.pt or last.pt), largest range first")
    _add_output_options(p, what="cascade checkpoint to write")
    p.set_defaults(func=cmd_cascade)

    p = sub.add_parser(
        "synth",
        help="write simulated frames in the KITTI object layout",
        formatter_class=raw,
        epilog="example:\n  kcalib synth --frames 10 --out sim/training",
    )
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--image-size", type=int, nargs=2, default=(375, 1242), metavar=("H", "W"))
    _add_output_options(p)
    p.set_defaults(func=cmd_synth)
    return parser

"""Calibrate KITTI frames through the Python API, as another PyTorch project would.

Usage:
    python examples/calibrate_kitti.py [--split ../shared/data/kitti_object/training]
        [--ids 000001 000002 000003 000004 000005] [--model CKPT] [--seed 0]

Loads the frames with ``kcalib.data`` and perturbs their true ``T_cam_lidar`` with a random +-10 deg / +-0.25 m
miscalibration. Then, as the paper does, ``CalibDNN.calibrate`` (the shipped checkpoint by default) on the first
frame: the model was trained on simulated scenes only, and on real frames its rotation comes closer while its
translation does not. Then ``kcalib.refine.calibrate_rig`` over all the frames, with the network's estimate on each
among its candidates: one extrinsic for the rig, translation included (on the 5 default frames from seed 0: 0.17
deg / 2.4 cm from 10.3 deg / 26 cm; the network alone 7.2 deg / 26.9 cm there). Prints the errors of the start and
of both.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

import kcalib
from kcalib.data import KittiObjectFrames
from kcalib.geometry import pose_errors, random_miscalibration
from kcalib.models import DEFAULT_MODEL
from kcalib.refine import calibrate_rig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    default_split = Path(__file__).resolve().parents[2] / "shared/data/kitti_object/training"
    parser.add_argument("--split", type=Path, default=default_split)
    parser.add_argument("--ids", nargs="+", default=["000001", "000002", "000003", "000004", "000005"])
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    source = KittiObjectFrames(args.split, ids=args.ids)
    frames = [source[i] for i in range(len(source))]  # frames of one calibration (one recording day)
    frame = frames[0]
    model = kcalib.CalibDNN.load(args.model)
    T_rand = random_miscalibration(1, 10.0, 0.25, generator=torch.Generator().manual_seed(args.seed))[0]
    T_init = T_rand @ frame.T_cam_lidar  # T_cam_lidar maps LiDAR points into the camera frame
    T_net = model.calibrate(frame.image, frame.points, frame.K, T_init)
    rig = calibrate_rig(frames, T_init, model=model, check=False)
    for label, T in (
        ("start", T_init),
        (f"network on {frame.name}", T_net),
        (f"rig, {len(frames)} frames", rig.T_cam_lidar),
    ):
        e = pose_errors(T[None], frame.T_cam_lidar[None])
        print(
            f"{label:>26}: rotation {float(e.angle):5.2f} deg (roll {float(e.roll):.2f}, pitch {float(e.pitch):.2f}, "
            f"yaw {float(e.yaw):.2f}), translation {100 * float(e.translation):5.1f} cm (X {100 * float(e.x):.1f}, "
            f"Y {100 * float(e.y):.1f}, Z {100 * float(e.z):.1f})"
        )
    print(f"rig calibration: {rig.winner}, {rig.seconds:.1f} s")


if __name__ == "__main__":
    main()

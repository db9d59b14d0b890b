"""Calibrate one KITTI frame through the Python API, as another PyTorch project would.

Usage:
    python examples/calibrate_kitti.py [--split ../shared/data/kitti_object/training] [--id 000001] [--model CKPT]

Loads the frame with ``kcalib.data``, perturbs its true ``T_cam_lidar`` with a random +-10 deg / +-0.25 m
miscalibration, runs ``CalibDNN.calibrate`` (the shipped checkpoint by default) and prints the errors before and
after. The shipped model was trained on simulated scenes only: on real frames expect it to do poorly.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

import kcalib
from kcalib.data import KittiObjectFrames
from kcalib.geometry import pose_errors, random_miscalibration
from kcalib.models import DEFAULT_MODEL


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    default_split = Path(__file__).resolve().parents[2] / "shared/data/kitti_object/training"
    parser.add_argument("--split", type=Path, default=default_split)
    parser.add_argument("--id", default="000001")
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    frame = KittiObjectFrames(args.split, ids=[args.id])[0]
    model = kcalib.CalibDNN.load(args.model)
    T_rand = random_miscalibration(1, 10.0, 0.25, generator=torch.Generator().manual_seed(args.seed))[0]
    T_init = T_rand @ frame.T_cam_lidar  # T_cam_lidar maps LiDAR points into the camera frame
    T_pred = model.calibrate(frame.image, frame.points, frame.K, T_init)
    for label, T in (("before", T_init), ("after", T_pred)):
        e = pose_errors(T[None], frame.T_cam_lidar[None])
        print(
            f"{label:>6}: rotation {float(e.angle):5.2f} deg (roll {float(e.roll):.2f}, pitch {float(e.pitch):.2f}, "
            f"yaw {float(e.yaw):.2f}), translation {100 * float(e.translation):5.1f} cm"
        )


if __name__ == "__main__":
    main()

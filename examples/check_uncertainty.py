"""Is the check's per-axis uncertainty as large as the rig result's actual error?

Frames that share one calibration are calibrated as one rig (:func:`kcalib.refine.calibrate_rig`, with its health
check) from seeded starts, as ``kcalib eval-refine`` draws them. For every run and every axis the actual error of the
result (:func:`kcalib.geometry.extrinsic_change` from the truth to the result: cm, deg along the camera axes) is
divided by the uncertainty reported for that axis (:attr:`RigCalibration.uncertainty`), and by the check's spread with
the other axes held. A calibrated uncertainty would give ratios around 1 and few above 2.

    python examples/check_uncertainty.py --data ../shared/data/kitti_object/training \\
        --ids 000001 000002 000003 000004 000005 --samples 8     # about 1.5 minutes on 2 cores
    python examples/check_uncertainty.py --data ../shared/data/nuscenes_keyframe --camera-rig  # six cameras, one LiDAR
"""

from __future__ import annotations

import argparse
import statistics

import torch

from kcalib.data import open_frames
from kcalib.eval import group_by_calibration
from kcalib.geometry import extrinsic_change, random_miscalibration
from kcalib.refine import AXES, RigCalibration, calibrate_rig, camera_rig


def error_ratios(result: RigCalibration, T_true: torch.Tensor) -> dict[str, tuple[float, float, float]]:
    """``axis -> (error, uncertainty, with the other axes held)`` of one result against the truth (cm, deg)."""
    error = extrinsic_change(T_true, result.T_cam_lidar)
    return {axis: (error[axis], result.uncertainty[axis], result.check.axes[axis].uncertainty) for axis in AXES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--ids", nargs="+")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--max-rot-deg", type=float, default=2.0)
    parser.add_argument("--max-trans-m", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--camera-rig", action="store_true", help="the frames are cameras around one LiDAR (errors: the first camera's)"
    )
    args = parser.parse_args()
    source = open_frames(args.data, ids=args.ids)
    frames = [source[i] for i in range(len(source))]
    mounts = None
    if args.camera_rig:
        mounts, T_true = camera_rig(frames)
    else:
        frames = max(group_by_calibration(frames), key=len)
        T_true = frames[0].T_cam_lidar
    starts = random_miscalibration(
        args.samples, args.max_rot_deg, args.max_trans_m, torch.Generator().manual_seed(args.seed)
    )
    print(f"{len(frames)} frames, {args.samples} starts within +-{args.max_rot_deg} deg / +-{args.max_trans_m} m")
    print("run  " + "  ".join(f"{axis:>13}" for axis in AXES) + "   (error / uncertainty, cm or deg)")
    ratios: dict[str, list[float]] = {axis: [] for axis in AXES}
    held: dict[str, list[float]] = {axis: [] for axis in AXES}
    for i in range(args.samples):
        result = calibrate_rig(frames, starts[i] @ T_true, mounts=mounts, seed=args.seed + i)
        pairs = error_ratios(result, T_true)
        print(f"{i:3d}  " + "  ".join(f"{e:+6.2f}/{u:<6.2f}" for e, u, _ in pairs.values()))
        for axis, (e, u, u_held) in pairs.items():
            ratios[axis].append(abs(e) / max(u, 1e-9))
            held[axis].append(abs(e) / max(u_held, 1e-9))
    for name, values in (("the uncertainty reported", ratios), ("the spread with the other axes held", held)):
        print(f"{name}: median of abs(error) / uncertainty, and the runs where it exceeds 2:")
        print("     " + "  ".join(f"{statistics.median(v):13.2f}" for v in values.values()))
        print("     " + "  ".join(f"{sum(r > 2 for r in v):13d}" for v in values.values()))


if __name__ == "__main__":
    main()

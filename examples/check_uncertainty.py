"""Is the check's per-axis uncertainty as large as the rig result's actual error?

Frames that share one calibration are calibrated as one rig (:func:`kcalib.refine.calibrate_rig`, with its health
check) from seeded starts, as ``kcalib eval-refine`` draws them. For every run and every axis the actual error of the
result (:func:`kcalib.geometry.extrinsic_change` from the truth to the result: cm, deg along the camera axes) is
divided by the check's uncertainty for that axis. A calibrated uncertainty would give ratios around 1 and few above 2.

    python examples/check_uncertainty.py --data ../shared/data/kitti_object/training \\
        --ids 000001 000002 000003 000004 000005 --samples 8     # about 1.5 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import statistics

import torch

from kcalib.data import open_frames
from kcalib.eval import group_by_calibration
from kcalib.geometry import extrinsic_change, random_miscalibration
from kcalib.refine import AXES, RigCalibration, calibrate_rig


def error_ratios(result: RigCalibration, T_true: torch.Tensor) -> dict[str, tuple[float, float]]:
    """``axis -> (error, uncertainty)`` of one result against the truth (cm for translations, deg for rotations)."""
    error = extrinsic_change(T_true, result.T_cam_lidar)
    return {axis: (error[axis], result.uncertainty[axis]) for axis in AXES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--ids", nargs="+")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--max-rot-deg", type=float, default=2.0)
    parser.add_argument("--max-trans-m", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    source = open_frames(args.data, ids=args.ids)
    frames = max(group_by_calibration([source[i] for i in range(len(source))]), key=len)
    T_true = frames[0].T_cam_lidar
    starts = random_miscalibration(
        args.samples, args.max_rot_deg, args.max_trans_m, torch.Generator().manual_seed(args.seed)
    )
    print(f"{len(frames)} frames, {args.samples} starts within +-{args.max_rot_deg} deg / +-{args.max_trans_m} m")
    print("run  " + "  ".join(f"{axis:>13}" for axis in AXES) + "   (error / uncertainty, cm or deg)")
    ratios: dict[str, list[float]] = {axis: [] for axis in AXES}
    for i in range(args.samples):
        result = calibrate_rig(frames, starts[i] @ T_true, seed=args.seed + i)
        pairs = error_ratios(result, T_true)
        print(f"{i:3d}  " + "  ".join(f"{e:+6.2f}/{u:<6.2f}" for e, u in pairs.values()))
        for axis, (e, u) in pairs.items():
            ratios[axis].append(abs(e) / max(u, 1e-9))
    print("median of abs(error) / uncertainty, and the runs where it exceeds 2:")
    print("     " + "  ".join(f"{statistics.median(v):13.2f}" for v in ratios.values()))
    print("     " + "  ".join(f"{sum(r > 2 for r in v):13d}" for v in ratios.values()))


if __name__ == "__main__":
    main()

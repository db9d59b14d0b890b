"""Time one rig calibration from 6 KITTI frames: kcalib.refine.calibrate_rig against the gradient-ascent baseline.

Both start from the same paper-range perturbation (+-10 deg / +-0.25 m) with the default network's per-frame estimates
as candidates, in the same process. Prints a table (seconds, ratio, errors) and optionally writes JSON.

    python benchmarks/calibrate_rig.py [--repeats 3] [--restarts N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from kcalib.data import KittiObjectFrames
from kcalib.geometry import pose_errors, random_miscalibration
from kcalib.models import load_default_model
from kcalib.refine import calibrate_and_refine, calibrate_rig

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_object" / "training"
IDS = ["000001", "000002", "000003", "000004", "000005", "000114"]  # one rig (2011_09_26)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DATA))
    parser.add_argument("--repeats", type=int, default=3, help="perturbations timed (seeds 0..N-1)")
    parser.add_argument("--restarts", type=int, default=0, help="calibrate_rig's extra local searches")
    parser.add_argument("--json")
    args = parser.parse_args()
    source = KittiObjectFrames(args.data, ids=IDS)
    frames = [source[i] for i in range(len(source))]
    model = load_default_model()
    T_gt = frames[0].T_cam_lidar
    T_rand = random_miscalibration(args.repeats, 10.0, 0.25, torch.Generator().manual_seed(0))
    rig = "calibrate_rig" + (f" (restarts={args.restarts})" if args.restarts else "")
    rows = {rig: [], "calibrate_and_refine (baseline)": []}
    errors = {k: [] for k in rows}
    for i in range(args.repeats):
        T_init = T_rand[i] @ T_gt
        for name in rows:
            start = time.perf_counter()
            if name == rig:
                T = calibrate_rig(frames, T_init, model=model, check=False, restarts=args.restarts).T_cam_lidar
            else:
                T = calibrate_and_refine(model, frames, T_init).T_cam_lidar
            rows[name].append(time.perf_counter() - start)
            e = pose_errors(T[None], T_gt[None])
            errors[name].append((float(e.angle), 100 * float(e.translation)))
    base = statistics.median(rows["calibrate_and_refine (baseline)"])
    print(
        f"{len(frames)} KITTI frames, {args.repeats} starts within +-10 deg / +-0.25 m, torch threads "
        f"{torch.get_num_threads()}"
    )
    print(f"{'method':<34} {'median s':>9} {'ratio':>6} {'mean angle deg':>15} {'mean trans cm':>14}")
    report = {}
    for name, seconds in rows.items():
        median = statistics.median(seconds)
        angle = statistics.mean(a for a, _ in errors[name])
        trans = statistics.mean(t for _, t in errors[name])
        print(f"{name:<34} {median:9.2f} {median / base:6.2f} {angle:15.2f} {trans:14.2f}")
        report[name] = {"median_s": median, "seconds": seconds, "mean_angle_deg": angle, "mean_translation_cm": trans}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

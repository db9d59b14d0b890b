"""Time RigObjective.scores on 5 KITTI frames: poses scored a few dozen at a time against all in one batch.

The health check scores 41-pose sweeps and 441-pose pair grids, the search 24-48-pose populations, on about 24k
points per frame. ``RigObjective.scores`` splits the poses so that poses x points stays within
``kcalib.refine.rig_objective.POSE_POINT_BUDGET``; the baseline is the same call with no limit (one batch), in the
same process. The scores are the same to the last bit (tested in tests/refine/test_rig_objective.py).

    python benchmarks/rig_objective.py [--repeats 5] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from _common import timed_ms

import kcalib.refine.rig_objective as rig_objective
from kcalib.data import KittiObjectFrames
from kcalib.refine import RigObjective
from kcalib.refine.landscape import perturb

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_object" / "training"
IDS = ["000001", "000002", "000003", "000004", "000005"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DATA))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json")
    args = parser.parse_args()
    source = KittiObjectFrames(args.data, ids=IDS)
    frames = [source[i] for i in range(len(source))]
    T = frames[0].T_cam_lidar.float()
    objective = RigObjective(frames, T, margin_deg=4.0)
    points = sum(p.shape[1] for p, _ in objective._active) // len(frames)
    generator = torch.Generator().manual_seed(0)
    device = torch.device("cpu")
    budget = rig_objective.POSE_POINT_BUDGET
    print(f"{len(frames)} KITTI frames, {points} points per frame in view, torch threads {torch.get_num_threads()}")
    print(f"{'poses':>6} {'chunked ms':>11} {'one batch ms':>13} {'ratio':>6}")
    report = {}
    for count in (24, 48, 121, 441):
        xi = torch.randn(count, 6, generator=generator, dtype=torch.float64) * torch.tensor([0.05] * 3 + [0.02] * 3)
        poses = perturb(T, xi)

        def run(poses: torch.Tensor = poses) -> None:
            with torch.no_grad():
                objective.scores(poses, 1.0)

        rig_objective.POSE_POINT_BUDGET = budget
        chunked = timed_ms(run, device, args.repeats)
        rig_objective.POSE_POINT_BUDGET = 10**15
        whole = timed_ms(run, device, args.repeats)
        rig_objective.POSE_POINT_BUDGET = budget
        print(f"{count:6d} {chunked:11.1f} {whole:13.1f} {chunked / whole:6.2f}")
        report[count] = {"chunked_ms": chunked, "one_batch_ms": whole}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

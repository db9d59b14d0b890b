"""Is a translation error visible at the network's input size? Sweep one axis and score it without training.

Usage:
    python examples/offset_sweep.py [--frames 12] [--axis x|y|z] [--image-size 96 320] [--max-offset 0.3]

Takes held-out simulated scenes (the ``kcalib eval`` test scenes, seeds 2,000,000+) at the given size, moves the true
extrinsic along one camera axis by ``-max_offset..max_offset`` metres and scores each offset with the training-free
edge objective of :mod:`kcalib.refine` (LiDAR depth-discontinuity points sampled on the image's Canny distance map,
1 px scale). Prints, per frame, the offset that scores best, and the best offset of the summed score: when it lies
near 0 on single frames, the translation of that axis is recoverable from one image and scan at this size, and a
network that does not learn it fails for its own reasons.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from kcalib.data import SimulatorConfig, SyntheticFrames, split_seed
from kcalib.geometry import vec_to_transform
from kcalib.refine.objectives import prepare_frame, score

AXES = ("x", "y", "z")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--axis", choices=AXES, default="x")
    parser.add_argument("--image-size", type=int, nargs=2, default=(96, 320), metavar=("H", "W"))
    parser.add_argument("--max-offset", type=float, default=0.3, help="metres")
    parser.add_argument("--steps", type=int, default=25, help="offsets in the sweep (odd keeps 0 in it)")
    args = parser.parse_args()
    if args.frames < 1 or args.steps < 3 or args.max_offset <= 0:
        parser.error("--frames >= 1, --steps >= 3 and --max-offset > 0 are required")
    size = tuple(args.image_size)
    scenes = SyntheticFrames(
        args.frames,
        seed=split_seed("test"),  # the scenes of `kcalib eval` on simulated data
        config=SimulatorConfig.kitti_like(size),
    )
    offsets = np.linspace(-args.max_offset, args.max_offset, args.steps)
    axis = AXES.index(args.axis)
    total = np.zeros(len(offsets))
    best = []
    for index in range(args.frames):
        frame = scenes[index]
        objective = prepare_frame(frame, canny_sigma=1.0)
        scores = []
        for offset in offsets:
            shift = torch.zeros(3, dtype=frame.T_cam_lidar.dtype)
            shift[axis] = float(offset)
            T = vec_to_transform(torch.zeros_like(shift), shift) @ frame.T_cam_lidar
            scores.append(float(score(objective, T, "edges", 1.0)))
        total += np.asarray(scores)
        best.append(offsets[int(np.argmax(scores))])
    step_cm = 100 * (offsets[1] - offsets[0])
    print(
        f"{args.axis.upper()} offsets -{100 * args.max_offset:.0f}..{100 * args.max_offset:.0f} cm in steps of "
        f"{step_cm:.1f} cm at {size[0]}x{size[1]}, edge objective"
    )
    print("best offset per frame (cm): " + " ".join(f"{100 * b:+.1f}" for b in best))
    near = sum(abs(b) <= step_cm / 100 + 1e-9 for b in best)
    print(
        f"best offset of the summed score: {100 * offsets[int(np.argmax(total))]:+.1f} cm; "
        f"frames within one step of 0: {near}/{args.frames}"
    )


if __name__ == "__main__":
    main()

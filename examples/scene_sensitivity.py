"""Compare how much simulated and real depth maps say about each pose axis (see ``kcalib.eval.pose_sensitivity``).

Usage:
    python examples/scene_sensitivity.py [--kitti ../shared/data/kitti_object/training] [--sim-frames 20]

Prints, for each axis, the mean fraction of depth-map pixels (96x320, densified as the network sees them) whose
depth changes by more than 5% under a 1 deg or 12.5 cm error, for simulated scenes and for the real frames of a
KITTI object-layout folder (skipped when the folder is missing).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from kcalib.data import KittiObjectFrames, SimulatorConfig, SyntheticFrames
from kcalib.eval.sensitivity import AXES, pose_sensitivity


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--kitti", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/kitti_object/training"
    )
    parser.add_argument("--sim-frames", type=int, default=20)
    parser.add_argument("--image-size", type=int, nargs=2, default=(96, 320), metavar=("H", "W"))
    args = parser.parse_args()
    size = tuple(args.image_size)
    rows = {}
    # The training runs' validation scenes (seeds 1,000,000+).
    sim = SyntheticFrames(args.sim_frames, seed=1_000_000, config=SimulatorConfig.kitti_like(size))
    rows[f"simulated ({args.sim_frames} scenes)"] = pose_sensitivity(sim, size)
    if args.kitti.is_dir():
        real = KittiObjectFrames(args.kitti)
        rows[f"KITTI ({len(real)} frames)"] = pose_sensitivity(real, size)
    else:
        print(f"no KITTI folder at {args.kitti}; simulated scenes only")
    print(f"{'pixels changed > 5%':<24}" + "".join(f"{axis:>8}" for axis in AXES))
    for name, values in rows.items():
        print(f"{name:<24}" + "".join(f"{100 * values[axis]:7.1f}%" for axis in AXES))


if __name__ == "__main__":
    main()

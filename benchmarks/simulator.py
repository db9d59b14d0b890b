"""Time the street-scene simulator per frame (camera image + HDL-64E-like scan).

Usage:
    python benchmarks/simulator.py [--frames 5] [--json FILE]

There is no external baseline; the goal of issue 3 is <= 150 ms per frame on the 2-core CPU.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from kcalib.data import SyntheticFrames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--json", help="write the results to this JSON file (never overwritten)")
    args = parser.parse_args()
    frames = SyntheticFrames(args.frames + 1, seed=0)
    frames[0]  # warm-up (texture loading)
    times, points = [], []
    for i in range(1, args.frames + 1):
        start = time.perf_counter()
        frame = frames[i]
        times.append((time.perf_counter() - start) * 1e3)
        points.append(frame.points.shape[0])
    result = {
        "device": "cpu",
        "median_ms": statistics.median(times),
        "points": statistics.median(points),
        "goal_ms": 150.0,
        "threads": torch.get_num_threads(),
    }
    print(
        f"simulator, 1242x375 image + 64-beam scan: median {result['median_ms']:.0f} ms/frame "
        f"({result['points']:.0f} points), goal {result['goal_ms']:.0f} ms"
    )
    if args.json:
        with open(args.json, "x") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()

"""Time reading N image/scan pairs from ROS bags against reading the same frames from files (PNG + KITTI .bin).

The frames are the 6 KITTI frames of ``../shared/data`` repeated to N pairs, written once to a folder (what
:class:`kcalib.data.FolderFrames` reads) and to a ROS 1 bag, a ROS 2 sqlite3 bag, a ROS 2 MCAP bag (raw rgb8
images) and an MCAP bag of PNG ``CompressedImage`` messages, in a temporary folder. Each reader is timed from
opening to the last :class:`kcalib.data.Frame`, in the same process; the ratio is bag time / folder time (the
goal: <= 2).

    python benchmarks/read_bag.py [--pairs 100] [--repeats 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from skimage import io

from kcalib.data import BagFrames, FolderFrames, KittiObjectFrames, write_bag

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_object" / "training"
IDS = ["000001", "000002", "000003", "000004", "000005", "000114"]


def _write_folder(root: Path, frames) -> None:
    (root / "images").mkdir(parents=True)
    (root / "points").mkdir()
    for i, frame in enumerate(frames):
        pixels = (frame.image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        io.imsave(root / "images" / f"{i:06d}.png", pixels, check_contrast=False)
        frame.points.numpy().astype(np.float32).tofile(root / "points" / f"{i:06d}.bin")
    calib = {"K": frames[0].K.tolist(), "T_cam_lidar": frames[0].T_cam_lidar.tolist()}
    (root / "calib.json").write_text(json.dumps(calib))


def _read_all(open_source) -> float:
    start = time.perf_counter()
    source = open_source()
    for i in range(len(source)):
        source[i]
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DATA))
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args()
    source = KittiObjectFrames(args.data, ids=IDS)
    frames = [source[i % len(source)] for i in range(args.pairs)]
    T = frames[0].T_cam_lidar
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        _write_folder(tmp / "folder", frames)
        readers = {"folder (PNG + .bin)": lambda: FolderFrames(tmp / "folder")}
        bags = (
            ("ros1", False, tmp / "run.bag"),
            ("ros2", False, tmp / "run_sqlite"),
            ("mcap", False, tmp / "run_mcap"),
            ("mcap", True, tmp / "run_png"),
        )
        for version, compressed, path in bags:
            write_bag(path, frames, version=version, compressed=compressed)
            name = f"bag {version}{' png' if compressed else ''}"
            readers[name] = lambda path=path: BagFrames(path, "/camera/image_raw", "/lidar/points", T, progress=False)
        times = {
            name: statistics.median(_read_all(open_source) for _ in range(args.repeats))
            for name, open_source in readers.items()
        }
    baseline = times["folder (PNG + .bin)"]
    print(f"reading {args.pairs} image/scan pairs (1242x375 RGB, ~120k points), median of {args.repeats}")
    print(f"{'reader':>22} {'s':>7} {'ms/pair':>8} {'vs folder':>10}")
    for name, seconds in times.items():
        print(f"{name:>22} {seconds:7.2f} {1000 * seconds / args.pairs:8.1f} {seconds / baseline:9.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps({"pairs": args.pairs, "seconds": times}, indent=2))


if __name__ == "__main__":
    main()

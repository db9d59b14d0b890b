"""Render a LiDAR scan into a z-buffered and a soft (differentiable) depth map and save them as a PNG.

Usage:
    python examples/render_depth.py [--frame ../shared/data/kitti_object/training] [--id 000001] [--out depth.png]

With a KITTI object-layout folder it uses the real scan, image and calibration (camera 2, with R0_rect and the P2
baseline folded into ``T_cam_lidar``); without one, a simulated street scene (``SyntheticFrames``). It also writes
``<out>_overlay.png``, the depth over the image at the ground truth (top) and under a random +-10 deg / +-0.25 m
miscalibration (bottom), and prints the depth-map loss of a pitch error and its gradient through the soft
rasterizer.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch
from skimage import io

import kcalib
from kcalib.data import KittiObjectFrames, SyntheticFrames
from kcalib.eval import depth_overlay
from kcalib.geometry import random_miscalibration, vec_to_transform
from kcalib.render import densify_depth, depth_map, soft_depth_map


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--frame", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/kitti_object/training"
    )
    parser.add_argument("--id", default="000001")
    parser.add_argument("--out", type=Path, default=Path("depth.png"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the miscalibration drawn for the overlay")
    parser.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    args = parser.parse_args()
    if args.out.exists() and not args.force:
        raise SystemExit(f"{args.out} exists; pass --force to overwrite it")

    if (args.frame / "velodyne").is_dir():
        frame = KittiObjectFrames(args.frame, ids=[args.id])[0]
        source = f"KITTI {frame.name}"
    else:
        frame = SyntheticFrames(1, seed=args.seed)[0]
        source = f"simulated street scene {frame.name}"
    pts, K, T, size, image = frame.points, frame.K, frame.T_cam_lidar, frame.image_size, frame.image
    hard = depth_map(pts, K, T, size)
    dense = densify_depth(hard[None], kernel_size=5)[0]
    soft, _ = soft_depth_map(pts, K, T, size)
    print(f"{source}: {pts.shape[0]} points, {int((hard > 0).sum())} pixels hit, kcalib {kcalib.__version__}")

    # The depth-map loss of a pitch error and its gradient. Sparse depth maps only overlap within about a pixel, so
    # the gradient points back to the truth for errors of a few hundredths of a degree and is uninformative beyond.
    for degrees in (0.05, 0.5, 3.0):
        rvec = torch.tensor([math.radians(degrees), 0.0, 0.0], requires_grad=True)
        wrong, _ = soft_depth_map(pts, K, vec_to_transform(rvec, torch.zeros(3)) @ T, size)
        loss = ((wrong - soft.detach()) ** 2).mean()
        loss.backward()
        print(
            f"pitch error {degrees:4.2f} deg: depth-map loss {loss.item():7.3f}, "
            f"d loss / d pitch {rvec.grad[0].item():+10.1f}"
        )

    rows = [d[0].detach().numpy() for d in (hard, dense, soft)]
    stacked = np.concatenate(rows, axis=0)
    depth_rows = (np.clip(stacked / max(float(stacked.max()), 1e-6), 0, 1) * 255).astype(np.uint8)
    io.imsave(args.out, depth_rows, check_contrast=False)
    print(f"wrote {args.out} (rows: z-buffer, max-pool densified, soft splat)")
    T_rand = random_miscalibration(1, 10.0, 0.25, generator=torch.Generator().manual_seed(args.seed))[0]
    wrong = depth_map(pts, K, T_rand @ T, size)
    path = args.out.with_name(args.out.stem + "_overlay.png")
    if path.exists() and not args.force:
        raise SystemExit(f"{path} exists; pass --force to overwrite it")
    io.imsave(
        path, np.concatenate([depth_overlay(image, hard), depth_overlay(image, wrong)], axis=0), check_contrast=False
    )
    print(f"wrote {path} (top: ground-truth T_cam_lidar, bottom: a random +-10 deg / +-0.25 m miscalibration)")


if __name__ == "__main__":
    main()

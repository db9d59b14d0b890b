"""Time CalibDNN: calibrate() latency and training throughput of the presets, on the same input sizes as the paper.

Usage:
    python benchmarks/model.py [--device cpu|cuda] [--repeats 5] [--json FILE]

calibrate() runs at 1242x375, batch 1, on a 120k-point KITTI-sized scan, for the paper configuration (full-width
dual ResNet-18) and for the two cpu-small configurations. The baseline is the same network without kcalib's
preprocessing (z-buffer + densify), i.e. the bare forward pass, to show what the geometry costs. Training throughput
is samples/s of forward + CalibLoss + backward + Adam step on batches built by CalibrationDataset.
"""

from __future__ import annotations

import argparse
import json

import torch
from _common import camera, kitti_like_scan, timed_ms

from kcalib import CalibDNN
from kcalib.data import CalibrationDataset, Frame, collate_calibration
from kcalib.train import preset


def kitti_like_frame(size: tuple[int, int] = (375, 1242)) -> Frame:
    pts = kitti_like_scan(1, torch.device("cpu"))[0]
    intensity = torch.rand(len(pts), 1, generator=torch.Generator().manual_seed(1))
    K, T = camera(1, torch.device("cpu"))
    image = torch.rand(3, *size, generator=torch.Generator().manual_seed(2))
    return Frame(image, torch.cat([pts, intensity], 1), K[0].clone(), T[0].clone(), "kitti-like")


def seconds(fn, device: torch.device, repeats: int) -> float:
    return timed_ms(fn, device, repeats) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json")
    args = parser.parse_args()
    device = torch.device(args.device)
    frame = kitti_like_frame()
    rows = []
    image, pts, K, T = (x.to(device) for x in (frame.image, frame.points, frame.K, frame.T_cam_lidar))
    for name in ("paper", "cpu-small", "cpu-small-fine", "cpu-small-late"):
        config = preset(name)
        model = CalibDNN(config.model).to(device).eval()
        latency = seconds(lambda m=model: m.calibrate(image, pts, K, T), device, args.repeats)
        net_image, net_depth = model.prepare_inputs(image[None], pts[None], K[None], T[None])
        with torch.no_grad():
            bare = seconds(lambda m=model, x=net_image, d=net_depth: m(x, d), device, args.repeats)
        rows.append(
            {
                "config": name,
                "op": "calibrate() 1242x375 B=1",
                "seconds": latency,
                "baseline": "bare forward",
                "baseline_seconds": bare,
                "ratio": latency / bare,
            }
        )

        frames = [kitti_like_frame()]
        dataset = CalibrationDataset(
            frames, config.model.image_size, samples_per_epoch=64, densify_kernel=config.model.densify_kernel
        )
        batch_size = config.batch_size if name != "paper" else 2
        batch = collate_calibration([dataset[i] for i in range(batch_size)])
        batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
        model.train()
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
        criterion = config.make_loss()

        def step(m=model, opt=optimizer, crit=criterion, b=batch):
            rvec, tvec = m(b["image"], b["depth_dense"])
            loss = crit(rvec, tvec, b)["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()

        def load(d=dataset, n=batch_size):
            collate_calibration([d[i] for i in range(n)])

        step_s = seconds(step, device, max(2, args.repeats // 2))
        load_s = seconds(load, torch.device("cpu"), max(2, args.repeats // 2))
        rows.append(
            {
                "config": name,
                "op": f"train step B={batch_size}",
                "seconds": step_s,
                "baseline": "data loading",
                "baseline_seconds": load_s,
                "ratio": step_s / load_s,
                "samples_per_s": batch_size / step_s,
            }
        )
    print(f"device {device}, torch {torch.__version__}, threads {torch.get_num_threads()}; medians in seconds")
    for r in rows:
        extra = f"  ({r['samples_per_s']:.1f} samples/s)" if "samples_per_s" in r else ""
        print(
            f"{r['config']:<14} {r['op']:<26} {r['seconds']:8.3f}  {r['baseline']:<13} {r['baseline_seconds']:8.3f}"
            f"  ratio {r['ratio']:6.2f}{extra}"
        )
    if args.json:
        with open(args.json, "x") as f:
            json.dump({"device": str(device), "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()

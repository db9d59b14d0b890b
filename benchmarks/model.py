"""Time CalibDNN: calibrate() latency and training throughput of the presets, on the same input sizes as the paper.

Usage:
    python benchmarks/model.py [--device cpu|cuda] [--repeats 5] [--json FILE]

calibrate() runs at 1242x375, batch 1, on a 120k-point KITTI-sized scan, for the paper configuration (full-width
dual ResNet-18) and for the cpu-small configuration. The baseline is the same network without kcalib's
preprocessing (z-buffer + densify), i.e. the bare forward pass, to show what the geometry costs. Training throughput
is samples/s of forward + CalibLoss + backward + Adam step on batches built by CalibrationDataset.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import torch

from kcalib import CalibDNN
from kcalib.data import CalibrationDataset, Frame, collate_calibration
from kcalib.losses import CalibLoss
from kcalib.train import preset


def kitti_like_frame(size: tuple[int, int] = (375, 1242)) -> Frame:
    g = torch.Generator().manual_seed(0)
    elevation = torch.deg2rad(torch.linspace(2.0, -24.8, 64))
    azimuth = torch.linspace(-math.pi, math.pi, 1875)
    el, az = torch.meshgrid(elevation, azimuth, indexing="ij")
    rng = (1.73 / torch.clamp(-torch.sin(el), min=0.03)).clamp(max=60.0) * (
        0.6 + 0.4 * torch.rand(el.shape, generator=g)
    )
    pts = torch.stack(
        [rng * el.cos() * az.cos(), rng * el.cos() * az.sin(), rng * el.sin(), torch.rand(el.shape, generator=g)], -1
    )
    K = torch.tensor([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
    T = torch.tensor([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27], [0.0, 0.0, 0.0, 1.0]])
    return Frame(torch.rand(3, *size, generator=g), pts.reshape(-1, 4), K, T, "kitti-like")


def timed(fn, device: torch.device, repeats: int) -> float:
    fn()
    samples = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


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
    for name in ("paper", "cpu-small"):
        config = preset(name)
        model = CalibDNN(config.model).to(device).eval()
        latency = timed(lambda m=model: m.calibrate(image, pts, K, T), device, args.repeats)
        net_image, net_depth = model.prepare_inputs(image[None], pts[None], K[None], T[None])
        with torch.no_grad():
            bare = timed(lambda m=model, x=net_image, d=net_depth: m(x, d), device, args.repeats)
        rows.append({"config": name, "op": "calibrate() 1242x375 B=1", "seconds": latency, "baseline": "bare forward",
                     "baseline_seconds": bare, "ratio": latency / bare})  # fmt: skip

        frames = [kitti_like_frame()]
        dataset = CalibrationDataset(frames, config.model.image_size, samples_per_epoch=64,
                                     densify_kernel=config.model.densify_kernel)  # fmt: skip
        batch_size = 8 if name == "cpu-small" else 2
        batch = collate_calibration([dataset[i] for i in range(batch_size)])
        batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
        model.train()
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
        criterion = CalibLoss(config.lambda_t, config.lambda_d, config.lambda_p, config.alpha)

        def step(m=model, opt=optimizer, crit=criterion, b=batch):
            rvec, tvec = m(b["image"], b["depth_dense"])
            loss = crit(rvec, tvec, b)["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()

        def load(d=dataset, n=batch_size):
            collate_calibration([d[i] for i in range(n)])

        step_s = timed(step, device, max(2, args.repeats // 2))
        load_s = timed(load, torch.device("cpu"), max(2, args.repeats // 2))
        rows.append({"config": name, "op": f"train step B={batch_size}", "seconds": step_s, "baseline": "data loading",
                     "baseline_seconds": load_s, "ratio": step_s / load_s,
                     "samples_per_s": batch_size / step_s})  # fmt: skip
    print(f"device {device}, torch {torch.__version__}, threads {torch.get_num_threads()}; medians in seconds")
    for r in rows:
        extra = f"  ({r['samples_per_s']:.1f} samples/s)" if "samples_per_s" in r else ""
        print(f"{r['config']:<10} {r['op']:<26} {r['seconds']:8.3f}  {r['baseline']:<13} {r['baseline_seconds']:8.3f}"
              f"  ratio {r['ratio']:6.2f}{extra}")  # fmt: skip
    if args.json:
        with open(args.json, "x") as f:
            json.dump({"device": str(device), "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()

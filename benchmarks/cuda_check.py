"""The accelerator check: every op on a device against the CPU (values and gradients), then device timings.

One command, one table. Each row runs an op on ``--device`` and on the CPU with the same inputs and prints the largest
difference of the values (and of the gradients where the op is differentiable), with the device time. Then:
``calibrate()`` latency at 1242x375 with the paper's configuration, training throughput of the ``paper`` preset
(bfloat16 autocast and channels-last on CUDA, through :func:`kcalib.train.train_step`), and the simulator.

    python benchmarks/cuda_check.py --device cuda [--json FILE]     # whenever a GPU is lent (a few minutes)
    python benchmarks/cuda_check.py --device cpu --quick            # what the test runs, so the script cannot rot
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import torch
from _common import camera, kitti_like_scan, timed_ms

from kcalib import CalibDNN
from kcalib.data import CalibrationDataset, SimulatorConfig, SyntheticFrames, collate_calibration
from kcalib.geometry import Camera, lidar_to_pixels
from kcalib.losses import chamfer_distance
from kcalib.render import depth_map, soft_depth_map
from kcalib.train import preset, train_step

LENS = torch.tensor([-0.12, 0.16, 7e-4, 1.4e-3])


def _max_diff(a, b) -> float:
    if isinstance(a, (tuple, list)):
        return max(_max_diff(x, y) for x, y in zip(a, b, strict=True))
    a, b = a.detach().float().cpu(), b.detach().float().cpu()
    finite = torch.isfinite(a) & torch.isfinite(b)
    return float((a[finite] - b[finite]).abs().max()) if finite.any() else 0.0


def compare_ops(device: torch.device, points: int, repeats: int) -> list[dict]:
    """Each op on ``device`` against the CPU: values, gradients, device time."""
    pts = kitti_like_scan(1, torch.device("cpu"))[:, :points]
    K, T = camera(1, torch.device("cpu"))
    H, W = 375, 1242
    rows = []

    def check(name, fn, inputs, grad_of=None):
        cpu_in = [x.clone().requires_grad_(i in (grad_of or [])) for i, x in enumerate(inputs)]
        dev_in = [x.to(device).clone().requires_grad_(i in (grad_of or [])) for i, x in enumerate(inputs)]
        out_cpu, out_dev = fn(*cpu_in), fn(*dev_in)
        grad_diff = None
        if grad_of:
            first = lambda o: o[0] if isinstance(o, (tuple, list)) else o  # noqa: E731
            first(out_cpu).float().sum().backward()
            first(out_dev).float().sum().backward()
            grad_diff = max(_max_diff(cpu_in[i].grad, dev_in[i].grad) for i in grad_of)
        ms = timed_ms(lambda: fn(*dev_in), device, repeats)
        rows.append({"op": name, "value_diff": _max_diff(out_cpu, out_dev), "grad_diff": grad_diff, "ms": ms})

    lens = lambda K: Camera(K, LENS.to(K.device))  # noqa: E731
    check("lidar_to_pixels", lambda p, k, t: lidar_to_pixels(p, k, t)[0], [pts, K, T], grad_of=[0])
    check("lidar_to_pixels lens", lambda p, k, t: lidar_to_pixels(p, lens(k), t)[0], [pts, K, T], grad_of=[0])
    check("depth_map", lambda p, k, t: depth_map(p, k, t, (H, W)), [pts, K, T])
    check("depth_map lens", lambda p, k, t: depth_map(p, lens(k), t, (H, W)), [pts, K, T])
    check("soft_depth_map fwd+bwd", lambda p, k, t: soft_depth_map(p, k, t, (H, W)), [pts, K, T], grad_of=[0])
    g = torch.Generator().manual_seed(0)
    x, y = torch.randn(1, points // 6, 3, generator=g) * 10, torch.randn(1, points // 6, 3, generator=g) * 10
    check("chamfer_distance", lambda a, b: chamfer_distance(a, b), [x, y], grad_of=[0])
    return rows


def calibrate_latency(device: torch.device, size: tuple[int, int], repeats: int) -> float:
    model = CalibDNN(preset("paper").model).to(device).eval()
    pts = kitti_like_scan(1, device)[0]
    pts = torch.cat([pts, torch.rand(len(pts), 1, device=device)], 1)
    K, T = camera(1, device)
    image = torch.rand(3, *size, device=device)
    return timed_ms(lambda: model.calibrate(image, pts, K[0], T[0]), device, repeats)


def training_throughput(device: torch.device, steps: int, batch_size: int, size: tuple[int, int]) -> float:
    config = preset("paper", device=str(device), batch_size=batch_size)
    model_config = replace(config.model, image_size=size)
    sim = SimulatorConfig.kitti_like(size)
    frames = [SyntheticFrames(batch_size, seed=0, config=sim)[i] for i in range(batch_size)]
    dataset = CalibrationDataset(frames, size, densify_kernel=model_config.densify_kernel)
    batch = collate_calibration([dataset[i] for i in range(batch_size)])
    batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
    torch.manual_seed(0)
    net = CalibDNN(model_config).to(device)
    if device.type == "cuda":
        net = net.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr)
    criterion = config.make_loss()
    amp = config.amp and device.type == "cuda"
    train_step(net, batch, criterion, optimizer, amp, config.grad_clip)  # warm-up
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        train_step(net, batch, criterion, optimizer, amp, config.grad_clip)
    if device.type == "cuda":
        torch.cuda.synchronize()
    return steps * batch_size / (time.perf_counter() - start)


def simulator_check(device: torch.device, size: tuple[int, int]) -> tuple[float, float]:
    """Seconds per frame on ``device`` and the largest image difference against the CPU render."""
    config = SimulatorConfig.kitti_like(size)
    cpu = SyntheticFrames(1, seed=3, config=config)[0]
    start = time.perf_counter()
    dev = SyntheticFrames(1, seed=3, config=config, device=device)[0]
    seconds = time.perf_counter() - start
    return seconds, float((cpu.image - dev.image).abs().max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--quick", action="store_true", help="small inputs and few steps (the test's setting)")
    parser.add_argument("--json", help="write the table to this file")
    args = parser.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("cuda_check: no CUDA device here; run with --device cpu to exercise the script")
    quick = args.quick
    rows = compare_ops(device, points=20_000 if quick else 120_000, repeats=3 if quick else 20)
    size = (96, 320) if quick else (375, 1242)
    rows.append(
        {
            "op": f"calibrate() {size[1]}x{size[0]} paper config",
            "value_diff": None,
            "grad_diff": None,
            "ms": calibrate_latency(device, size, 2 if quick else 10),
        }
    )
    rate = training_throughput(device, 1 if quick else 20, 2, (96, 320) if quick else (375, 1242))
    rows.append(
        {"op": "train_step paper preset", "value_diff": None, "grad_diff": None, "ms": None, "samples_per_s": rate}
    )
    seconds, image_diff = simulator_check(device, (60, 200) if quick else (375, 1242))
    rows.append({"op": "simulator frame", "value_diff": image_diff, "grad_diff": None, "ms": 1000 * seconds})
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(f"device {device} ({name}), torch {torch.__version__}; differences against the CPU, device times")
    print(f"{'op':<36} {'value diff':>11} {'grad diff':>11} {'ms':>9} {'samples/s':>10}")
    fmt = lambda v, f: format(v, f) if v is not None else "-".rjust(int(f.split(".")[0]))  # noqa: E731
    for r in rows:
        print(
            f"{r['op']:<36} {fmt(r['value_diff'], '11.2e')} {fmt(r['grad_diff'], '11.2e')} {fmt(r['ms'], '9.2f')} "
            f"{fmt(r.get('samples_per_s'), '10.1f')}"
        )
    if args.json:
        path = Path(args.json)
        if path.exists():
            raise SystemExit(f"{path} exists; not overwritten")
        path.write_text(json.dumps({"device": str(device), "name": name, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()

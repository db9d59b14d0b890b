"""Inputs and timing shared by the benchmarks (KITTI-sized scan and camera, synchronised median timing)."""

from __future__ import annotations

import math
import statistics
import time

import torch


def kitti_like_scan(batch: int, device: torch.device, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    elevation = torch.deg2rad(torch.linspace(2.0, -24.8, 64))
    azimuth = torch.linspace(-math.pi, math.pi, 1875)
    el, az = torch.meshgrid(elevation, azimuth, indexing="ij")
    ground = 1.73 / torch.clamp(-torch.sin(el), min=0.03)
    rng = ground.clamp(max=60.0) * (0.6 + 0.4 * torch.rand(batch, *el.shape, generator=g))
    pts = torch.stack(
        [rng * torch.cos(el) * torch.cos(az), rng * torch.cos(el) * torch.sin(az), rng * torch.sin(el)], -1
    )
    return pts.reshape(batch, -1, 3).to(device)


def camera(batch: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    K = torch.tensor([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
    T = torch.tensor([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27], [0.0, 0.0, 0.0, 1.0]])
    return K.expand(batch, 3, 3).to(device), T.expand(batch, 4, 4).to(device)


def timed_ms(fn, device: torch.device, repeats: int) -> float:
    """Median wall time in ms of ``repeats`` calls after one warm-up (synchronised on CUDA)."""
    fn()
    samples = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        samples.append((time.perf_counter() - start) * 1e3)
    return statistics.median(samples)

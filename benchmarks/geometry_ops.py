"""Time kcalib's geometry and rendering ops against their baselines, in the same process.

Usage:
    python benchmarks/geometry_ops.py [--device cpu|cuda] [--repeats 30] [--json results.json]

Inputs are KITTI-sized: a 120k-point HDL-64E-like scan (64 rings x 1875 azimuths, in scan order as a real
Velodyne delivers it) and a 1242x375 image with KITTI's camera-2 intrinsics, at batch 1 and 8. Baselines:

- depth map: a numpy ``np.minimum.at`` z-buffer (CPU), and the naive torch mask-compact + ``scatter_reduce``;
- depth map through a lens (``kcalib.geometry.Camera``, OpenCV's 5 coefficients): ``cv2.projectPoints`` + the
  numpy z-buffer (CPU); and a ``Camera`` without distortion against the plain ``K`` (the fast path, ratio ~1);
- transform: ``kornia.geometry.linalg.transform_points`` (homogeneous);
- soft splat: the same formulas through plain autograd (``index_add`` per tap), forward + backward;
- Chamfer 20k x 20k: chunked ``torch.cdist`` brute force, both directions, forward + backward;
- window minimum 5x5 of a depth map (the refinement's occlusion test): ``-F.max_pool2d(-x)``;
- deskew a 120k-point sweep (15 m/s, turning at 0.4 rad/s): kornia's ``Se3.exp`` of one twist per point;
- the surfaces' incidence of the 120k-point scan (CPU): the same 12-neighbour plane fits with numpy
  (``scipy.spatial.cKDTree`` + ``np.linalg.eigh`` per point, in one batch).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
import torch.nn.functional as F
from _common import camera, kitti_like_scan, timed_ms
from kornia.geometry.liegroup import Se3
from kornia.geometry.linalg import transform_points as kornia_transform_points

from kcalib.geometry import (
    Camera,
    deskew_points,
    lidar_to_pixels,
    surface_incidence,
    sweep_time_offsets,
    transform_points,
)
from kcalib.losses import chamfer_distance
from kcalib.render import depth_map, soft_depth_map, window_min
from kcalib.render.splat import _axis_weights

H, W = 375, 1242


def numpy_zbuffer(pts: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> list[np.ndarray]:
    out = []
    for b in range(pts.shape[0]):
        p = pts[b].cpu().numpy() @ T[b, :3, :3].cpu().numpy().T + T[b, :3, 3].cpu().numpy()
        z = p[:, 2]
        front = z > 1e-3
        uvw = p[front] @ K[b].cpu().numpy().T
        col = np.floor(uvw[:, 0] / uvw[:, 2] + 0.5).astype(np.int64)
        row = np.floor(uvw[:, 1] / uvw[:, 2] + 0.5).astype(np.int64)
        inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
        depth = np.full(H * W, np.inf)
        np.minimum.at(depth, row[inside] * W + col[inside], z[front][inside])
        depth[np.isinf(depth)] = 0.0
        out.append(depth)
    return out


def numpy_incidence(points: np.ndarray, neighbours: int = 12) -> np.ndarray:
    from scipy.spatial import cKDTree

    xyz = points[:, :3].astype(np.float64)
    _, index = cKDTree(xyz).query(xyz, k=neighbours, workers=-1)
    patch = xyz[index] - xyz[index].mean(1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", patch, patch))
    ray = xyz / np.linalg.norm(xyz, axis=1, keepdims=True).clip(1e-12)
    return np.abs((vectors[:, :, 0] * ray).sum(1))


LENS = torch.tensor([-0.28, 0.09, 1.2e-3, -8e-4, -0.012])


def opencv_lens_zbuffer(pts: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> list[np.ndarray]:
    import cv2

    out = []
    for b in range(pts.shape[0]):
        p = pts[b].cpu().double().numpy() @ T[b, :3, :3].cpu().double().numpy().T + T[b, :3, 3].cpu().double().numpy()
        front = p[:, 2] > 1e-3
        uv, _ = cv2.projectPoints(
            p[front], np.zeros(3), np.zeros(3), K[b].cpu().double().numpy(), LENS.double().numpy()
        )
        col = np.floor(uv[:, 0, 0] + 0.5).astype(np.int64)
        row = np.floor(uv[:, 0, 1] + 0.5).astype(np.int64)
        inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
        depth = np.full(H * W, np.inf)
        np.minimum.at(depth, row[inside] * W + col[inside], p[front, 2][inside])
        depth[np.isinf(depth)] = 0.0
        out.append(depth)
    return out


def naive_torch_zbuffer(pts: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    batch = pts.shape[0]
    uv, z, valid = lidar_to_pixels(pts, K, T)
    col, row = (uv[..., 0] + 0.5).floor(), (uv[..., 1] + 0.5).floor()
    keep = valid & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    b_idx = torch.arange(batch, device=pts.device)[:, None].expand_as(keep)[keep]
    index = b_idx * H * W + (row[keep] * W + col[keep]).long()
    out = torch.full((batch * H * W,), torch.inf, device=pts.device)
    out.scatter_reduce_(0, index, z[keep], reduce="amin")
    return torch.where(torch.isinf(out), torch.zeros_like(out), out)


def autograd_splat(pts: torch.Tensor, K: torch.Tensor, T: torch.Tensor, sigma=0.25, tau=0.1) -> torch.Tensor:
    """kcalib's 2x2 soft splat formulas through plain autograd (mask-compacted taps, index_add): the baseline."""
    batch = pts.shape[0]
    uv, z, valid = lidar_to_pixels(pts, K, T)
    u, v = uv[..., 0], uv[..., 1]
    keep = valid & (u > -1.5) & (u < W + 0.5) & (v > -1.5) & (v < H + 0.5)
    b_idx = torch.arange(batch, device=pts.device)[:, None].expand_as(keep)[keep]
    u, v, z = u[keep], v[keep], z[keep]
    col0, log_wx, _ = _axis_weights(u, 2, sigma)
    row0, log_wy, _ = _axis_weights(v, 2, sigma)
    taps = []
    for dv in (0, 1):
        for du in (0, 1):
            col, row = col0 + du, row0 + dv
            inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
            taps.append(((b_idx * H * W + row * W + col)[inside], (log_wx[:, du] + log_wy[:, dv])[inside], z[inside]))
    pixel, log_w, z_t = (torch.cat(parts) for parts in zip(*taps, strict=True))
    logits = log_w - z_t / tau
    with torch.no_grad():
        shift = torch.full((batch * H * W,), -torch.inf, device=pts.device)
        shift.scatter_reduce_(0, pixel, logits, reduce="amax")
    a = torch.exp(logits - shift[pixel])
    zeros = torch.zeros(batch * H * W, device=pts.device)
    den, num = zeros.index_add(0, pixel, a), zeros.index_add(0, pixel, a * z_t)
    log_free = zeros.index_add(0, pixel, torch.log1p(-log_w.exp().clamp_max(1 - 1e-6)))
    return (1 - log_free.exp()) * num / den.clamp_min(1e-30)


def bench_batch(batch: int, device: torch.device, repeats: int, record) -> None:
    pts = kitti_like_scan(batch, device)
    K, T = camera(batch, device)
    in_view = int((depth_map(pts, K, T, (H, W)) > 0).sum()) // batch
    note = f"{pts.shape[1]} pts, {in_view} px hit/frame"
    ours = timed_ms(lambda: depth_map(pts, K, T, (H, W)), device, repeats)
    if device.type == "cpu":
        record(
            "depth_map",
            batch,
            ours,
            "numpy minimum.at",
            timed_ms(lambda: numpy_zbuffer(pts, K, T), device, repeats),
            note,
        )
    record(
        "depth_map",
        batch,
        ours,
        "torch compact+scatter",
        timed_ms(lambda: naive_torch_zbuffer(pts, K, T), device, repeats),
        note,
    )
    pinhole = Camera(K)
    record(
        "depth_map Camera, no lens",
        batch,
        timed_ms(lambda: depth_map(pts, pinhole, T, (H, W)), device, repeats),
        "depth_map with K",
        ours,
        note,
    )
    if device.type == "cpu":
        lens = Camera(K, LENS.expand(batch, 5).to(device))
        record(
            "depth_map radtan lens",
            batch,
            timed_ms(lambda: depth_map(pts, lens, T, (H, W)), device, repeats),
            "cv2.projectPoints+numpy",
            timed_ms(lambda: opencv_lens_zbuffer(pts, K, T), device, repeats),
            note,
        )
    record(
        "transform_points",
        batch,
        timed_ms(lambda: transform_points(T, pts), device, repeats),
        "kornia transform_points",
        timed_ms(lambda: kornia_transform_points(T, pts), device, repeats),
    )
    depth = depth_map(pts, K, T, (H, W))
    empty_inf = torch.where(depth > 0, depth, torch.full_like(depth, torch.inf))
    record(
        "window_min 5x5",
        batch,
        timed_ms(lambda: window_min(empty_inf, 5), device, repeats),
        "-max_pool2d(-x)",
        timed_ms(lambda: -F.max_pool2d(-empty_inf, 5, 1, 2), device, repeats),
    )
    leaf = pts.clone().requires_grad_()

    def ours_splat(stencil):
        depth, _ = soft_depth_map(leaf, K, T, (H, W), stencil=stencil)
        depth.sum().backward()

    def baseline_splat():
        autograd_splat(leaf, K, T).sum().backward()

    base = timed_ms(baseline_splat, device, repeats)
    record(
        "soft_depth_map fwd+bwd 2x2",
        batch,
        timed_ms(lambda: ours_splat(2), device, repeats),
        "autograd index_add 2x2",
        base,
        note,
    )
    record(
        "soft_depth_map fwd+bwd 4x4",
        batch,
        timed_ms(lambda: ours_splat(4), device, repeats),
        "autograd index_add 2x2",
        base,
        note,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--json", help="write the results to this JSON file")
    args = parser.parse_args()
    device = torch.device(args.device)
    rows = []

    def record(op, batch, kcalib_ms, baseline, baseline_ms, note=""):
        rows.append(
            {
                "op": op,
                "batch": batch,
                "kcalib_ms": kcalib_ms,
                "baseline": baseline,
                "baseline_ms": baseline_ms,
                "ratio": kcalib_ms / baseline_ms,
                "note": note,
            }
        )

    for batch in (1, 8):
        bench_batch(batch, device, args.repeats, record)

    g = torch.Generator().manual_seed(0)
    x = (torch.randn(1, 20_000, 3, generator=g) * 10).to(device).requires_grad_()
    y = (torch.randn(1, 20_000, 3, generator=g) * 10).to(device)

    def chamfer(method):
        chamfer_distance(x, y, method=method).backward()

    repeats = max(3, args.repeats // 10)
    record(
        "chamfer 20k x 20k fwd+bwd",
        1,
        timed_ms(lambda: chamfer("auto"), device, args.repeats),
        "chunked cdist",
        timed_ms(lambda: chamfer("cdist"), device, repeats),
        "auto = KD-tree on CPU, cdist on GPU",
    )

    scan = kitti_like_scan(1, device)[0]
    velocity = torch.tensor([15.0, 0.2, 0.0], device=device)
    turn_rate = torch.tensor([0.0, 0.01, 0.4], device=device)
    offsets = sweep_time_offsets(scan)

    def se3_per_point():
        motion = Se3.exp(offsets.double()[:, None] * torch.cat([velocity, turn_rate]).double()).matrix().detach()
        return (motion[:, :3, :3] @ scan[:, :3, None].double())[:, :, 0] + motion[:, :3, 3]

    record(
        "deskew 120k points",
        1,
        timed_ms(lambda: deskew_points(scan, velocity, turn_rate, offsets), device, args.repeats),
        "kornia Se3.exp per point",
        timed_ms(se3_per_point, device, max(3, args.repeats // 10)),
        "float64 inside both",
    )

    if device.type == "cpu":
        record(
            "surface_incidence 120k",
            1,
            timed_ms(lambda: surface_incidence(scan), device, max(3, args.repeats // 10)),
            "cKDTree + numpy eigh",
            timed_ms(lambda: numpy_incidence(scan.numpy()), device, max(3, args.repeats // 10)),
            "12 neighbours a plane",
        )

    print(f"device: {device}, torch {torch.__version__}, threads {torch.get_num_threads()}; medians in ms")
    print(f"{'op':<28} {'B':>2} {'kcalib':>9} {'baseline':<24} {'base ms':>9} {'ratio':>6}  note")
    for r in rows:
        print(
            f"{r['op']:<28} {r['batch']:>2} {r['kcalib_ms']:>9.2f} {r['baseline']:<24} {r['baseline_ms']:>9.2f} "
            f"{r['ratio']:>6.2f}  {r['note']}"
        )
    if args.json:
        with open(args.json, "x") as f:  # never overwrite an existing file
            json.dump({"device": str(device), "torch": torch.__version__, "rows": rows}, f, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

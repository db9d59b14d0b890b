"""Time the pictures `kcalib calibrate` writes per frame: dots painted into the image against scatter plots.

`kcalib calibrate` writes an overlay (image, start, result) and an edge picture for up to 8 frames; on 7 KITTI
frames the pictures took longer than the calibration. ``kcalib.eval.plot_overlays`` and ``plot_edge_check`` paint
the returns into the image (:func:`kcalib.eval.paint_dots`), lay the panels out by hand and write the PNG at zlib's
fastest level. The baselines, in the same process, draw the same returns as matplotlib scatters of dots on subplots
with a tight layout and write the PNG at the default level (the code before December 21); the edge baseline finds
the edges (:func:`kcalib.eval.figures.edge_masks`) and the crop as ``plot_edge_check`` does.

    python benchmarks/pictures.py [--repeats 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import torch
from _common import timed_ms
from matplotlib.figure import Figure

from kcalib.data import KittiObjectFrames
from kcalib.eval import plot_edge_check, plot_overlays
from kcalib.refine.landscape import perturb
from kcalib.render import depth_map

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_object" / "training"


def scatter_overlay(image: torch.Tensor, depths: dict[str, torch.Tensor], path: Path) -> None:
    """The baseline: the image, then each depth map as a scatter of dots over it, PNG at the default level."""
    rgb = image.permute(1, 2, 0).numpy()
    height, width = rgb.shape[:2]
    hits = {name: d[0].numpy() for name, d in depths.items()}
    top = float(np.percentile(np.concatenate([d[d > 0] for d in hits.values()]), 95))
    fig_width, dpi, panels = 12.0, 110, 1 + len(hits)
    fig = Figure(figsize=(fig_width, fig_width * height / width * panels + 0.35 * panels))
    axes = fig.subplots(panels, 1, squeeze=False)[:, 0]
    axes[0].imshow(rgb)
    size = (2 * max(1.0, width / 1242.0) * fig_width * 72.0 / width) ** 2
    scatter = None
    for ax, d in zip(axes[1:], hits.values(), strict=True):
        ax.imshow(rgb * 0.5)
        v, u = np.nonzero(d > 0)
        scatter = ax.scatter(u, v, c=d[v, u], s=size, cmap="turbo", vmin=0.0, vmax=top, linewidths=0, marker="o")
    for ax in axes:
        ax.set_xlim(-0.5, width - 0.5)
        ax.set_ylim(height - 0.5, -0.5)
        ax.axis("off")
    fig.tight_layout()
    fig.colorbar(scatter, ax=list(axes), fraction=0.02, pad=0.01)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")


def scatter_edges(image: torch.Tensor, points: torch.Tensor, K: torch.Tensor, poses: dict, path: Path) -> None:
    """The baseline edge picture: Canny and LiDAR depth edges as scatters on the crop, one subplot per pose."""
    from kcalib.eval import edge_masks
    from kcalib.eval.figures import _edge_crop

    height, width = image.shape[-2:]
    crop = (min(height, max(160, height // 2)), min(width, max(160, width // 3)))
    cyan, lidar = edge_masks(image, points, K, poses)
    red = list(lidar.values())
    top, left = _edge_crop(red[-1], cyan, crop)
    window = (slice(top, top + crop[0]), slice(left, left + crop[1]))
    rgb = image.permute(1, 2, 0).numpy()
    fig = Figure(figsize=(5.0 * len(poses), 5.0 * crop[0] / crop[1] + 0.9))
    axes = fig.subplots(1, len(poses), squeeze=False)[0]
    size = (2 * max(0.6, crop[1] / 500.0) * 5.0 / crop[1] * 72.0) ** 2
    for ax, edges in zip(axes, red, strict=True):
        ax.imshow(rgb[window] * 0.45)
        v, u = np.nonzero(cyan[window])
        ax.scatter(u, v, s=size * 0.5, c="#00e5ff", linewidths=0, marker="s")
        v, u = np.nonzero(edges[window])
        ax.scatter(u, v, s=size * 2.0, c="#ff2a2a", linewidths=0, marker="o")
        ax.axis("off")
    inset = axes[0].inset_axes((0.0, 0.0, 0.3, 0.3 * crop[1] / crop[0] * height / width))
    inset.imshow(rgb)
    inset.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DATA))
    parser.add_argument("--id", default="000001")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args()
    frame = KittiObjectFrames(args.data, ids=[args.id])[0]
    T = frame.T_cam_lidar.float()
    start = perturb(T, torch.tensor([[0.08, -0.05, 0.12, 0.03, -0.04, 0.02]]))[0]
    depths = {
        name: depth_map(frame.points, frame.camera, pose, frame.image_size)
        for name, pose in (("start", start), ("result", T))
    }
    device = torch.device("cpu")
    poses = {"start": start, "result": T}
    times, sizes = {}, {}
    with tempfile.TemporaryDirectory() as folder:
        runs = {
            "overlay": (
                lambda p: plot_overlays(frame.image, depths, p, overwrite=True),
                lambda p: scatter_overlay(frame.image, depths, p),
            ),
            "edges": (
                lambda p: plot_edge_check(frame.image, frame.points, frame.camera, poses, p, overwrite=True),
                lambda p: scatter_edges(frame.image, frame.points, frame.camera, poses, p),
            ),
        }
        for name, (painted, scatter) in runs.items():
            for kind, draw in (("painted", painted), ("scatter", scatter)):
                png = Path(folder) / f"{name}_{kind}.png"
                times[name, kind] = timed_ms(lambda draw=draw, png=png: draw(png), device, args.repeats)
                sizes[name, kind] = png.stat().st_size / 1e6
    returns = [int((d > 0).sum()) for d in depths.values()]
    print(f"KITTI {args.id}, {frame.image_size[1]}x{frame.image_size[0]} px, {returns} returns in view")
    print(f"{'picture':>8} {'painted ms':>11} {'scatter ms':>11} {'ratio':>6} {'MB painted / scatter':>21}")
    report = {}
    for name in runs:
        painted, scatter = times[name, "painted"], times[name, "scatter"]
        print(
            f"{name:>8} {painted:11.0f} {scatter:11.0f} {painted / scatter:6.2f} "
            f"{sizes[name, 'painted']:10.2f} / {sizes[name, 'scatter']:.2f}"
        )
        report[name] = {"painted_ms": painted, "scatter_ms": scatter, "painted_mb": sizes[name, "painted"]}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

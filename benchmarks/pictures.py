"""Time the overlay picture `kcalib calibrate` writes per frame: dots painted into the image against a scatter plot.

`kcalib calibrate` writes an overlay (image, start, result) and an edge picture for up to 8 frames; on 7 KITTI
frames the pictures took longer than the calibration. ``kcalib.eval.plot_overlays`` paints the returns into the
image (:func:`kcalib.eval.paint_dots`) and writes the PNG at zlib's fastest level. The baseline, in the same process,
draws the same returns as a matplotlib scatter of dots and writes the PNG at the default level (the code before
December 21).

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
from kcalib.eval import plot_overlays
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
    with tempfile.TemporaryDirectory() as folder:
        painted_png, scatter_png = Path(folder) / "painted.png", Path(folder) / "scatter.png"
        painted = timed_ms(
            lambda: plot_overlays(frame.image, depths, painted_png, overwrite=True), device, args.repeats
        )
        scatter = timed_ms(lambda: scatter_overlay(frame.image, depths, scatter_png), device, args.repeats)
        sizes = painted_png.stat().st_size / 1e6, scatter_png.stat().st_size / 1e6
    returns = [int((d > 0).sum()) for d in depths.values()]
    print(f"KITTI {args.id}, {frame.image_size[1]}x{frame.image_size[0]} px, {returns} returns in view")
    print(f"{'overlay':>8} {'painted ms':>11} {'scatter ms':>11} {'ratio':>6} {'MB painted / scatter':>21}")
    print(f"{'':>8} {painted:11.0f} {scatter:11.0f} {painted / scatter:6.2f} {sizes[0]:10.2f} / {sizes[1]:.2f}")
    if args.json:
        report = {"painted_ms": painted, "scatter_ms": scatter, "painted_mb": sizes[0], "scatter_mb": sizes[1]}
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

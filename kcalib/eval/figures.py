"""The paper's figures: error against miscalibration magnitude, error histograms, depth-over-image overlays."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from kcalib.eval.evaluate import EvalReport  # noqa: E402


def _refuse_overwrite(path: Path, overwrite: bool) -> Path:
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; not overwritten")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def depth_overlay(image: torch.Tensor, depth: torch.Tensor, max_depth: float = 50.0) -> np.ndarray:
    """Colour the pixels hit by a point over a dimmed image (jet colormap: near blue, far red).

    Args:
        image: RGB ``(3, H, W)`` in ``[0, 1]``.
        depth: depth map ``(1, H, W)`` in metres, 0 = no return.
        max_depth: depth mapped to the end of the colormap.

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    rgb = image.detach().permute(1, 2, 0).cpu().numpy() * 0.55
    d = depth.detach()[0].cpu().numpy()
    hit = d > 0
    rgb[hit] = plt.get_cmap("jet")(np.clip(d[hit] / max_depth, 0.0, 1.0))[:, :3]
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def plot_overlays(
    image: torch.Tensor,
    depths: dict[str, torch.Tensor],
    path: str | Path,
    overwrite: bool = False,
    max_depth: float | None = None,
) -> Path:
    """Draw the paper's Figure 4 for a person to judge: the image, then each named depth map over it.

    Every LiDAR return is a dot sized to the image (about 2 px on a 1242-px-wide KITTI image, more on wider ones),
    coloured by depth (turbo, with a colour bar in metres), over the image dimmed to half brightness, so that the
    start, the result and the truth can be compared panel by panel.

    Args:
        image: RGB ``(3, H, W)`` in ``[0, 1]``.
        depths: name -> depth map ``(1, H, W)`` in metres (0 = no return), e.g. ``{"start": ..., "result": ...}``.
        path: PNG to write.
        overwrite: replace an existing file.
        max_depth: the colour bar's top; default the 95th percentile of the depths shown.
    """
    path = _refuse_overwrite(path, overwrite)
    rgb = image.detach().permute(1, 2, 0).cpu().numpy()
    height, width = rgb.shape[:2]
    hits = {name: d.detach()[0].cpu().numpy() for name, d in depths.items()}
    values = np.concatenate([d[d > 0] for d in hits.values()] or [np.ones(1)])
    top = max_depth or float(np.percentile(values, 95)) if values.size else 50.0
    fig_width, dpi = 12.0, 110
    panels = 1 + len(hits)
    fig, axes = plt.subplots(panels, 1, figsize=(fig_width, fig_width * height / width * panels + 0.35 * panels),
                             squeeze=False)  # fmt: skip
    axes = axes[:, 0]
    axes[0].imshow(rgb)
    axes[0].set_title("RGB input", fontsize=9)
    radius_px = max(1.0, width / 1242.0)  # dot radius in image pixels
    size = (2 * radius_px * fig_width * dpi / width * 72.0 / dpi) ** 2  # matplotlib marker area in points^2
    scatter = None
    for ax, (name, d) in zip(axes[1:], hits.items(), strict=True):
        ax.imshow(rgb * 0.5)
        v, u = np.nonzero(d > 0)
        scatter = ax.scatter(u, v, c=d[v, u], s=size, cmap="turbo", vmin=0.0, vmax=top, linewidths=0, marker="o")
        ax.set_title(f"{name} ({len(u)} returns in view)", fontsize=9)
    for ax in axes:
        ax.set_xlim(-0.5, width - 0.5)
        ax.set_ylim(height - 0.5, -0.5)
        ax.axis("off")
    fig.tight_layout()
    if scatter is not None:
        bar = fig.colorbar(scatter, ax=list(axes), fraction=0.02, pad=0.01)
        bar.set_label("depth (m)")
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_error_vs_miscalibration(report: EvalReport, path: str | Path, overwrite: bool = False, bins: int = 8) -> Path:
    """Plot the paper's Figure 5 (top): rotation and translation error against the input miscalibration size."""
    path = _refuse_overwrite(path, overwrite)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    pairs = [
        (report.initial.angle, report.predicted.angle, "input rotation error (deg)", "rotation error (deg)"),
        (100 * report.initial.translation, 100 * report.predicted.translation, "input translation error (cm)",
         "translation error (cm)"),
    ]  # fmt: skip
    for ax, (x, y, xlabel, ylabel) in zip(axes, pairs, strict=True):
        x, y = x.double().cpu().numpy(), y.double().cpu().numpy()
        ax.scatter(x, y, s=6, alpha=0.4, label="samples")
        edges = np.linspace(x.min(), x.max(), bins + 1)
        which = np.clip(np.digitize(x, edges) - 1, 0, bins - 1)
        centres = [(edges[i] + edges[i + 1]) / 2 for i in range(bins) if (which == i).any()]
        medians = [np.median(y[which == i]) for i in range(bins) if (which == i).any()]
        ax.plot(centres, medians, "r-o", label="median per bin")
        ax.plot([0, x.max()], [0, x.max()], "k--", lw=0.8, label="no correction")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_error_histograms(report: EvalReport, path: str | Path, overwrite: bool = False) -> Path:
    """Plot the paper's Figure 5 (bottom): histograms of the per-axis rotation and translation errors."""
    path = _refuse_overwrite(path, overwrite)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    e = report.predicted
    for name, values in (("roll", e.roll), ("pitch", e.pitch), ("yaw", e.yaw)):
        axes[0].hist(values.double().cpu().numpy(), bins=30, alpha=0.5, label=name)
    for name, values in (("X", e.x), ("Y", e.y), ("Z", e.z)):
        axes[1].hist(100 * values.double().cpu().numpy(), bins=30, alpha=0.5, label=name)
    axes[0].set_xlabel("absolute rotation error (deg)")
    axes[1].set_xlabel("absolute translation error (cm)")
    for ax in axes:
        ax.set_ylabel("samples")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_landscape(check: object, path: str | Path, overwrite: bool = False) -> Path:
    """Plot a health check (:func:`kcalib.refine.landscape`): each axis' score, per frame and mean, and the pairs.

    Args:
        check: a :class:`kcalib.refine.landscape.Landscape`.
        path: PNG to write.
        overwrite: replace an existing file.
    """
    path = _refuse_overwrite(path, overwrite)
    axes_checks = list(check.axes.values())  # type: ignore[attr-defined]
    pairs = list(check.pairs.items())  # type: ignore[attr-defined]
    columns = max(len(axes_checks) // 2, len(pairs), 1)
    rows = 2 + (1 if pairs else 0)
    fig, grid = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.2 * rows), squeeze=False)
    for k, a in enumerate(axes_checks):
        ax = grid[k // columns, k % columns]
        offsets = np.asarray(a.offsets)
        for curve in a.per_frame:
            curve = np.asarray(curve)
            ax.plot(offsets, curve - curve.mean() + np.mean(a.score), color="0.7", lw=0.8)
        ax.plot(offsets, a.score, color="C0", lw=2, label="mean over frames")
        ax.axvline(0.0, color="k", lw=0.8, ls="--")
        ax.axvline(a.peak, color="C3", lw=1.2)
        ax.set_xlabel(f"{a.axis} offset ({a.unit})")
        ax.set_title(f"{a.axis}: {a.verdict}", fontsize=8)
    for k, (name, pair) in enumerate(pairs):
        ax = grid[2, k]
        first, second = pair["offsets"]
        ax.imshow(np.asarray(pair["score"]).T, origin="lower", aspect="auto", cmap="viridis",
                  extent=(first[0], first[-1], second[0], second[-1]))  # fmt: skip
        ax.plot(*pair["peak"], "r+", ms=12)
        ax.plot(0.0, 0.0, "wx", ms=8)
        ax.set_xlabel(pair["axes"][0])
        ax.set_ylabel(pair["axes"][1])
        ax.set_title(f"{name} (x: given, +: peak)", fontsize=8)
    fig.suptitle("kcalib check: score around the given extrinsic (grey: frames, shifted to the mean; red: peak)",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

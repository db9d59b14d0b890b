"""The paper's figures: error against miscalibration magnitude, error histograms, depth-over-image overlays."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib.patches
import numpy as np
import torch
from matplotlib import colormaps
from matplotlib.figure import Figure

from kcalib.eval.evaluate import EvalReport

# Figures are drawn on matplotlib.figure.Figure, never through pyplot, so importing kcalib leaves the user's
# matplotlib backend and open figures alone.

# Pictures of camera images barely compress: zlib's fastest level writes a KITTI overlay in 0.5 s instead of 1.8 s, for
# 16% more bytes.
_PHOTO_PNG = {"compress_level": 1}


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
    rgb[hit] = colormaps["jet"](np.clip(d[hit] / max_depth, 0.0, 1.0))[:, :3]
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def paint_dots(canvas: np.ndarray, v: np.ndarray, u: np.ndarray, colors: np.ndarray, side: int) -> np.ndarray:
    """Paint square dots of ``side`` pixels on ``canvas`` in place, later dots over earlier ones where they overlap.

    Painting into the image and showing it once is what makes a picture of 20k returns take a fraction of a second;
    a matplotlib scatter of them took 2-3 s to draw and encode per overlay.

    Args:
        canvas: ``(H, W, 3)`` float RGB in ``[0, 1]``.
        v, u: ``(N,)`` integer pixel rows and columns of the dots' centres (outside the canvas: left out).
        colors: ``(N, 3)`` RGB in ``[0, 1]``, or one ``(3,)`` colour for all.
        side: the dots' side in pixels (at least 1).

    Returns:
        ``canvas``.

    Example:
        >>> canvas = paint_dots(np.zeros((4, 4, 3)), np.array([1]), np.array([1]), np.ones(3), side=2)
        >>> int(canvas[..., 0].sum())
        4
    """
    if side < 1:
        raise ValueError(f"side must be at least 1 pixel, got {side}")
    height, width = canvas.shape[:2]
    colors = np.broadcast_to(np.asarray(colors, dtype=canvas.dtype), (len(v), 3))
    steps = np.arange(side) - (side - 1) // 2
    rows = (np.asarray(v)[:, None, None] + steps[None, :, None]).repeat(side, 2).reshape(-1)
    cols = (np.asarray(u)[:, None, None] + steps[None, None, :]).repeat(side, 1).reshape(-1)
    owner = np.arange(len(v)).repeat(side * side)
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    rows, cols, owner = rows[inside], cols[inside], owner[inside]
    # Where dots overlap the last one painted wins: keep each pixel's last occurrence.
    pixel = rows * width + cols
    _, last = np.unique(pixel[::-1], return_index=True)
    last = len(pixel) - 1 - last
    canvas[rows[last], cols[last]] = colors[owner[last]]
    return canvas


def plot_overlays(
    image: torch.Tensor,
    depths: dict[str, torch.Tensor],
    path: str | Path,
    overwrite: bool = False,
    max_depth: float | None = None,
    title: str | None = None,
) -> Path:
    """Draw the paper's Figure 4 for a person to judge: the image, then each named depth map over it.

    Every LiDAR return is a dot sized to the image (2 px on a 1242-px-wide KITTI image, more on wider ones), coloured
    by depth (turbo, with a colour bar in metres; near dots over far ones), over the image dimmed to half brightness,
    so that the start, the result and the truth can be compared panel by panel.

    Args:
        image: RGB ``(3, H, W)`` in ``[0, 1]``.
        depths: name -> depth map ``(1, H, W)`` in metres (0 = no return), e.g. ``{"start": ..., "result": ...}``.
        path: PNG to write.
        overwrite: replace an existing file.
        max_depth: the colour bar's top; default the 95th percentile of the depths shown.
        title: a line over the figure (e.g. :func:`pose_error_title` or the check's verdict).
    """
    import matplotlib.cm
    import matplotlib.colors

    path = _refuse_overwrite(path, overwrite)
    rgb = image.detach().permute(1, 2, 0).cpu().numpy().astype(np.float64)
    height, width = rgb.shape[:2]
    hits = {name: d.detach()[0].cpu().numpy() for name, d in depths.items()}
    values = np.concatenate([d[d > 0] for d in hits.values()] or [np.ones(1)])
    depth_top = max_depth or float(np.percentile(values, 95)) if values.size else 50.0
    side = max(2, round(2 * width / 1242.0))
    turbo = colormaps["turbo"]
    panels, names = [rgb], ["RGB input"]
    for name, d in hits.items():
        v, u = np.nonzero(d > 0)
        far_first = np.argsort(-d[v, u], kind="stable")
        v, u = v[far_first], u[far_first]
        panels.append(paint_dots(rgb * 0.5, v, u, turbo(np.clip(d[v, u] / depth_top, 0.0, 1.0))[:, :3], side))
        names.append(f"{name} ({len(u)} returns in view)")
    # One picture at one image pixel per screen pixel: the panels stacked under a strip for each title, and a colour
    # bar to the right. Laid out by hand, so matplotlib draws it once (no resampling, no layout passes).
    dpi, strip, bar_px = 100, 24, 90
    columns = width + bar_px
    # About 7 px a character at 10 pt: a title wider than the picture goes on more lines.
    title = textwrap.fill(title, max(20, columns // 7)) if title else None
    heading = 16 * (title.count("\n") + 1) + 14 if title else 0
    strip_tops = [heading + k * (strip + height) for k in range(len(panels))]
    rows = strip_tops[-1] + strip + height
    canvas = np.ones((rows, width, 3))
    fig = Figure(figsize=(columns / dpi, rows / dpi), dpi=dpi)
    for strip_top, panel, name in zip(strip_tops, panels, names, strict=True):
        canvas[strip_top + strip : strip_top + strip + height] = panel
        fig.text(
            0.5 * width / columns, 1.0 - (strip_top + strip / 2) / rows, name, ha="center", va="center", fontsize=9
        )
    picture = fig.add_axes((0.0, 0.0, width / columns, 1.0))
    picture.imshow(np.clip(canvas, 0.0, 1.0), interpolation="nearest", aspect="auto")
    picture.axis("off")
    if title:
        fig.text(0.5, 1.0 - heading / 2 / rows, title, ha="center", va="center", fontsize=10)
    if hits:
        depth_rows = rows - strip_tops[1] - strip  # the bar spans the middle 80% of the depth panels
        bar = fig.add_axes(((width + 10) / columns, 0.1 * depth_rows / rows, 14 / columns, 0.8 * depth_rows / rows))
        scale = matplotlib.cm.ScalarMappable(matplotlib.colors.Normalize(0.0, depth_top), turbo)
        fig.colorbar(scale, cax=bar).set_label("depth (m)")
    fig.savefig(path, dpi=dpi, pil_kwargs=_PHOTO_PNG)
    return path


def pose_error_title(T: torch.Tensor, T_gt: torch.Tensor, name: str = "result") -> str:
    """One line of per-axis errors of ``T`` against ``T_gt`` (``(4, 4)`` each), for a figure's title.

    Example:
        >>> pose_error_title(torch.eye(4), torch.eye(4))
        'result vs truth: roll 0.00 pitch 0.00 yaw 0.00 deg, X 0.0 Y 0.0 Z 0.0 cm'
    """
    from kcalib.geometry import pose_errors

    e = pose_errors(T.double(), T_gt.double())
    return (
        f"{name} vs truth: roll {float(e.roll):.2f} pitch {float(e.pitch):.2f} yaw {float(e.yaw):.2f} deg, "
        f"X {100 * float(e.x):.1f} Y {100 * float(e.y):.1f} Z {100 * float(e.z):.1f} cm"
    )


def _edge_crop(lidar: np.ndarray, image: np.ndarray, crop: tuple[int, int]) -> tuple[int, int]:
    """Top-left corner of the ``crop`` window where most LiDAR edges lie within 3 px of an image edge.

    Structure with both kinds of edge (poles, cars, walls) is where an offset shows; foliage has many LiDAR edges
    and few strong image edges, a textured road the reverse.
    """
    near = torch.nn.functional.max_pool2d(torch.from_numpy(image.astype(np.float32))[None, None], 7, 1, 3)[0, 0]
    hits = torch.from_numpy(lidar.astype(np.float64)) * near.double()
    # Window sums from a summed-area table, every 8 px: O(H W) where pooling with the window is O(H W crop) (1 s on
    # a 1600 x 900 image).
    table = torch.nn.functional.pad(hits.cumsum(0).cumsum(1), (1, 0, 1, 0))
    height, width = hits.shape
    top = torch.arange(0, height - crop[0] + 1, 8)[:, None]
    left = torch.arange(0, width - crop[1] + 1, 8)[None, :]
    bottom, right = top + crop[0], left + crop[1]
    counts = table[bottom, right] - table[top, right] - table[bottom, left] + table[top, left]
    row, col = divmod(int(counts.argmax()), counts.shape[1])
    return 8 * row, 8 * col


def plot_edge_check(
    image: torch.Tensor,
    points: torch.Tensor,
    K: torch.Tensor,
    poses: dict[str, torch.Tensor],
    path: str | Path,
    overwrite: bool = False,
    crop: tuple[int, int] | None = None,
    title: str | None = None,
) -> Path:
    """Draw image edges and LiDAR depth edges in two colours on a zoomed crop, one panel per pose.

    Cyan: Canny edges of the image (:func:`kcalib.render.image_edges`). Red: the near side of the depth
    discontinuities of the scan (:func:`kcalib.render.lidar_edge_points`) projected with each pose. With the right
    extrinsic the red outlines of poles, cars and walls lie on cyan ones; an offset shows as a shift between the
    two. The crop is the window where most LiDAR edges of the last pose lie near image edges, the same window in every
    panel; a full-image inset frames where it lies.

    Args:
        image: RGB ``(3, H, W)`` in ``[0, 1]``.
        points: ``(N, 3|4)`` LiDAR points.
        K: ``(3, 3)`` camera matrix, or a :class:`~kcalib.geometry.Camera` (with distortion).
        poses: name -> ``T_cam_lidar (4, 4)``, e.g. ``{"start": T0, "result": T1, "truth": T2}``.
        path: PNG to write.
        overwrite: replace an existing file.
        crop: ``(height, width)`` of the zoomed window in pixels; default half the image height and a third of
            its width (at least 160 px).
        title: a line over the figure.
    """
    from kcalib.geometry import lidar_to_pixels
    from kcalib.render import image_edges, lidar_edge_points

    path = _refuse_overwrite(path, overwrite)
    if not poses:
        raise ValueError("poses must name at least one T_cam_lidar")
    height, width = image.shape[-2:]
    crop = crop or (min(height, max(160, height // 2)), min(width, max(160, width // 3)))
    if not (0 < crop[0] <= height and 0 < crop[1] <= width):
        raise ValueError(f"crop {crop} must fit the {height}x{width} image")
    cyan = image_edges(image[None].detach().float())[0, 0].cpu().numpy()
    edge_points = lidar_edge_points(points)
    red = {}
    for name, T in poses.items():
        uv, _, valid = lidar_to_pixels(edge_points[None], K, T[None].to(edge_points.dtype))
        u, v = (uv[0] + 0.5).floor().long().unbind(-1)
        keep = valid[0] & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        mask = np.zeros((height, width), dtype=bool)
        mask[v[keep].numpy(), u[keep].numpy()] = True
        red[name] = mask
    top, left = _edge_crop(list(red.values())[-1], cyan, crop)
    window = (slice(top, top + crop[0]), slice(left, left + crop[1]))
    rgb = image.detach().permute(1, 2, 0).cpu().numpy()
    fig_width, dpi = 5.0 * len(poses), 110
    fig = Figure(figsize=(fig_width, 5.0 * crop[0] / crop[1] + 0.6 + (0.3 if title else 0.0)))
    axes = fig.subplots(1, len(poses), squeeze=False)[0]
    radius_px = max(0.6, crop[1] / 500.0)
    size = (2 * radius_px * 5.0 * dpi / crop[1] * 72.0 / dpi) ** 2
    for ax, (name, edges) in zip(axes, red.items(), strict=True):
        ax.imshow(rgb[window] * 0.45)
        v, u = np.nonzero(cyan[window])
        ax.scatter(u, v, s=size * 0.5, c="#00e5ff", linewidths=0, marker="s", label="image edges")
        v, u = np.nonzero(edges[window])
        ax.scatter(u, v, s=size * 2.0, c="#ff2a2a", linewidths=0, marker="o", label="LiDAR depth edges")
        ax.set_title(f"{name}: {int(edges.sum())} depth-edge returns", fontsize=9)
        ax.set_xlim(-0.5, crop[1] - 0.5)
        ax.set_ylim(crop[0] - 0.5, -0.5)
        ax.axis("off")
    inset = axes[0].inset_axes((0.0, 0.0, 0.3, 0.3 * crop[1] / crop[0] * height / width))
    inset.imshow(rgb)
    inset.add_patch(matplotlib.patches.Rectangle((left, top), crop[1], crop[0], fill=False, color="yellow", lw=1))
    inset.axis("off")
    axes[-1].legend(loc="lower right", fontsize=8, markerscale=2, framealpha=0.7)
    fig.suptitle((title + "\n" if title else "") + f"crop {crop[1]}x{crop[0]} px at ({left}, {top})", fontsize=9)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - (0.5 if title else 0.3) / fig.get_figheight()))
    fig.savefig(path, dpi=dpi, bbox_inches="tight", pil_kwargs=_PHOTO_PNG)
    return path


def plot_error_vs_miscalibration(report: EvalReport, path: str | Path, overwrite: bool = False, bins: int = 8) -> Path:
    """Plot the paper's Figure 5 (top): rotation and translation error against the input miscalibration size."""
    path = _refuse_overwrite(path, overwrite)
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    pairs = [
        (report.initial.angle, report.predicted.angle, "input rotation error (deg)", "rotation error (deg)"),
        (
            100 * report.initial.translation,
            100 * report.predicted.translation,
            "input translation error (cm)",
            "translation error (cm)",
        ),
    ]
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
    return path


def plot_error_histograms(report: EvalReport, path: str | Path, overwrite: bool = False) -> Path:
    """Plot the paper's Figure 5 (bottom): histograms of the per-axis rotation and translation errors."""
    path = _refuse_overwrite(path, overwrite)
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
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
    fig = Figure(figsize=(4.2 * columns, 3.2 * rows))
    grid = fig.subplots(rows, columns, squeeze=False)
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
        ax.imshow(
            np.asarray(pair["score"]).T,
            origin="lower",
            aspect="auto",
            cmap="viridis",
            extent=(first[0], first[-1], second[0], second[-1]),
        )
        ax.plot(*pair["peak"], "r+", ms=12)
        ax.plot(0.0, 0.0, "wx", ms=8)
        ax.set_xlabel(pair["axes"][0])
        ax.set_ylabel(pair["axes"][1])
        ax.set_title(f"{name} (x: given, +: peak)", fontsize=8)
    fig.suptitle(
        "kcalib check: score around the given extrinsic (grey: frames, shifted to the mean; red: peak)", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path

"""The paper's figures: error against miscalibration magnitude, error histograms, depth-over-image overlays."""

from __future__ import annotations

import textwrap
from pathlib import Path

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
_CYAN, _RED = np.array([0.0, 0.9, 1.0]), np.array([1.0, 0.165, 0.165])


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


def _pixel_figure(canvas: np.ndarray, margin_px: int = 0, dpi: int = 100) -> Figure:
    """Show ``canvas`` ``(rows, columns, 3)`` in a figure at one pixel per pixel, ``margin_px`` blank columns right.

    Laid out by hand, so matplotlib draws the picture once (no resampling, no layout passes: with subplots, a
    scatter and a tight bounding box a KITTI overlay took 2.6 s). Text and axes go on it in canvas pixels
    (:func:`_pixel_text`, :func:`_pixel_box`).
    """
    rows, columns = canvas.shape[:2]
    fig = Figure(figsize=((columns + margin_px) / dpi, rows / dpi), dpi=dpi)
    picture = fig.add_axes(_pixel_box(fig, 0, 0, columns, rows))
    picture.imshow(np.clip(canvas, 0.0, 1.0), interpolation="nearest", aspect="auto")
    picture.axis("off")
    return fig


def _pixel_box(fig: Figure, left: float, top: float, width: float, height: float) -> tuple[float, ...]:
    """Return the figure-fraction rectangle of a box given in pixels from the figure's top left corner."""
    columns, rows = fig.get_figwidth() * fig.dpi, fig.get_figheight() * fig.dpi
    return (left / columns, 1.0 - (top + height) / rows, width / columns, height / rows)


def _pixel_text(fig: Figure, x: float, y: float, text: str, **style) -> None:
    """Centre ``text`` on the pixel ``(x, y)`` from the figure's top left corner."""
    left, bottom, _, _ = _pixel_box(fig, x, y, 0, 0)
    fig.text(left, bottom, text, ha="center", va="center", **style)


def _wrapped(title: str | None, columns: int) -> tuple[str | None, int]:
    """``title`` wrapped to a picture ``columns`` pixels wide (about 7 px a character at 10 pt), and its height."""
    if not title:
        return None, 0
    title = "\n".join(textwrap.fill(line, max(20, columns // 7)) for line in title.splitlines())
    return title, 16 * (title.count("\n") + 1) + 14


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
    # The panels stacked, each under a strip for its name, and a colour bar to the right.
    strip, bar_px = 24, 90
    title, heading = _wrapped(title, width + bar_px)
    strip_tops = [heading + k * (strip + height) for k in range(len(panels))]
    canvas = np.ones((strip_tops[-1] + strip + height, width, 3))
    for strip_top, panel in zip(strip_tops, panels, strict=True):
        canvas[strip_top + strip : strip_top + strip + height] = panel
    fig = _pixel_figure(canvas, bar_px)
    for strip_top, name in zip(strip_tops, names, strict=True):
        _pixel_text(fig, width / 2, strip_top + strip / 2, name, fontsize=9)
    if title:
        _pixel_text(fig, (width + bar_px) / 2, heading / 2, title, fontsize=10)
    if hits:
        depth_top_row, depth_rows = strip_tops[1] + strip, len(canvas) - strip_tops[1] - strip
        bar = fig.add_axes(_pixel_box(fig, width + 10, depth_top_row + 0.1 * depth_rows, 14, 0.8 * depth_rows))
        scale = matplotlib.cm.ScalarMappable(matplotlib.colors.Normalize(0.0, depth_top), turbo)
        fig.colorbar(scale, cax=bar).set_label("depth (m)")
    fig.savefig(path, pil_kwargs=_PHOTO_PNG)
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
    from kcalib.render import window_max

    near = window_max(torch.from_numpy(image.astype(np.float32)), 7)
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


def edge_masks(
    image: torch.Tensor, points: torch.Tensor, K: torch.Tensor, poses: dict[str, torch.Tensor]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Find the two kinds of edge :func:`plot_edge_check` draws, as pixel masks of the image.

    Args:
        image: RGB ``(3, H, W)`` in ``[0, 1]``.
        points: ``(N, 3|4)`` LiDAR points.
        K: ``(3, 3)`` camera matrix, or a :class:`~kcalib.geometry.Camera` (with distortion).
        poses: name -> ``T_cam_lidar (4, 4)`` (LiDAR -> camera).

    Returns:
        ``(H, W)`` bool Canny edges of the image, and name -> ``(H, W)`` bool pixels hit by the scan's depth-edge
        points (:func:`kcalib.render.lidar_edge_points`) projected with that pose.

    Example:
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> image_mask, lidar = edge_masks(torch.rand(3, 64, 128), pts, K, {"start": torch.eye(4)})
        >>> image_mask.shape, lidar["start"].shape
        ((64, 128), (64, 128))
    """
    from kcalib.geometry import lidar_to_pixels
    from kcalib.render import image_edges, lidar_edge_points

    height, width = image.shape[-2:]
    image_mask = image_edges(image[None].detach().float())[0, 0].cpu().numpy().astype(bool)
    edge_points = lidar_edge_points(points)
    lidar = {}
    for name, T in poses.items():
        uv, _, valid = lidar_to_pixels(edge_points[None], K, T[None].to(edge_points.dtype))
        u, v = (uv[0] + 0.5).floor().long().unbind(-1)
        keep = valid[0] & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        mask = np.zeros((height, width), dtype=bool)
        mask[v[keep].cpu().numpy(), u[keep].cpu().numpy()] = True
        lidar[name] = mask
    return image_mask, lidar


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
    path = _refuse_overwrite(path, overwrite)
    if not poses:
        raise ValueError("poses must name at least one T_cam_lidar")
    height, width = image.shape[-2:]
    crop = crop or (min(height, max(160, height // 2)), min(width, max(160, width // 3)))
    if not (0 < crop[0] <= height and 0 < crop[1] <= width):
        raise ValueError(f"crop {crop} must fit the {height}x{width} image")
    cyan, red = edge_masks(image, points, K, poses)
    top, left = _edge_crop(list(red.values())[-1], cyan, crop)
    window = (slice(top, top + crop[0]), slice(left, left + crop[1]))
    rgb = image.detach().permute(1, 2, 0).cpu().numpy().astype(np.float64)
    # The crops side by side, each at the whole zoom nearest 500 px wide under a strip for its name; a legend below.
    zoom = max(1, round(500 / crop[1]))
    panel_h, panel_w = zoom * crop[0], zoom * crop[1]
    gap, strip, legend = 12, 24, 26
    title, heading = _wrapped(
        (title + "\n" if title else "") + f"crop {crop[1]}x{crop[0]} px at ({left}, {top})",
        len(poses) * (panel_w + gap),
    )
    canvas = np.ones((heading + strip + panel_h + legend, len(poses) * (panel_w + gap) - gap, 3))
    lefts = [k * (panel_w + gap) for k in range(len(poses))]
    rows = slice(heading + strip, heading + strip + panel_h)
    for x, edges in zip(lefts, red.values(), strict=True):
        panel = (rgb[window] * 0.45).repeat(zoom, 0).repeat(zoom, 1)
        v, u = np.nonzero(cyan[window])
        paint_dots(panel, zoom * v + zoom // 2, zoom * u + zoom // 2, _CYAN, zoom)  # one image pixel each
        v, u = np.nonzero(edges[window])
        paint_dots(panel, zoom * v + zoom // 2, zoom * u + zoom // 2, _RED, 2 * zoom)  # two: they are sparse
        canvas[rows, x : x + panel_w] = panel
    # Where the crop lies: the whole image, a third of the first panel wide, in its corner, the crop framed in yellow.
    step = max(1, int(np.ceil(width / (panel_w * 0.3))))
    thumb = rgb[::step, ::step].copy()
    y0, x0, y1, x1 = top // step, left // step, (top + crop[0] - 1) // step, (left + crop[1] - 1) // step
    thumb[y0, x0 : x1 + 1] = thumb[y1, x0 : x1 + 1] = thumb[y0 : y1 + 1, x0] = thumb[y0 : y1 + 1, x1] = (1.0, 1.0, 0.0)
    thumb = thumb[:panel_h, :panel_w]
    canvas[rows.stop - len(thumb) : rows.stop, : thumb.shape[1]] = thumb
    fig = _pixel_figure(canvas)
    for x, (name, edges) in zip(lefts, red.items(), strict=True):
        _pixel_text(
            fig, x + panel_w / 2, heading + strip / 2, f"{name}: {int(edges.sum())} depth-edge returns", fontsize=9
        )
    _pixel_text(fig, canvas.shape[1] / 2, heading / 2, title, fontsize=9)
    below = heading + strip + panel_h + legend / 2
    _pixel_text(fig, canvas.shape[1] / 2 - 90, below, "image edges (Canny)", fontsize=9, color="#00a5bb")
    _pixel_text(fig, canvas.shape[1] / 2 + 90, below, "LiDAR depth edges", fontsize=9, color="#e01b1b")
    fig.savefig(path, pil_kwargs=_PHOTO_PNG)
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
    split = getattr(check, "range_split_m", None)
    scored = f"; points nearer and farther than {split:g} m weighed alike, tz on all points" if split else ""
    fig.suptitle(
        f"kcalib check: score around the given extrinsic (grey: frames, shifted to the mean; red: peak{scored})",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path

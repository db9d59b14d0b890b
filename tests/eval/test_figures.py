import numpy as np
import pytest
import torch
from matplotlib import colormaps

from kcalib.data import SimulatorConfig, SyntheticFrames
from kcalib.eval import (
    paint_dots,
    plot_edge_check,
    plot_error_histograms,
    plot_error_vs_miscalibration,
    plot_overlays,
    pose_error_title,
)
from kcalib.eval.figures import _edge_crop
from kcalib.geometry import vec_to_transform
from tests.eval.conftest import SIZE


def test_figures(report, tmp_path):
    for fn, name in ((plot_error_vs_miscalibration, "curve.png"), (plot_error_histograms, "hist.png")):
        path = fn(report, tmp_path / name)
        assert path.stat().st_size > 5000
        with pytest.raises(FileExistsError):
            fn(report, tmp_path / name)
    depth = torch.zeros(1, *SIZE)
    depth[0, 10:20, 30:60] = 12.0
    image = torch.full((3, *SIZE), 0.2)
    path = plot_overlays(image, {"input": depth, "predicted": depth}, tmp_path / "overlay.png", max_depth=20.0)
    assert path.stat().st_size > 5000
    from skimage import io

    picture = io.imread(path)[..., :3].astype(float)
    assert picture.shape[0] > 2.5 * picture.shape[1] * SIZE[0] / SIZE[1]  # three panels stacked
    # The dots are drawn in colour (turbo at 12 of 20 m: orange-yellow) on the grey image: some pixels are not grey.
    assert (picture.max(-1) - picture.min(-1) > 60).mean() > 0.002


def test_paint_dots_paints_centred_squares_the_last_on_top_and_leaves_out_what_falls_outside():
    canvas = paint_dots(np.zeros((6, 6, 3)), np.array([2, 3, 0]), np.array([2, 3, 5]), np.eye(3), side=3)
    red, green, blue = (canvas[..., c] == 1 for c in range(3))
    assert red[1:4, 1:4].sum() == 5  # the first dot, where the second does not cover it
    assert green[2:5, 2:5].all() and green.sum() == 9  # the second over the first
    assert blue.sum() == 4 and blue[0:2, 4:6].all()  # the third, clipped at the corner
    assert (canvas.sum(-1) <= 1).all()
    even = paint_dots(np.zeros((4, 4, 3)), np.array([1]), np.array([1]), np.ones(3), side=2)
    assert even[..., 0].sum() == 4 and even[1:3, 1:3, 0].all()
    with pytest.raises(ValueError, match="side"):
        paint_dots(np.zeros((4, 4, 3)), np.array([1]), np.array([1]), np.ones(3), side=0)


def test_overlay_puts_near_returns_over_far_ones(tmp_path):
    from skimage import io

    size = (40, 80)
    depth = torch.zeros(1, *size)
    depth[0, 20, 40], depth[0, 20, 41] = 1.0, 30.0  # a near and a far return whose 2-px dots overlap
    path = plot_overlays(torch.zeros(3, *size), {"depth": depth}, tmp_path / "o.png", max_depth=30.0)
    picture = io.imread(path)[..., :3].astype(int)
    turbo = [np.array(colormaps["turbo"](x)[:3]) * 255 for x in (1 / 30, 1.0)]
    near, far = ((np.abs(picture - colour).sum(-1) < 10).sum() for colour in turbo)
    # The near dot stays whole (4 pixels); of the far one only what the near one does not cover shows (2).
    assert near == 4 and far == 2


def test_edge_check_picture_draws_both_edge_kinds_on_the_busiest_crop(tmp_path):
    from skimage import io

    frame = SyntheticFrames(1, seed=2, config=SimulatorConfig(image_size=(120, 400), focal=230.0))[0]
    T_off = vec_to_transform(torch.tensor([0.0, 0.03, 0.0]), torch.tensor([0.0, 0.0, 0.0])) @ frame.T_cam_lidar
    title = pose_error_title(T_off, frame.T_cam_lidar, "start")
    assert title.startswith("start vs truth: roll") and "cm" in title
    path = plot_edge_check(
        frame.image,
        frame.points,
        frame.K,
        {"start": T_off, "truth": frame.T_cam_lidar},
        tmp_path / "edges.png",
        title=title,
    )
    picture = io.imread(path)[..., :3].astype(int)
    red = (picture[..., 0] > 200) & (picture[..., 1] < 90) & (picture[..., 2] < 90)
    cyan = (picture[..., 0] < 80) & (picture[..., 1] > 180) & (picture[..., 2] > 200)
    assert red.sum() > 50 and cyan.sum() > 50
    with pytest.raises(FileExistsError):
        plot_edge_check(frame.image, frame.points, frame.K, {"truth": frame.T_cam_lidar}, path)
    with pytest.raises(ValueError, match="crop"):
        plot_edge_check(
            frame.image, frame.points, frame.K, {"truth": frame.T_cam_lidar}, tmp_path / "x.png", crop=(200, 50)
        )


def test_importing_kcalib_leaves_the_matplotlib_backend_alone():
    import subprocess
    import sys

    code = "import matplotlib; matplotlib.use('svg'); import kcalib.eval; print(matplotlib.get_backend())"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "svg"


def test_edge_crop_picks_the_window_that_pooling_picks():
    rng = np.random.default_rng(0)
    for height, width, crop in ((120, 200, (60, 70)), (97, 203, (40, 41)), (64, 64, (64, 64))):
        lidar = rng.random((height, width)) < 0.05
        image = rng.random((height, width)) < 0.1
        near = torch.nn.functional.max_pool2d(torch.from_numpy(image.astype(np.float32))[None, None], 7, 1, 3)
        window = torch.from_numpy(lidar.astype(np.float32))[None, None] * near
        pooled = torch.nn.functional.avg_pool2d(window, crop, stride=8)[0, 0]
        row, col = divmod(int(pooled.argmax()), pooled.shape[1])
        assert _edge_crop(lidar, image, crop) == (8 * row, 8 * col)

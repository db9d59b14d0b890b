import json

import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig, Cascade
from kcalib.data import CalibrationDataset, SimulatorConfig, SyntheticFrames
from kcalib.eval import (
    evaluate,
    format_table,
    plot_edge_check,
    plot_error_histograms,
    plot_error_vs_miscalibration,
    plot_overlays,
    pose_error_title,
    save_report,
    summarize_errors,
)
from kcalib.geometry import pose_errors, vec_to_transform

SIZE = (48, 160)


@pytest.fixture(scope="module")
def report():
    frames = SyntheticFrames(
        2, seed=5, config=SimulatorConfig(image_size=SIZE, focal=93.0, beams=32, azimuth_step_deg=0.5)
    )
    frames = [frames[0], frames[1]]
    probe = CalibrationDataset(frames)
    dataset = CalibrationDataset(frames, SIZE, densify_kernel=3, perturbations=probe.fixed_perturbations(6, seed=0))
    torch.manual_seed(0)
    model = CalibDNN(CalibDNNConfig(image_size=SIZE, width=4, aggregation_pool=1, head_grid=(1, 2), densify_kernel=3))
    return evaluate(model, dataset, batch_size=4, progress=False)


def test_summary_names_and_values():
    T_gt = torch.eye(4).expand(4, 4, 4)
    T_pred = vec_to_transform(
        torch.deg2rad(torch.tensor([[0.5, 0, 0], [0, 1.5, 0], [0, 0, 3.0], [0, 0, 0.0]])),
        torch.tensor([[0.01, 0, 0], [0, 0.03, 0], [0, 0, 0.1], [0.0, 0, 0]]),
    )
    s = summarize_errors(pose_errors(T_pred, T_gt))
    assert s["roll_deg"] == pytest.approx(0.125, abs=1e-4) and s["x_m"] == pytest.approx(0.0025, abs=1e-6)
    assert s["mean_rotation_deg"] == pytest.approx(5.0 / 12, abs=1e-4)
    assert s["success_1deg_2.5cm"] == 0.5 and s["success_2deg_5cm"] == 0.75
    assert s["angle_median_deg"] == pytest.approx(0.5, abs=1e-4) and s["samples"] == 4


def test_evaluate_report(report, tmp_path):
    assert report.summary["predicted"]["samples"] == 6 and len(report.names) == 6
    assert report.summary["initial"]["angle_mean_deg"] > 1.0
    assert report.seconds_per_frame > 0
    table = format_table(report)
    assert "initial" in table and "predicted" in table and "ms per frame" in table
    paths = save_report(report, tmp_path)
    metrics = json.loads(paths[0].read_text())
    assert metrics["predicted"]["samples"] == 6 and "rotation" in metrics["conventions"]
    assert len(paths[1].read_text().splitlines()) == 7
    with pytest.raises(FileExistsError):
        save_report(report, tmp_path)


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


def test_cascade_evaluates(report):
    frames = SyntheticFrames(
        1, seed=6, config=SimulatorConfig(image_size=SIZE, focal=93.0, beams=32, azimuth_step_deg=0.5)
    )
    fixed = CalibrationDataset([frames[0]]).fixed_perturbations(2, seed=1)
    dataset = CalibrationDataset([frames[0]], SIZE, densify_kernel=3, perturbations=fixed)
    config = CalibDNNConfig(image_size=SIZE, width=4, aggregation_pool=1, head_grid=(1, 2), densify_kernel=3)
    out = evaluate(Cascade([CalibDNN(config), CalibDNN(config)]), dataset, progress=False)
    assert out.summary["predicted"]["samples"] == 2

import json

import pytest

from kcalib import CalibDNN, CalibDNNConfig, Cascade
from kcalib.data import CalibrationDataset, SimulatorConfig, SyntheticFrames
from kcalib.eval import evaluate, format_table, save_report
from tests.eval.conftest import SIZE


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


def test_cascade_evaluates():
    frames = SyntheticFrames(
        1, seed=6, config=SimulatorConfig(image_size=SIZE, focal=93.0, beams=32, azimuth_step_deg=0.5)
    )
    fixed = CalibrationDataset([frames[0]]).fixed_perturbations(2, seed=1)
    dataset = CalibrationDataset([frames[0]], SIZE, densify_kernel=3, perturbations=fixed)
    config = CalibDNNConfig(image_size=SIZE, width=4, aggregation_pool=1, head_grid=(1, 2), densify_kernel=3)
    out = evaluate(Cascade([CalibDNN(config), CalibDNN(config)]), dataset, progress=False)
    assert out.summary["predicted"]["samples"] == 2

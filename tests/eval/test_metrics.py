import pytest
import torch

from kcalib.eval import summarize_errors
from kcalib.geometry import pose_errors, vec_to_transform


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

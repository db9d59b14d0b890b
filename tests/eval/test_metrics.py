import pytest
import torch

from kcalib.eval import rate_interval, summarize_errors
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


def test_rate_interval_matches_the_published_wilson_intervals():
    # Newcombe (1998), Statistics in Medicine 17, table I: 81 of 263 -> 0.2553-0.3662; 0 of 20 -> 0-0.1611.
    assert rate_interval(81, 263) == pytest.approx((0.2553, 0.3662), abs=1e-4)
    assert rate_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=1e-4)
    low, high = rate_interval(20, 20)
    assert high == 1.0 and low == pytest.approx(1 - 0.1611, abs=1e-4)
    # More trials at the same rate narrow it; a wider coverage widens it.
    assert rate_interval(70, 80)[0] > rate_interval(7, 8)[0]
    assert rate_interval(7, 8, confidence=0.99)[0] < rate_interval(7, 8)[0]


@pytest.mark.parametrize(
    ("successes", "trials", "confidence", "name"),
    [(1, 0, 0.95, "trials"), (9, 8, 0.95, "successes"), (-1, 8, 0.95, "successes"), (1, 8, 1.0, "confidence")],
)
def test_rate_interval_names_the_bad_argument(successes, trials, confidence, name):
    with pytest.raises(ValueError, match=name):
        rate_interval(successes, trials, confidence)

import pytest
import torch

from kcalib.data import Frame, SimulatorConfig, SyntheticFrames
from kcalib.eval import evaluate_rig, group_by_calibration

RIG = SimulatorConfig(
    image_size=(90, 300),
    focal=174.0,
    beams=32,
    azimuth_step_deg=0.3,
    mount_rot_deg=0.0,
    lever_arm_m=0.0,
    focal_jitter=0.0,
)


def test_group_by_calibration_splits_rigs():
    a, b = SyntheticFrames(2, seed=1, config=RIG)[0], SyntheticFrames(2, seed=1, config=RIG)[1]
    other = Frame(a.image, a.points, a.K, a.T_cam_lidar @ torch.diag(torch.tensor([1.0, 1.0, 1.0, 1.0])), "same")
    moved = a.T_cam_lidar.clone()
    moved[0, 3] += 0.01
    c = Frame(a.image, a.points, a.K, moved, "moved")
    groups = group_by_calibration([a, b, other, c])
    assert [len(g) for g in groups] == [3, 1] and groups[1][0].name == "moved"


@pytest.mark.slow
def test_evaluate_rig_reports_errors_success_and_winners():
    frames = [SyntheticFrames(2, seed=10, config=RIG)[i] for i in range(2)]
    report = evaluate_rig(frames, samples=1, max_rot_deg=1.0, max_trans_m=0.05, single_frame=False)
    start, result = report.summary["initial"], report.summary["multi_frame"]
    assert 0.0 < start["mean_rotation_deg"] <= 1.0
    assert {"success_1deg_5cm", "never_worse", "z_m"} <= set(result) and 0.0 <= result["never_worse"] <= 1.0
    # One run: either rate is 0 or 1, and its 95% interval reaches from there to about 0.21 / 0.79.
    for rate, interval in (
        (result["never_worse"], result["never_worse_interval"]),
        (result["success_1deg_5cm"], result["success_interval"]),
    ):
        assert interval == pytest.approx([0.0, 0.7935] if rate == 0 else [0.2065, 1.0], abs=1e-3)
    assert sum(report.summary["winners"].values()) == 1 and report.seconds_per_refinement > 0
    (run,) = report.runs
    assert run["start"]["angle_deg"] == pytest.approx(float(start["angle_mean_deg"]), abs=1e-4)
    assert run["result"]["z_cm"] == pytest.approx(100 * result["z_m"], abs=1e-4)
    assert torch.tensor(run["T_cam_lidar"]).shape == (4, 4) and run["truth_score"] > 1.0
    assert set(run["frame_gains"]) == {f.name for f in frames}
    missed = not (run["result"]["angle_deg"] <= 1.0 and run["result"]["translation_cm"] <= 5.0)
    assert (run["miss"] is not None) == missed and sum(report.summary["misses"].values()) == int(missed)


def test_evaluate_rig_gives_the_reach_to_every_calibration(monkeypatch):
    import kcalib.eval.refinement as refinement

    seen = []
    real = refinement.calibrate_rig

    def recorded(*args, **kwargs):
        seen.append((kwargs.get("max_rot_deg"), kwargs.get("max_trans_m")))
        return real(*args, **kwargs)

    monkeypatch.setattr(refinement, "calibrate_rig", recorded)
    frames = [SyntheticFrames(2, seed=10, config=RIG)[i] for i in range(2)]
    quick = dict(stages=(refinement.DEFAULT_STAGES[-1],), ascent_steps=0)
    evaluate_rig(frames, samples=1, max_rot_deg=1.0, max_trans_m=0.05, reach=(3.0, 0.15), **quick)
    assert seen == [(3.0, 0.15)] * 3  # the rig and each frame alone
    seen.clear()
    evaluate_rig(frames, samples=1, max_rot_deg=1.0, max_trans_m=0.05, single_frame=False, **quick)
    assert seen == [(None, None)]  # calibrate_rig's own defaults, not the perturbations' range
    with pytest.raises(ValueError, match="reach must be"):
        evaluate_rig(frames, samples=1, reach=(3.0,))


def test_miss_cause_blames_the_objective_only_when_the_result_outscores_the_truth():
    from kcalib.eval.refinement import miss_cause
    from kcalib.refine import RigCalibration

    kept = RigCalibration(torch.eye(4), 1.01, 1.01, {}, "start", False, 1.0)
    moved = RigCalibration(torch.eye(4), 1.02, 1.01, {}, "start -> search", True, 1.0)
    assert miss_cause(moved, 1.02, 1.02) == "objective" and miss_cause(kept, 1.03, 1.02) == "objective"
    assert miss_cause(moved, 1.01, 1.02) == "search" and miss_cause(kept, 1.01, 1.02) == "start kept"


def test_refine_table_lists_every_row_with_success_and_winners():
    from kcalib.eval import RefineReport, format_refine_table

    row = {
        "roll_deg": 0.1,
        "pitch_deg": 0.2,
        "yaw_deg": 0.3,
        "x_m": 0.01,
        "y_m": 0.02,
        "z_m": 0.04,
        "mean_rotation_deg": 0.2,
        "mean_translation_m": 0.0233,
        "success_1deg_5cm": 0.5,
    }
    summary = {
        "initial": row,
        "multi_frame": {
            **row,
            "never_worse": 0.75,
            "samples": 4.0,
            "success_interval": [0.15, 0.85],
            "never_worse_interval": [0.3, 0.954],
        },
        "winners": {"start": 3, "search": 1},
        "misses": {"objective": 2, "search": 1, "start kept": 0},
    }
    lines = format_refine_table(RefineReport(summary, 4.25, 4)).splitlines()
    multi = next(line for line in lines if line.strip().startswith("multi_frame"))
    assert multi.split()[1:7] == ["0.10", "0.20", "0.30", "1.00", "2.00", "4.00"] and "75%" in multi
    assert "winners: start 3, search 1" in lines and lines[-1] == "4.2 s per multi-frame calibration"
    intervals = next(line for line in lines if line.startswith("95% intervals"))
    assert "multi_frame (4 runs): success 15%-85%, never worse 30%-95%" in intervals and "initial" not in intervals
    misses = next(line for line in lines if line.startswith("multi-frame misses"))
    assert ": 3;" in misses and "objective's 2" in misses and "search's 1" in misses and "start kept 0" in misses
    summary["single_frame"] = {**row, "worse_by_frame": {"training/000002": 3, "training/000005": 1}}
    lines = format_refine_table(RefineReport(summary, 4.25, 4)).splitlines()
    assert (
        "single frames that ended farther from the truth than they started: training/000002 3 of 4, "
        "training/000005 1 of 4" in lines
    )


def test_worse_by_frame_counts_each_frames_single_calibrations_that_moved_away():
    from kcalib.eval.refinement import worse_by_frame

    def run(*flags):
        return {"single_frame": [{"frame": n, "never_worse": f} for n, f in zip("abc", flags, strict=True)]}

    assert worse_by_frame([run(True, False, False), run(True, True, False), run(False, True, False)]) == {
        "c": 3,
        "b": 1,
        "a": 1,
    }
    assert worse_by_frame([run(True, True, True)]) == {} and worse_by_frame([{"single_frame": []}]) == {}

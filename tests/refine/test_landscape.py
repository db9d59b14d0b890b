import pytest
import torch

from kcalib.refine import RigObjective, frames_needed, landscape
from kcalib.refine.landscape import AxisCheck, Landscape
from tests.refine.conftest import rotated


def test_landscape_judges_each_axis_on_real_frames(kitti):
    T = kitti[0].T_cam_lidar
    check = landscape(RigObjective(kitti, T), T, pair_steps=5)
    assert set(check.axes) == {"tx", "ty", "tz", "rx", "ry", "rz"} and len(check.pairs) == 3
    for axis in ("rx", "ry", "rz"):
        assert check.axes[axis].verdict == "ok", check.summary()
    assert abs(check.axes["tx"].peak) < 3.0 and abs(check.axes["ty"].peak) < 3.0
    # Z: the three frames' peaks disagree (spread above the 4 cm limit); the check says how many frames would do.
    tz = check.axes["tz"]
    assert tz.verdict.startswith("not observable") and tz.frames_needed == frames_needed(tz.uncertainty, 4.0, 3) > 3
    assert f"about {tz.frames_needed} frames" in check.summary() and check.axes["rx"].frames_needed is None
    # Every axis of a pair also gets its spread with the partner free; roll has no partner.
    assert check.axes["rz"].profiled_uncertainty is None
    assert all(check.axes[a].profiled_uncertainty > 0 for a in ("tx", "ty", "tz", "rx", "ry"))
    assert "with ry free" in check.summary() and "with ty or tz free" in check.summary()
    moved = rotated(T, 1, 1.0)  # 1 deg about the camera's vertical axis (yaw)
    check = landscape(RigObjective(kitti, moved), moved, pair_steps=0)
    assert check.worst_axis == "ry" and -1.3 < check.axes["ry"].peak < -0.7, check.summary()
    record = check.to_dict()
    assert record["worst_axis"] == "ry" and len(record["axes"]["tz"]["per_frame"]) == 3
    with pytest.raises(ValueError, match="trans_step_m"):
        landscape(RigObjective(kitti, T), T, trans_step_m=0.0)


class _RidgeFrames:
    """A stand-in objective: every frame scores high on the line ``tx - 9 ry = 1 cm`` (tx in m, ry in rad: a sideways
    shift against yaw for points 9 m away), and each prefers its own place along it (``along``, m of tx)."""

    def __init__(self, along):
        self.along = torch.tensor(along)
        self.frames = [type("F", (), {"name": f"f{i}"})() for i in range(len(along))]

    def __len__(self):
        return len(self.frames)

    def scores(self, T, blur_px=1.0):
        from kornia.geometry.conversions import rotation_matrix_to_axis_angle

        # The poses' change from the identity, as kcalib.geometry.extrinsic_change reads it, for all poses at once.
        tx, ry = T[:, 0:1, 3], rotation_matrix_to_axis_angle(T[:, :3, :3])[:, 1:2]
        across = torch.exp(-(((tx - 9.0 * ry - 0.01) / 0.02) ** 2))
        return 1.0 + 0.1 * across + 0.002 * torch.exp(-(((tx - self.along[None]) / 0.1) ** 2))


def test_profiled_uncertainty_sees_a_ridge_that_holding_the_other_axes_hides():
    # With yaw held every frame peaks at tx = 1 cm; with yaw free each peaks where it prefers along the ridge.
    check = landscape(_RidgeFrames([-0.10, 0.08, -0.05, 0.12]), torch.eye(4), pair_steps=21, bootstrap=50)
    tx = check.axes["tx"]
    assert abs(tx.peak - 1.0) < 0.5 and tx.uncertainty < 0.5, check.summary()
    assert tx.profiled_uncertainty > 2.0 and tx.profiled_uncertainty > 5 * tx.uncertainty, check.summary()


def test_frames_needed_scales_with_the_spread_squared():
    assert frames_needed(8.0, 4.0, 5) == 20 and frames_needed(4.1, 4.0, 5) == 6
    assert frames_needed(3.9, 4.0, 5) is None  # already observable
    assert frames_needed(8.0, 4.0, 1) is None  # one frame has no spread over frames


def test_summary_headline_says_when_no_axis_is_observable():
    def axis(name, verdict):
        return AxisCheck(name, "cm", [0.0], [1.0], [[1.0]], 0.0, [0.0], 1.0, 1.0, 0.0, 0.0, False, verdict)

    hidden = "not observable from these frames"
    none_seen = Landscape(torch.eye(4), ["a"], 1.0, {n: axis(n, hidden) for n in ("tx", "rx")})
    assert none_seen.summary().splitlines()[0] == "no axis is observable from these frames"
    some_seen = Landscape(torch.eye(4), ["a"], 1.0, {"tx": axis("tx", hidden), "rx": axis("rx", "ok")})
    assert some_seen.summary().splitlines()[0].startswith("no axis is off, but not every axis")

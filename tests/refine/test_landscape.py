import pytest
import torch

from kcalib.refine import RigObjective, check_objective, frames_needed, health_check, landscape
from kcalib.refine.landscape import AXES, CHECK_MARGIN_DEG, AxisCheck, Landscape
from tests.refine.conftest import rotated


def test_landscape_judges_each_axis_on_real_frames(kitti):
    T = kitti[0].T_cam_lidar
    check = landscape(check_objective(kitti, T), T, pair_steps=5)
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
    check = landscape(check_objective(kitti, moved), moved, pair_steps=0)
    assert check.worst_axis == "ry" and -1.3 < check.axes["ry"].peak < -0.7, check.summary()
    record = check.to_dict()
    assert record["worst_axis"] == "ry" and len(record["axes"]["tz"]["per_frame"]) == 3
    with pytest.raises(ValueError, match="trans_step_m"):
        landscape(RigObjective(kitti, T), T, trans_step_m=0.0)


def test_check_objective_scores_the_points_near_the_view_only(kitti):
    T = kitti[0].T_cam_lidar
    near, wide = check_objective(kitti[:1], T), RigObjective(kitti[:1], T)  # RigObjective keeps 15 deg around it
    assert 0 < len(near.points[0]) < len(wide.points[0])
    assert len(RigObjective(kitti[:1], T, margin_deg=CHECK_MARGIN_DEG).points[0]) <= len(near.points[0])
    # Within the check's sweeps the two score alike: what the margin leaves out hardly reaches the image there
    # (5e-5 apart on 000001, where 2 deg of yaw costs 5e-3).
    poses = torch.stack([T, rotated(T, 1, 2.0)])
    near_scores, wide_scores = near.scores(poses), wide.scores(poses)
    assert (near_scores[0] - near_scores[1]).min() > 2e-3
    assert torch.allclose(near_scores, wide_scores, atol=2e-4)


def test_check_objective_keeps_a_near_point_that_a_move_of_the_camera_brings_into_view():
    from kcalib.data import Frame

    K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])  # 33 deg to the image's side
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(3000, 4, generator=g) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
    aside = torch.tensor([[1.0, 0.0, 1.0, 0.5]])  # 45 deg off the axis, 1 m ahead: beyond the margin of 4 deg
    frame = Frame(torch.rand(3, 64, 128, generator=g), torch.cat([pts, aside]), K, torch.eye(4))
    held = RigObjective([frame], torch.eye(4), margin_deg=CHECK_MARGIN_DEG)
    near = check_objective([frame], torch.eye(4))
    assert not (held.points[0] == aside[0, :3]).all(1).any() and (near.points[0] == aside[0, :3]).all(1).any()
    # The camera 25 cm back and 25 cm to the right (the check's reach) sees it: u = 63.5 + 100 * 0.75 / 1.25.
    x, _, z = (aside[0, :3] + torch.tensor([-0.25, 0.0, 0.25])).tolist()
    assert 0 <= 63.5 + 100 * x / z < 128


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


class _PeakedAt:
    """A stand-in objective of ``frames`` frames whose score peaks where the pose's translation is ``at`` (m)."""

    def __init__(self, at, frames=3):
        self.at = torch.tensor(at)
        self.frames = [type("F", (), {"name": f"f{i}"})() for i in range(frames)]

    def __len__(self):
        return len(self.frames)

    def scores(self, T, blur_px=1.0):
        return (1.0 + 0.1 * torch.exp(-(((T[:, :3, 3] - self.at) / 0.05) ** 2).sum(1)))[:, None].expand(-1, 3)


def test_the_sweeps_that_move_tz_score_the_forward_objective():
    split, whole = _PeakedAt([0.03, 0.0, 0.05]), _PeakedAt([-0.03, 0.0, -0.04])
    check = landscape(split, torch.eye(4), forward_objective=whole, pair_steps=41, bootstrap=0)
    assert abs(check.axes["tx"].peak - 3.0) < 0.3 and abs(check.axes["tz"].peak + 4.0) < 0.3, check.summary()
    assert check.pairs["tx-ry"]["peak"][0] == pytest.approx(3.0) and check.pairs["tz-rx"]["peak"][0] == pytest.approx(
        -4.0
    )
    alone = landscape(split, torch.eye(4), pair_steps=0, bootstrap=0)
    assert abs(alone.axes["tz"].peak - 5.0) < 0.3
    with pytest.raises(ValueError, match="forward_objective must score the frames of objective"):
        landscape(split, torch.eye(4), forward_objective=_PeakedAt([0.0, 0.0, 0.0], frames=2), pair_steps=0)


def test_health_check_splits_with_three_frames_and_scores_tz_on_all_points(kitti):
    T = kitti[0].T_cam_lidar
    short = dict(trans_range_m=0.04, rot_range_deg=0.4, pair_steps=0, bootstrap=0)
    check = health_check(kitti, T, **short)
    assert len(kitti) == 3 and check.range_split_m == 15.0 and check.to_dict()["range_split_m"] == 15.0
    whole = landscape(check_objective(kitti, T), T, **short)
    parts = landscape(check_objective(kitti, T, range_split_m=15.0), T, **short)
    assert check.axes["tz"].score == whole.axes["tz"].score != parts.axes["tz"].score
    assert check.axes["tx"].score == parts.axes["tx"].score != whole.axes["tx"].score
    # Two frames, or no split asked for: one histogram throughout.
    assert health_check(kitti[:2], T, **short).range_split_m is None
    assert health_check(kitti, T, range_split_m=None, **short).axes["tx"].score == whole.axes["tx"].score


def test_landscape_sweeps_only_the_axes_asked_and_the_pairs_of_them():
    peaked = _PeakedAt([0.03, 0.0, 0.05])
    rotation = landscape(peaked, torch.eye(4), pair_steps=5, bootstrap=0, axes=("rx", "ry", "rz"))
    assert sorted(rotation.axes) == ["rx", "ry", "rz"] and rotation.pairs == {}  # every pair has a translation axis
    some = landscape(peaked, torch.eye(4), pair_steps=5, bootstrap=0, axes=("tz", "rx"))
    assert sorted(some.axes) == ["rx", "tz"] and list(some.pairs) == ["tz-rx"]
    full = landscape(peaked, torch.eye(4), pair_steps=0, bootstrap=0)
    assert some.axes["tz"].score == full.axes["tz"].score  # the same sweep, only fewer of them
    for bad in (("rx", "yaw"), (), "rx"):
        with pytest.raises(ValueError, match="axes must be a non-empty sequence"):
            landscape(peaked, torch.eye(4), pair_steps=0, bootstrap=0, axes=bad)


def test_health_check_of_the_rotation_alone_gives_the_full_checks_verdicts(kitti):
    T = rotated(kitti[0].T_cam_lidar, 1, 0.5)
    short = dict(trans_range_m=0.04, rot_range_deg=0.4, pair_steps=0, bootstrap=20)
    full = health_check(kitti, T, **short)
    rotation = health_check(kitti, T, axes=("rx", "ry", "rz"), **short)
    assert sorted(rotation.axes) == ["rx", "ry", "rz"]
    for axis in ("rx", "ry", "rz"):
        assert rotation.axes[axis].verdict == full.axes[axis].verdict
        assert rotation.axes[axis].score == full.axes[axis].score
        assert rotation.axes[axis].uncertainty == full.axes[axis].uncertainty  # the same bootstrap draws


def test_rotation_axes_not_observable_from_three_frames_are_the_sign_of_a_false_maximum():
    def axis(name, verdict):
        unit = "cm" if name.startswith("t") else "deg"
        return AxisCheck(name, unit, [0.0], [1.0], [[1.0]], 0.0, [0.0], 1.0, 0.1, 1e-3, 0.0, False, verdict)

    def check(frames, unseen):
        verdicts = {a: "not observable from these frames" if a in unseen else "ok" for a in AXES}
        return Landscape(torch.eye(4), frames, 1.0, {a: axis(a, v) for a, v in verdicts.items()})

    far = check(["a", "b", "c"], ("tz", "rx", "rz"))
    assert far.unseen_rotation == ["rx", "rz"]
    assert far.summary().splitlines()[0].startswith("the frames disagree about the rotation (rx, rz not observable)")
    far.axes["rx"].frames_needed = 52
    assert "frames like these" not in far.summary()  # more frames would not help a wrong extrinsic
    far.axes["ry"].verdict = "off by about +1.0 deg"  # an axis the check can name still heads the summary
    assert far.summary().splitlines()[0] == "worst axis: ry" and far.unseen_rotation == ["rx", "rz"]
    assert check(["a", "b", "c"], ("tz",)).unseen_rotation == []  # Z alone: too few frames, not a wrong rotation
    assert check(["a", "b"], ("rx",)).unseen_rotation == []  # two frames: no spread over frames to go by
    assert "not every axis is observable" in check(["a", "b"], ("rx",)).summary()

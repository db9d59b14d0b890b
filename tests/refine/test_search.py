import math

import pytest
import torch

import kcalib.refine.acceptance as acceptance
from kcalib.data import Frame
from kcalib.geometry import extrinsic_change, pose_errors, vec_to_transform
from kcalib.refine import RigObjective, SearchStage, calibrate_rig, cameras_look_around, rotation_grid
from tests.refine.conftest import WrongNetwork, rotated

QUICK = dict(stages=(SearchStage(2.0, 0.5, 0.02, 4, 16, coarse=False),), ascent_steps=5, check=False)
"""A short search schedule for the tests of calibrate_rig's decisions (not of its accuracy)."""


def near_start(T: torch.Tensor) -> torch.Tensor:
    """The start most tests search from: ``T`` (4, 4) moved by about 1 deg and 5 cm."""
    return vec_to_transform(torch.tensor([0.01, -0.015, 0.01]), torch.tensor([0.04, -0.03, 0.02])) @ T


def test_calibrate_rig_reduces_a_small_error_and_never_returns_a_worse_score(frame):
    T = frame.T_cam_lidar
    start = near_start(T)
    result = calibrate_rig([frame], start, check=False)
    before, after = pose_errors(start[None], T[None]), pose_errors(result.T_cam_lidar[None], T[None])
    assert float(after.angle) < 0.5 * float(before.angle)
    # One frame does not determine translation (5.5 -> 8.0 cm when it was searched): it stays at the start.
    assert result.kept_axes == ["tx", "ty", "tz"] and "kept at the start: fewer than 3 frames" in result.winner
    assert torch.equal(result.T_cam_lidar[:3, 3], start[:3, 3])
    assert result.accepted and result.winner.startswith("start -> search") and result.score > result.start_score
    # The one frame's gain is the score's; it agrees with the result, so nothing is reported as disagreeing.
    (gain,) = result.frame_gains.values()
    assert gain == pytest.approx(result.score - result.start_score, abs=1e-6) and result.disagreeing_frames == []
    assert result.to_dict()["frame_gains"] == result.frame_gains
    # The move from the start: no translation (held), the rotation the search made.
    move = result.correction
    assert move["translation"] == pytest.approx(0.0, abs=1e-3) and move["tx"] == pytest.approx(0.0, abs=1e-3)
    moved = pose_errors(result.T_cam_lidar[None], start[None])
    assert move["angle"] == pytest.approx(float(moved.angle), abs=1e-3)
    assert result.to_dict()["correction_from_start_cm_deg"] == move
    assert torch.equal(result.T_searched, result.T_cam_lidar) and result.searched_correction == move  # taken


def test_the_correction_is_the_move_from_the_start_along_the_checks_axes():
    from kcalib.refine import RigCalibration

    start = vec_to_transform(torch.tensor([0.1, 0.2, 0.3]), torch.tensor([0.5, -0.2, 1.0]))
    shifted = vec_to_transform(torch.zeros(3), torch.tensor([0.02, -0.01, 0.05])) @ start
    move = RigCalibration(shifted, 1.0, 1.0, {}, "start -> search", True, 1.0, T_init=start).correction
    assert [round(move[a], 3) for a in ("tx", "ty", "tz", "rx", "ry", "rz")] == [2.0, -1.0, 5.0, 0.0, 0.0, 0.0]
    assert move["translation"] == pytest.approx(100 * (0.02**2 + 0.01**2 + 0.05**2) ** 0.5, abs=1e-4)
    turned = vec_to_transform(torch.tensor([0.0, 0.0, 0.01]), torch.zeros(3))
    rotated = torch.cat([torch.cat([turned[:3, :3] @ start[:3, :3], start[:3, 3:]], 1), start[3:]])
    move = RigCalibration(rotated, 1.0, 1.0, {}, "start -> search", True, 1.0, T_init=start).correction
    assert move["rz"] == pytest.approx(0.5730, abs=1e-3) and move["angle"] == pytest.approx(0.5730, abs=1e-3)
    assert RigCalibration(start, 1.0, 1.0, {}, "start", False, 1.0).correction == {}  # no start recorded


def test_calibrate_rig_ranks_the_network_and_keeps_a_start_nothing_beats(kitti):
    T = kitti[0].T_cam_lidar
    quick = (SearchStage(2.0, 0.02, 0.002, generations=2, population=8, coarse=False),)
    result = calibrate_rig(kitti, T, model=WrongNetwork(), stages=quick, check=True)
    assert list(result.candidates)[0] == "start" and len(result.candidates) == 4
    assert list(result.frame_gains) == [f.name for f in kitti]
    assert result.disagreeing_frames == [n for n, g in result.frame_gains.items() if g < 0]
    assert result.score >= result.start_score
    if not result.accepted:
        assert torch.equal(result.T_cam_lidar, T) and result.winner.split(" (")[0] == "start"
    assert set(result.uncertainty) == {"tx", "ty", "tz", "rx", "ry", "rz"}
    for name, axis in result.check.axes.items():  # the larger of the two spreads
        assert result.uncertainty[name] == max(axis.uncertainty, axis.profiled_uncertainty or 0.0)
    with pytest.raises(TypeError, match="calibrate"):
        calibrate_rig(kitti, T, model=object())
    with pytest.raises(ValueError, match="stages"):
        calibrate_rig(kitti, T, stages=())


def test_calibrate_rig_keeps_the_start_when_the_depth_edges_disagree(frame, monkeypatch):
    T = frame.T_cam_lidar
    start = near_start(T)
    # A stand-in edge cue that rates every pose below the start: the NMI winner must then be refused.
    monkeypatch.setattr(acceptance, "edge_alignment", lambda obj, pose: -(pose - start).abs().sum())
    result = calibrate_rig([frame], start, **QUICK)
    assert not result.accepted and torch.equal(result.T_cam_lidar, start)
    assert "depth edges" in result.winner and result.edge_scores[0] < result.edge_scores[1]
    # What the search found is kept on the record, apart from the start returned.
    assert result.searched_correction["angle"] > 0.1 and result.searched_correction["translation"] == 0.0
    assert result.to_dict()["search_result_T_cam_lidar"] == result.T_searched.tolist()
    unchecked = calibrate_rig([frame], start, edge_veto=False, **QUICK)
    assert unchecked.accepted and unchecked.edge_scores is None


def test_calibrate_rig_keeps_the_start_when_one_half_of_the_image_disagrees(frame, monkeypatch):
    T = frame.T_cam_lidar
    start = near_start(T)
    calls = []
    # A stand-in for the halves' verdict: the NMI winner must be refused and the reason reported.
    monkeypatch.setattr(acceptance, "gains_on_both_sides", lambda *args: calls.append(args) or False)
    result = calibrate_rig([frame], start, **QUICK)
    assert calls and not result.accepted and torch.equal(result.T_cam_lidar, start)
    assert "one half of the image" in result.winner
    unchecked = calibrate_rig([frame], start, both_sides=False, **QUICK)
    assert unchecked.accepted


def test_calibrate_rig_keeps_the_start_when_the_surfaces_incidence_disagrees(frame, monkeypatch):
    T = frame.T_cam_lidar
    start = near_start(T)
    taken = calibrate_rig([frame], start, **QUICK)  # the simulated surfaces agree with the reflectance
    assert taken.accepted and taken.incidence_gain > 0 and taken.to_dict()["incidence_gain"] == taken.incidence_gain
    cues = []
    # A stand-in for the surfaces' verdict: the NMI winner must then be refused, and the reason said.
    monkeypatch.setattr(acceptance, "incidence_gain", lambda objective, *args: cues.append(objective.cues) or -1e-3)
    result = calibrate_rig([frame], start, **QUICK)
    assert cues == [("incidence",)] and not result.accepted and torch.equal(result.T_cam_lidar, start)
    assert "the surfaces' incidence scores the search result no higher than the start" in result.winner
    assert result.incidence_gain == -1e-3
    unchecked = calibrate_rig([frame], start, incidence_veto=False, **QUICK)
    assert unchecked.accepted and unchecked.incidence_gain is None
    three = calibrate_rig([frame] * 3, start, distinct_scenes=False, **QUICK)  # 3 or more frames: not asked
    assert len(cues) == 1 and three.incidence_gain is None


def test_calibrate_rig_keeps_the_start_when_the_frames_cannot_see_the_results_rotation(frame, monkeypatch):
    import kcalib.refine.search as search

    T = frame.T_cam_lidar
    start = near_start(T)
    taken = calibrate_rig([frame] * 3, start, distinct_scenes=False, **QUICK)  # the frames agree: all observable
    assert taken.accepted and taken.unseen_rotation == []
    assert taken.to_dict()["search_result_rotation_not_observable"] == []
    probes = []

    def blind_to_roll(frames, T_check, *args, **kwargs):
        checked = health_check(frames, T_check, *args, **kwargs)
        probes.append((T_check, kwargs.get("axes")))
        checked.axes["rx"].verdict = "not observable from these frames"
        return checked

    # A stand-in check that cannot see the result's roll: the search result must be refused, and the reason said.
    health_check = search.health_check
    monkeypatch.setattr(search, "health_check", blind_to_roll)
    result = calibrate_rig([frame] * 3, start, distinct_scenes=False, veto_restarts=0, **QUICK)
    assert [axes for _, axes in probes] == [("rx", "ry", "rz")] and torch.equal(probes[0][0], result.T_searched)
    assert not result.accepted and torch.equal(result.T_cam_lidar, start) and result.unseen_rotation == ["rx"]
    assert "the frames cannot see the search result's rx: a false maximum" in result.winner
    assert result.to_dict()["search_result_rotation_not_observable"] == ["rx"]
    assert result.veto_restarts == 0 and "restart" not in result.winner
    # Restarts: the rotation grid's ascended ends are looked at, best first, and none has a rotation the frames see
    # (the stand-in sees none): no search runs again, and the start is kept.
    probes.clear()
    again = calibrate_rig([frame] * 3, start, distinct_scenes=False, veto_restarts=2, **QUICK)
    assert again.veto_restarts == 0 and again.restart_poses == search.RESTART_POSES and not again.accepted
    assert torch.equal(again.T_cam_lidar, start)
    assert again.unseen_rotation == ["rx"] and torch.equal(again.T_searched, result.T_searched)  # the first search's
    assert f"and none of the {search.RESTART_POSES} rotation-grid poses that every frame scores well" in again.winner
    assert again.to_dict()["restarts_after_a_false_maximum"] == 0
    assert again.to_dict()["rotation_grid_poses_ascended_for_them"] == search.RESTART_POSES
    assert torch.equal(probes[0][0], result.T_searched) and len(probes) == 1 + search.RESTART_ENDS_CHECKED
    assert not any(torch.equal(T_probed, result.T_searched) for T_probed, _ in probes[1:])  # the ascended ends
    assert sum(name.endswith("(worst frame)") for name in again.candidates) == search.RESTART_POSES
    probes.clear()
    unchecked = calibrate_rig([frame] * 3, start, distinct_scenes=False, unobservable_veto=False, **QUICK)
    assert unchecked.accepted and probes == []
    single = calibrate_rig([frame], start, **QUICK)  # 1-2 frames: not asked (their check has no frames to resample)
    assert single.accepted and probes == []


def test_calibrate_rig_restarts_from_the_rotation_grid_after_a_false_maximum(frame, monkeypatch):
    import kcalib.refine.search as search

    T = frame.T_cam_lidar
    start = near_start(T)
    health_check = search.health_check
    probes = []

    def blind_once(frames, T_check, *args, **kwargs):
        checked = health_check(frames, T_check, *args, **kwargs)
        if not probes:  # the first search's result only
            checked.axes["rz"].verdict = "not observable from these frames"
        probes.append(T_check)
        return checked

    monkeypatch.setattr(search, "health_check", blind_once)
    ranked = []
    grid = search.rotation_grid
    monkeypatch.setattr(search, "rotation_grid", lambda *a, **k: ranked.append(k["by"]) or grid(*a, **k))
    result = calibrate_rig([frame] * 3, start, distinct_scenes=False, **QUICK)
    assert ranked == ["worst"]  # the grid ranked once, by the worst frame
    # The best ascended end has a rotation the frames see; the search from it passes every test (seeded): returned,
    # and named. Probed: the first result, that end, the restart's result.
    assert result.accepted and result.veto_restarts == 1 and not result.unseen_rotation
    assert result.winner.startswith("restart 1: rotation grid ") and "(worst frame) -> search" in result.winner
    assert len(probes) == 3 and torch.equal(result.T_cam_lidar, probes[-1])
    assert not torch.equal(probes[0], probes[1]) and not torch.equal(probes[1], probes[2])  # the search moved it
    assert result.restart_poses == search.RESTART_POSES
    # Every search result refused as a false maximum, every end seen: the searches stop after veto_restarts of them.
    from kcalib.refine.acceptance import Judgement

    probes.clear()
    judged = []
    monkeypatch.setattr(search, "health_check", lambda *a, **k: probes.append(a[1]) or health_check(*a, **k))
    blind = Judgement(False, unseen_rotation=("ry",))
    monkeypatch.setattr(search, "judge", lambda *a, **k: judged.append(a[1]) or blind)
    tried = calibrate_rig([frame] * 3, start, distinct_scenes=False, veto_restarts=2, **QUICK)
    assert not tried.accepted and tried.veto_restarts == 2 and torch.equal(tried.T_cam_lidar, start)
    assert len(judged) == 3 and len(probes) == 2  # the first result, two restarts' results; the two ends they came from
    assert "(and 2 restarts from the 40 rotation-grid poses" in tried.winner
    with pytest.raises(ValueError, match="veto_restarts must be >= 0"):
        calibrate_rig([frame] * 3, start, distinct_scenes=False, veto_restarts=-1, **QUICK)


def test_calibrate_rig_restarts_after_any_refusal_of_a_move_beyond_the_small_ones(frame, monkeypatch):
    import kcalib.refine.search as search
    from kcalib.refine.acceptance import Judgement

    T = frame.T_cam_lidar
    start = near_start(T)
    judge = search.judge
    judged = []

    def refuse_first(*args, **kwargs):  # the first search's result refused by the gain test, the rest judged as ever
        judged.append(args[1])
        if len(judged) == 1:
            return Judgement(False, "the search result scores below the start: -1.0e-03 on average over 3 frames")
        return judge(*args, **kwargs)

    monkeypatch.setattr(search, "judge", refuse_first)
    near = calibrate_rig([frame] * 3, start, distinct_scenes=False, consensus_within=(90.0, 10.0), **QUICK)
    assert not near.accepted and near.veto_restarts == 0 and near.restart_poses == 0 and len(judged) == 1
    assert "scores below the start" in near.winner and torch.equal(near.T_cam_lidar, start)
    moved = search.extrinsic_change(start, near.T_searched)
    assert moved["translation"] > 1.0  # the refused result moved
    # Beyond the small moves (the default, 1 deg / 10 cm): the grid's ends are searched, and the first one's result
    # passes (seeded). Refused within them, the move was the objective's scatter about a right start: no restart.
    assert moved["angle"] > 1.0 or moved["translation"] > 10.0
    judged.clear()
    far = calibrate_rig([frame] * 3, start, distinct_scenes=False, **QUICK)
    assert far.accepted and far.veto_restarts == 1 and far.restart_poses == search.RESTART_POSES
    assert far.winner.startswith("restart 1: rotation grid ") and len(judged) == 2
    assert torch.equal(far.T_cam_lidar, judged[-1]) and torch.equal(judged[0], near.T_searched)


def test_scans_without_intensity_calibrate_the_rotation_by_their_surfaces(frame):
    T = frame.T_cam_lidar
    bare = Frame(frame.image, frame.points[:, :3], frame.K, T, "bare")
    start = near_start(T)
    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 4, 16, coarse=False),), ascent_steps=5)
    with pytest.warns(UserWarning, match="the rotation is calibrated from the surfaces' incidence"):
        result = calibrate_rig([bare] * 3, start, distinct_scenes=False, **quick)
    assert result.cues == ("incidence",) and result.to_dict()["cues"] == ["incidence"]
    assert (
        result.kept_axes == ["tx", "ty", "tz"] and "no intensity, and the incidence does not place it" in result.winner
    )
    assert torch.equal(result.T_cam_lidar[:3, 3], start[:3, 3]) and result.incidence_gain is None  # no second cue
    after = pose_errors(result.T_cam_lidar[None], T[None])
    assert float(after.angle) < float(pose_errors(start[None], T[None]).angle)  # 1.18 -> 0.82 deg, 5.5 cm held off
    assert {result.check.axes[a].verdict for a in ("tx", "ty", "tz")} == {
        "not observable from the surfaces' incidence (scans without intensity)"
    }
    assert not result.reliable
    asked = calibrate_rig([frame] * 3, start, distinct_scenes=False, keep_translation=True, check=False, **quick)
    assert asked.cues == ("reflectance",) and "kept at the start: asked" in asked.winner


def test_two_frames_hold_the_translation_unless_told_otherwise(frame):
    T = frame.T_cam_lidar
    start = near_start(T)
    held = calibrate_rig([frame, frame], start, distinct_scenes=False, **QUICK)
    assert held.accepted and held.kept_axes == ["tx", "ty", "tz"] and "fewer than 3 frames" in held.winner
    assert torch.equal(held.T_cam_lidar[:3, 3], start[:3, 3])
    searched = calibrate_rig(
        [frame, frame], start, keep_translation=False, keep_unobservable=False, distinct_scenes=False, **QUICK
    )
    assert searched.accepted and searched.kept_axes == []
    assert not torch.allclose(searched.T_cam_lidar[:3, 3], start[:3, 3], atol=1e-4)


def test_with_the_translation_held_only_the_held_result_is_tested(frame, monkeypatch):
    T = frame.T_cam_lidar
    start = near_start(T)
    tested = []

    def only_held(self, pose):  # a stand-in test that no pose with a moved translation passes
        tested.append(pose.clone())
        return bool(torch.equal(pose[:3, 3], self.T_start[:3, 3])), ""

    monkeypatch.setattr(acceptance.NeverWorse, "__call__", only_held)
    result = calibrate_rig([frame], start, edge_veto=False, **QUICK)
    # The 6-D result's translation is thrown away, so its test would only keep the start for the wrong reason.
    assert len(tested) == 1 and torch.equal(tested[0][:3, 3], start[:3, 3])
    assert result.accepted and result.kept_axes == ["tx", "ty", "tz"]
    searched = calibrate_rig([frame], start, keep_translation=False, keep_unobservable=False, edge_veto=False, **QUICK)
    assert not searched.accepted and torch.equal(searched.T_cam_lidar, start)


def test_calibrate_rig_asks_most_frames_only_with_three_or_more(frame, monkeypatch):
    from kcalib.eval import winner_kind

    T = frame.T_cam_lidar
    start = near_start(T)
    asked = []
    monkeypatch.setattr(acceptance, "most_frames_gain", lambda gains: asked.append(gains) or False)
    wide = dict(consensus_within=(5.0, 0.2), distinct_scenes=False, **QUICK)  # every move here counts as small
    result = calibrate_rig([frame] * 3, start, **wide)
    assert len(asked) == 1 and asked[0].shape == (3,)  # the frames first (then both halves of each)
    assert not result.accepted and torch.equal(result.T_cam_lidar, start)
    assert result.winner.startswith("start (a move of") and "of 3 frames prefer" in result.winner
    assert winner_kind(result.winner) == "start (a small move that too few frames prefer)"  # eval-refine's count
    monkeypatch.setattr(acceptance, "most_frames_gain", lambda gains: asked.append(gains) or len(gains) == 3)
    halves = calibrate_rig([frame] * 3, start, **wide)
    assert [len(g) for g in asked[1:]] == [3, 6] and not halves.accepted and "of 6 frame halves" in halves.winner
    del asked[1:]
    assert calibrate_rig([frame] * 3, start, **{**wide, "consensus_within": None}).accepted
    assert calibrate_rig([frame] * 2, start, **wide).accepted and len(asked) == 1  # point folds: not asked
    for wrong in ((1.0,), (1.0, -0.1), (0.0, 0.1)):
        with pytest.raises(ValueError, match="consensus_within must be None or"):
            calibrate_rig([frame], start, consensus_within=wrong, **QUICK)


def test_held_axes_keep_the_start_and_the_others_are_searched(frame):
    T = frame.T_cam_lidar
    start = near_start(T)
    three = [frame, frame, frame]
    result = calibrate_rig(three, start, hold=["tz"], distinct_scenes=False, **QUICK)
    assert result.accepted and result.kept_axes == ["tz"] and "tz kept at the start: held as given" in result.winner
    assert result.T_cam_lidar[2, 3] == start[2, 3]
    assert result.held == ["tz"] and result.to_dict()["translation_axes_held_as_given"] == ["tz"]
    assert not torch.allclose(result.T_cam_lidar[:2, 3], start[:2, 3], atol=1e-4)
    single = calibrate_rig([frame], start, hold=("tz",), edge_veto=False, both_sides=False, **QUICK)
    assert single.accepted and single.kept_axes == ["tx", "ty", "tz"]
    assert "tx, ty kept at the start: fewer than 3 frames; tz kept at the start: held as given" in single.winner
    for wrong in ("tz", ("rz",), ["x"]):
        with pytest.raises(ValueError, match="hold must be a sequence of translation axes"):
            calibrate_rig([frame], start, hold=wrong, **QUICK)


def test_evaluate_rig_records_each_frame_alone(frame):
    from kcalib.eval import evaluate_rig, format_refine_table

    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 2, 8, coarse=False),), ascent_steps=0)
    other = Frame(frame.image.flip(-1), frame.points, frame.K, frame.T_cam_lidar, "other")
    report = evaluate_rig([frame, other], samples=2, **quick)
    alone = [entry for run in report.runs for entry in run["single_frame"]]
    assert [e["frame"] for e in alone] == [frame.name or "frame 0", "other"] * 2
    assert report.summary["single_frame"]["never_worse"] == sum(e["never_worse"] for e in alone) / 4
    for entry in alone:
        assert set(entry["result"]) >= {"angle_deg", "z_cm"} and entry["winner"].startswith("start")
    for run in report.runs:  # the search's result, taken or not, is a pose of its own
        assert set(run["searched"]) == set(run["result"])
    # The runs that kept the start are counted, with how many refused results were never worse.
    single = report.summary["single_frame"]
    assert single["start_kept"] == sum(" -> search" not in e["winner"] for e in alone)
    refused = [e for e in alone if " -> search" not in e["winner"]]
    assert refused and all(e["searched"] != e["result"] for e in refused)  # the refused pose, not the start's
    assert single["refused_never_worse"] == sum(
        e["searched"]["angle_deg"] <= r["start"]["angle_deg"] + 1e-4
        and e["searched"]["translation_cm"] <= r["start"]["translation_cm"] + 1e-4
        for r in report.runs
        for e in r["single_frame"]
        if e in refused
    )
    assert f"single_frame {single['start_kept']} of 4" in format_refine_table(report)
    assert "single_frame" not in evaluate_rig([frame], samples=1, single_frame=False, **quick).runs[0]


def test_evaluate_rig_starts_known_axes_at_the_truth(frame):
    from kcalib.eval import evaluate_rig

    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 2, 8, coarse=False),), ascent_steps=0)
    report = evaluate_rig([frame], samples=2, single_frame=False, hold=("tz",), **quick)
    assert all(run["start"]["z_cm"] == 0.0 and run["result"]["z_cm"] == 0.0 for run in report.runs)
    assert all(run["start"]["x_cm"] != 0.0 for run in report.runs)


def test_cameras_look_around_by_the_angle_between_their_optical_axes():
    def turn(degrees):
        return rotated(torch.eye(4), 1, degrees)  # about the camera's vertical axis

    assert not cameras_look_around(torch.stack([torch.eye(4), turn(60.0)]))
    assert cameras_look_around(torch.stack([torch.eye(4), turn(60.0), turn(120.0)]))  # 60 and 120 are not; 0 and 120
    assert cameras_look_around(torch.stack([torch.eye(4), turn(60.0)]), min_deg=45.0)
    assert not cameras_look_around(torch.eye(4)[None])


def test_rotation_grid_finds_a_start_ten_degrees_off_in_rotation(frame):
    T = frame.T_cam_lidar
    start = T.clone()
    start[:3, :3] = rotated(torch.eye(4), 1, 10.0)[:3, :3] @ T[:3, :3]  # yaw 10 deg off, translation right
    # At 2 px the truth scores highest; at 8 px (calibrate_rig's first level) one small frame's best are 19-25 deg off.
    grid = rotation_grid(RigObjective([frame], start, max_points=4000), start, top=3, blur_px=2.0)
    assert list(grid) == ["rotation grid 0", "rotation grid 1", "rotation grid 2"]
    best = pose_errors(grid["rotation grid 0"][None], T[None])
    assert float(best.angle) < 0.5 and float(best.translation) < 1e-5
    assert rotation_grid(RigObjective([frame], start), start, top=0) == {}
    with pytest.raises(ValueError, match="step_deg"):
        rotation_grid(RigObjective([frame], start), start, top=1, step_deg=5.0, extent_deg=2.0)
    with pytest.raises(ValueError, match='by must be "mean" or "worst"'):
        rotation_grid(RigObjective([frame], start), start, top=1, by="median")


class _TwoFrames:
    """Scores of two frames at the grid's poses: pose 3 one frame's false maximum, pose 7 good for both."""

    def scores(self, poses, blur_px):
        values = torch.ones(len(poses), 2)
        values[3] = torch.tensor([1.5, 1.0])  # mean 1.25, worst 1.0
        values[7] = torch.tensor([1.2, 1.2])  # mean 1.2, worst 1.2
        return values


def test_rotation_grid_ranks_by_the_worst_frame_when_asked():
    by_mean = rotation_grid(_TwoFrames(), torch.eye(4), top=2)
    by_worst = rotation_grid(_TwoFrames(), torch.eye(4), top=1, by="worst")
    assert not torch.equal(by_mean["rotation grid 0"], by_mean["rotation grid 1"])
    assert torch.equal(by_worst["rotation grid 0"], by_mean["rotation grid 1"])  # pose 7, not 3


def test_the_rotation_grid_joins_the_candidates_when_the_cameras_look_around(frame):
    quick = (SearchStage(2.0, 0.5, 0.02, generations=2, population=8, coarse=False),)
    T = frame.T_cam_lidar
    around = torch.stack([torch.eye(4), rotated(torch.eye(4), 1, 180.0)])
    result = calibrate_rig([frame, frame], T, stages=quick, check=False, mounts=around)
    assert sum(name.startswith("rotation grid") for name in result.candidates) == 3  # ascended beyond the 4
    one_camera = calibrate_rig([frame], T, stages=quick, check=False)
    assert not any(name.startswith("rotation grid") for name in one_camera.candidates)
    asked = calibrate_rig([frame], T, stages=quick, check=False, grid_candidates=2)
    assert sum(name.startswith("rotation grid") for name in asked.candidates) == 2
    with pytest.raises(ValueError, match="grid_candidates"):
        calibrate_rig([frame], T, stages=quick, check=False, grid_candidates=-1)


def test_frames_that_repeat_a_scene_are_left_out_and_named(frame):
    T = frame.T_cam_lidar
    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 2, 8, coarse=False),), ascent_steps=0, check=False)
    copy = Frame(frame.image.clone(), frame.points.clone(), frame.K, T, name="copy")
    with pytest.warns(UserWarning, match="1 of 2 frames repeat an earlier frame's scene and are left out.*copy"):
        result = calibrate_rig([frame, copy], T, **quick)
    assert result.repeats == ["copy"] and list(result.frame_gains) == [frame.name or "frame 0"]
    assert result.to_dict()["frames_left_out_repeating_a_scene"] == ["copy"]
    # The same image seen through two cameras of a rig is two views, not a repeat.
    around = torch.stack([torch.eye(4), vec_to_transform(torch.tensor([0.0, math.pi, 0.0]), torch.zeros(3))])
    assert calibrate_rig([frame, copy], T, mounts=around, **quick).repeats == []


def test_a_far_ascent_is_raced_against_the_candidate_as_given(frame, monkeypatch):
    import kcalib.refine.search as search

    T = frame.T_cam_lidar
    start = rotated(T, 1, 0.5)

    def astray(objective, T_start, xi, blurs, steps, lr, bound, translation_scale=1.0):
        # A stand-in ascent that carries every candidate 6 deg away, as a climb to a false maximum does.
        moved = xi.clone()
        moved[:, 3] += math.radians(6.0)
        return moved, objective.scores(search.perturb(T_start, moved), blurs[-1]).mean(1)

    monkeypatch.setattr(search, "_ascend", astray)
    # The race is under test, not the vetoes after it (the simulated surfaces refuse this small gain).
    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 6, 24, coarse=False),), check=False, incidence_veto=False)
    raced = calibrate_rig([frame], start, **quick)
    assert raced.winner.startswith("start as given -> search")
    assert float(pose_errors(raced.T_cam_lidar[None], T[None]).angle) < 0.5
    # Without the race the one short stage only gets part of the way back from where the ascent left it.
    unraced = calibrate_rig([frame], start, ascent_reach=None, **quick)
    assert unraced.winner.startswith("start") and "as given" not in unraced.winner
    assert float(pose_errors(unraced.T_searched[None], T[None]).angle) > 2.0
    # Within reach there is no race.
    assert "as given" not in calibrate_rig([frame], start, ascent_reach=(10.0, 1.0), **quick).winner
    with pytest.raises(ValueError, match="ascent_reach"):
        calibrate_rig([frame], start, ascent_reach=(3.0,), **quick)


def test_a_range_split_reaches_the_local_search_with_three_frames_only(frame, monkeypatch):
    import kcalib.refine.search as search

    built = []

    class Spy(search.RigObjective):
        def __init__(self, *args, **kwargs):
            built.append(kwargs.get("range_split_m"))
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(search, "RigObjective", Spy)
    placed, held, walked = [], [], []
    forward, hold_translation, walk = search.forward_on_all_points, search.hold_translation, search.walk_ridges
    monkeypatch.setattr(search, "forward_on_all_points", lambda o, T, b: placed.append(T) or forward(o, T, b))
    monkeypatch.setattr(search, "walk_ridges", lambda o, T, b, w: walked.append(w) or walk(o, T, b, w))
    monkeypatch.setattr(
        search,
        "hold_translation",
        lambda f, T, T0, axes, stage, *a: (
            held.append((list(axes), stage)) or hold_translation(f, T, T0, axes, stage, *a)
        ),
    )
    start = rotated(frame.T_cam_lidar, 1, 0.5)
    second = SearchStage(1.0, 0.3, 0.01, 2, 6, coarse=False)
    quick = dict(
        stages=(SearchStage(2.0, 0.5, 0.02, 2, 8, coarse=False),), second_pass=second, ascent_steps=2, check=False
    )
    calibrate_rig([frame] * 3, start, range_split_m=12.0, distinct_scenes=False, **quick)
    # The local search's objective splits; the screening's does not, nor the one that places Z afterwards.
    assert sorted(built, key=str) == [12.0, None, None]
    # Z is placed twice: after the search, and after the other axes were searched again with it held (the second
    # pass's own stage).
    assert len(placed) == 2 and held == [(["tz"], second)]
    assert walked == [search.RIDGE_WALK]  # the ridges walked once, between the two placements of Z
    placed.clear(), held.clear(), walked.clear()
    calibrate_rig([frame] * 3, start, range_split_m=12.0, distinct_scenes=False, **{**quick, "second_pass": None})
    assert len(placed) == 1 and not held  # no second pass: Z placed once
    placed.clear(), walked.clear()
    calibrate_rig([frame] * 3, start, range_split_m=12.0, distinct_scenes=False, **{**quick, "ridge_walk": None})
    assert not walked and len(placed) == 2
    built.clear(), placed.clear(), held.clear()
    calibrate_rig([frame] * 2, start, range_split_m=12.0, distinct_scenes=False, **quick)
    assert set(built) == {None} and not placed and not walked  # no split, no Z step, no walk
    built.clear(), held.clear()
    calibrate_rig([frame] * 3, start, range_split_m=12.0, hold=["tz"], distinct_scenes=False, **quick)
    assert sorted(built, key=str) == [12.0, None] and not placed and not walked  # Z held: not placed again
    assert [axes for axes, _ in held] == [["tz"]]  # only the caller's axis held (search.hold_translation)
    # The check of the result, and the probe of its rotation before it, are asked for the same split
    # (kcalib.refine.health_check applies the 3-frame rule).
    asked, check = [], search.health_check
    monkeypatch.setattr(
        search, "health_check", lambda *args, **kwargs: asked.append(kwargs["range_split_m"]) or check(*args, **kwargs)
    )
    calibrate_rig([frame] * 3, start, range_split_m=12.0, distinct_scenes=False, **{**quick, "check": True})
    assert asked == [12.0, 12.0]


def test_the_depth_edges_of_every_frame_rescue_a_gain_under_the_bar(frame, monkeypatch):
    refusal = "the search result gains +1.0e-03 on average over 3 frames: under 1 standard error, 2.0e-03"
    monkeypatch.setattr(acceptance.NeverWorse, "__call__", lambda self, T: (False, refusal))
    # Three copies of one frame gain alike, so any gain is significant: stand in for frames that disagree.
    significant = []
    monkeypatch.setattr(acceptance, "significantly_better", lambda new, old, errors: bool(significant))
    against = []  # the frames whose depth edges prefer the start

    def edges(frames, mounts, poses):
        result = torch.full((len(frames),), 0.2)
        result[against] = 0.05
        return torch.stack([result, torch.full((len(frames),), 0.1)])

    monkeypatch.setattr(acceptance, "edge_alignments", edges)
    start = rotated(frame.T_cam_lidar, 1, 0.5)
    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 2, 8, coarse=False),), ascent_steps=2, check=False)
    quick.update(distinct_scenes=False, consensus_within=None)  # consensus_within None: a move of any size
    rig = calibrate_rig([frame] * 3, start, **quick)
    assert rig.score > rig.start_score  # the premise: a positive mean gain
    assert rig.accepted and rig.winner.endswith("the depth edges of every frame prefer it)"), rig.winner
    assert "it gains +1.0e-03" in rig.winner and rig.edge_scores == pytest.approx((0.2, 0.1))
    assert rig.rescued_by_edges and rig.to_dict()["rescued_by_edges"]
    against.append(1)
    refused = calibrate_rig([frame] * 3, start, **quick)  # one frame's edges disagree
    assert not refused.accepted and not refused.rescued_by_edges
    against.clear()
    assert not calibrate_rig([frame] * 3, start, edge_rescue=False, **quick).accepted
    significant.append(True)  # refused by another test than the gain's bar: never rescued
    assert not calibrate_rig([frame] * 3, start, **quick).accepted
    significant.clear()
    # Few frames: off by default (their samples are point subsets), and a small move is the consensus test's.
    assert not calibrate_rig([frame] * 2, start, **quick).accepted
    assert not calibrate_rig([frame] * 3, start, **{**quick, "consensus_within": (1.0, 0.1)}).accepted


def test_the_reach_bounds_every_axis_of_the_search(frame, monkeypatch):
    import kcalib.refine.search as search

    bounds = []

    def ended(*args, **kwargs):
        bounds.append(args[11])  # _search_paths(frames, mounts, T_start, paths, wide, sparse, ..., split, bound, ...)
        return search._Search(args[2].clone(), "start", [1.0], None)

    monkeypatch.setattr(search, "_search_paths", ended)
    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 2, 8, coarse=False),), ascent_steps=2, check=False)
    quick |= dict(keep_translation=False, keep_unobservable=False)
    calibrate_rig([frame], frame.T_cam_lidar, max_rot_deg=4.0, max_trans_m=0.2, **quick)
    calibrate_rig([frame], frame.T_cam_lidar, **quick)
    expected = [[0.2] * 3 + [math.radians(4.0)] * 3, [0.3] * 3 + [math.radians(12.0)] * 3]
    for bound, wanted in zip(bounds, expected, strict=True):
        assert torch.allclose(bound, torch.tensor(wanted, dtype=torch.float64))
    for bad in (dict(max_rot_deg=0.0), dict(max_trans_m=-0.1)):
        with pytest.raises(ValueError, match="max_rot_deg and max_trans_m must be positive"):
            calibrate_rig([frame], frame.T_cam_lidar, **bad, **quick)


def test_a_small_reach_keeps_the_answer_near_the_start(frame):
    T = frame.T_cam_lidar
    start = rotated(T, 1, 3.0)  # 3 deg of yaw off the truth
    quick = dict(stages=(SearchStage(2.0, 1.0, 0.05, 4, 16, coarse=False),), ascent_steps=5, check=False)
    near = calibrate_rig([frame], start, max_rot_deg=0.5, edge_veto=False, both_sides=False, **quick)
    moved = extrinsic_change(start, near.T_searched)  # the camera-frame rotation vector of the move, deg
    assert moved["angle"] > 0.3 and all(abs(moved[axis]) <= 0.5 + 1e-3 for axis in ("rx", "ry", "rz"))
    assert "ry" in near.at_reach_edge and near.to_dict()["at_reach_edge"] == near.at_reach_edge  # yaw ran into it
    # A translation reach smaller than the turn moves it in se(3) coordinates: the held translation stays the start's.
    tight = calibrate_rig([frame], start, max_trans_m=0.001, edge_veto=False, both_sides=False, **quick)
    assert torch.equal(tight.T_searched[:3, 3], start[:3, 3]) and not {"tx", "ty", "tz"} & set(tight.at_reach_edge)
    free = calibrate_rig([frame], start, edge_veto=False, both_sides=False, **quick)
    assert extrinsic_change(start, free.T_searched)["angle"] > moved["angle"] and free.at_reach_edge == []


def test_restarts_search_again_and_keep_the_end_the_search_objective_rates_best(frame, monkeypatch):
    import kcalib.refine.search as search

    T = frame.T_cam_lidar
    start = rotated(T, 1, 0.8)
    # Stand-in searches that end at known poses: far off, at the truth, a little off (in that order).
    ends = [rotated(T, 0, 1.5), T.clone(), rotated(T, 2, 0.6)]
    calls = []

    def ended(*args, **kwargs):
        calls.append(args[3])  # the candidate's paths, each with its objective
        return search._Search(ends[len(calls) - 1].clone(), "start", [1.0], None)

    monkeypatch.setattr(search, "_search_paths", ended)
    quick = dict(stages=(SearchStage(2.0, 0.5, 0.02, 2, 8, coarse=False),), ascent_steps=2, check=False)
    kept = dict(keep_translation=False, keep_unobservable=False)
    result = calibrate_rig([frame], start, restarts=2, **kept, **quick)
    assert len(calls) == 3 and all(list(paths) == ["start"] for paths in calls)  # every restart from one candidate
    assert calls[0]["start"][1] is calls[2]["start"][1]  # the candidate's objective is built once
    assert torch.allclose(result.T_searched, T)  # the end the frame's NMI rates best
    calls.clear()
    assert torch.allclose(calibrate_rig([frame], start, **kept, **quick).T_searched, ends[0])
    assert len(calls) == 1  # no restarts by default
    with pytest.raises(ValueError, match="restarts must be >= 0"):
        calibrate_rig([frame], start, restarts=-1, **quick)

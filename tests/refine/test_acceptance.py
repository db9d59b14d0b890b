import torch

from kcalib.geometry import vec_to_transform
from kcalib.refine import RigObjective
from kcalib.refine.acceptance import NeverWorse, gains_on_both_sides, incidence_gain, judge, most_frames_gain
from tests.refine.conftest import rotated


class _FixedScores:
    """A stand-in objective: the scores of the start and of every other pose are given, per frame or per sample.

    ``halves`` (optional): every other pose's scores on the left and right image halves, frame-major; else each
    frame's score on both.
    """

    def __init__(self, start, at_start, elsewhere, halves=None):
        self.start, self.at_start, self.elsewhere = start, torch.tensor(at_start), torch.tensor(elsewhere)
        self.halves = None if halves is None else torch.tensor(halves)

    def scores(self, T, blur_px, folds=1, partition="interleaved"):
        if T.dim() == 3:
            return torch.stack([self.scores(pose, blur_px, folds, partition) for pose in T])
        values = self.at_start if torch.equal(T, self.start) else self.elsewhere
        if partition == "columns" and self.halves is not None and not torch.equal(T, self.start):
            return self.halves
        return values.repeat_interleave(folds) if partition == "columns" else values


def test_a_small_move_replaces_the_start_only_when_most_frames_and_most_frame_halves_prefer_it():
    start = torch.eye(4)
    small = vec_to_transform(torch.tensor([0.003, 0.0, 0.0]), torch.tensor([0.0, 0.02, 0.03]))  # 0.17 deg, 3.6 cm
    large = vec_to_transform(torch.tensor([0.03, 0.0, 0.0]), torch.tensor([0.0, 0.02, 0.03]))  # 1.7 deg
    one_loses = _FixedScores(start, [1.0] * 5, [1.002, 1.002, 1.002, 1.002, 0.999])  # mean gain > 1 std. error
    accepts = NeverWorse(one_loses, start, 1.0, folds=1, errors=1.0, both_sides=False, consensus_within=(1.0, 0.1))
    accepted, refusal = accepts(small)
    assert not accepted and refusal == "a move of 0.17 deg / 3.6 cm that only 4 of 5 frames prefer"
    assert accepts(large) == (True, "")  # beyond 1 deg the mean gain decides
    accepts.consensus_within = None
    assert accepts(small) == (True, "")
    every = _FixedScores(start, [1.0] * 5, [1.002, 1.002, 1.002, 1.002, 1.0005])
    assert NeverWorse(every, start, 1.0, 1, 1.0, False, (1.0, 0.1))(small) == (True, "")
    # Every frame gains, yet half of two frames' images prefer the start: 8 of 10 halves is not most.
    split = [1.003, 1.001, 1.003, 1.001, 1.003, 1.001, 1.003, 0.9995, 1.002, 0.9995]
    divided = _FixedScores(start, [1.0] * 5, [1.002, 1.002, 1.002, 1.001, 1.0005], halves=split)
    assert NeverWorse(divided, start, 1.0, 1, 1.0, False, (1.0, 0.1))(small) == (
        False,
        "a move of 0.17 deg / 3.6 cm that only 8 of 10 frame halves prefer",
    )
    one_half = _FixedScores(start, [1.0] * 5, [1.002, 1.002, 1.002, 1.001, 1.0005], halves=split[:-1] + [1.001])
    assert NeverWorse(one_half, start, 1.0, 1, 1.0, False, (1.0, 0.1))(small) == (True, "")  # 9 of 10: a sign test
    losing = _FixedScores(start, [1.0] * 5, [0.999] * 5)  # the NMI test refuses first, and says so
    assert NeverWorse(losing, start, 1.0, 1, 1.0, False, (1.0, 0.1))(small) == (
        False,
        "the search result scores below the start: -1.0e-03 on average over 5 frames",
    )


def test_a_gain_below_the_bar_is_refused_with_its_size_and_the_bar():
    start = torch.eye(4)
    moved = vec_to_transform(torch.tensor([0.03, 0.0, 0.0]), torch.zeros(3))
    # 2 frames of 4 point subsets each: a mean gain of 1.5e-3 against a spread of about 2.1e-3.
    folds = _FixedScores(start, [1.0] * 8, [1.004, 1.003, 1.002, 1.001, 1.002, 1.001, 1.0, 0.999])
    accepted, refusal = NeverWorse(folds, start, 1.0, folds=4, errors=4.0, both_sides=False)(moved)
    gains = torch.tensor([4, 3, 2, 1, 2, 1, 0, -1], dtype=torch.float64) * 1e-3
    bar = 4 * float(gains.std()) / 8**0.5
    assert not accepted and refusal == (
        f"the search result gains +1.5e-03 on average over 8 point subsets of 2 frames: under 4 standard errors, "
        f"{bar:.1e}"
    )
    assert NeverWorse(folds, start, 1.0, folds=4, errors=1.0, both_sides=False)(moved) == (True, "")


def test_most_frames_gain_is_every_frame_up_to_seven_then_a_sign_test():
    assert most_frames_gain(torch.tensor([1.0] * 7 + [-1.0]))  # 7 of 8 by chance: 9 / 256
    assert not most_frames_gain(torch.tensor([1.0] * 6 + [-1.0] * 2))  # 6 of 8: 37 / 256
    assert most_frames_gain(torch.tensor([1.0, 1.0, 1.0]))  # every frame: too few for a sign test at 5%
    assert not most_frames_gain(torch.tensor([1.0] * 6 + [-1.0]))  # 6 of 7: 8 / 128
    assert not most_frames_gain(torch.tensor([0.0] * 6))  # no gain is not a gain


def test_the_halves_test_refuses_a_pose_that_gains_on_one_side_only(frame):
    T = frame.T_cam_lidar
    objective = RigObjective([frame], T)
    start = rotated(T, 1, 1.0)  # a yaw error: the truth is better on both sides
    assert gains_on_both_sides(objective, T, start, 1.0)
    assert not gains_on_both_sides(objective, start, T, 1.0)


def test_the_incidence_veto_refuses_a_result_the_surfaces_score_no_higher_than_the_start(frame):
    T = frame.T_cam_lidar
    start = rotated(T, 0, 1.0)
    incidence = RigObjective([frame], T, cues=("incidence",))
    # The surfaces' incidence prefers the truth to a start 1 deg off in pitch, and not the other way round.
    assert incidence_gain(incidence, T, start, 1.0, 8) > 0 > incidence_gain(incidence, start, T, 1.0, 8)
    passes = NeverWorse(_FixedScores(start, [1.0, 1.0], [1.1, 1.2]), start, 1.0, folds=1, errors=1.0, both_sides=False)
    frames, mounts = [frame], torch.eye(4)[None]
    kept = judge(passes, T, frames, mounts, False, False, None, incidence)
    assert kept.accepted and not kept.incidence_vetoed and kept.incidence_gain > 0
    # Started at the truth, a result 1 deg off that the reflectance test passed is refused by the surfaces.
    passes.T_start = T
    passes.objective = _FixedScores(T, [1.0, 1.0], [1.1, 1.2])
    vetoed = judge(passes, start, frames, mounts, False, False, None, incidence)
    assert not vetoed.accepted and vetoed.incidence_vetoed and vetoed.incidence_gain < 0
    assert judge(passes, start, frames, mounts, False, False, None).accepted  # not asked: not vetoed
    refused = NeverWorse(_FixedScores(T, [1.0, 1.0], [0.9, 0.8]), T, 1.0, folds=1, errors=1.0, both_sides=False)
    assert judge(refused, start, frames, mounts, False, False, None, incidence).incidence_gain is None  # not reached


def test_judge_refuses_last_a_result_whose_rotation_the_frames_cannot_see(frame):
    T = frame.T_cam_lidar
    start = rotated(T, 0, 1.0)
    passes = NeverWorse(_FixedScores(start, [1.0, 1.0], [1.1, 1.2]), start, 1.0, folds=1, errors=1.0, both_sides=False)
    frames, mounts = [frame], torch.eye(4)[None]
    asked = []
    blind = judge(passes, T, frames, mounts, False, False, None, None, lambda pose: asked.append(pose) or ["rz"])
    assert [torch.equal(p, T) for p in asked] == [True]  # the result is checked, not the start
    assert not blind.accepted and blind.unseen_rotation == ("rz",) and blind.refusal == ""
    seen = judge(passes, T, frames, mounts, False, False, None, None, lambda pose: [])
    assert seen.accepted and seen.unseen_rotation == ()
    refused = NeverWorse(_FixedScores(start, [1.0, 1.0], [0.9, 0.8]), start, 1.0, folds=1, errors=1.0, both_sides=False)
    asked.clear()
    judge(refused, T, frames, mounts, False, False, None, None, lambda pose: asked.append(pose) or ["rz"])
    assert asked == []  # a result the test refused is not checked

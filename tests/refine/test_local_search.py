import math

import pytest
import torch

from kcalib.geometry import pose_errors, vec_to_transform
from kcalib.refine.landscape import perturb
from kcalib.refine.local_search import (
    RidgeWalk,
    correction_between,
    forward_on_all_points,
    walk_ridges,
    within_reach,
)


def test_forward_is_placed_at_the_best_of_its_grid_the_rest_held():
    class Peaked:  # a stand-in objective whose score peaks where the camera z translation is 0.33
        def set_reference(self, T):
            self.reference = T

        def scores(self, poses, blur_px):
            return -((poses[:, 2, 3] - 0.33) ** 2)[:, None]

    T = vec_to_transform(torch.tensor([0.02, -0.01, 0.03]), torch.tensor([0.1, -0.2, 0.3]))
    placed = forward_on_all_points(Peaked(), T, 1.0)
    assert abs(float(placed[2, 3]) - 0.33) < 1e-5
    assert torch.allclose(placed[:3, :3], T[:3, :3]) and torch.allclose(placed[:2, 3], T[:2, 3], atol=1e-6)
    assert abs(float(forward_on_all_points(Peaked(), T, 1.0, reach_m=0.02)[2, 3]) - 0.32) < 1e-5  # its grid's end


def test_the_ridge_walk_jumps_along_both_lateral_ridges_to_their_best_points():
    T = vec_to_transform(torch.tensor([0.02, -0.01, 0.03]), torch.tensor([0.1, -0.2, 0.3]))
    # The peak 5 cm down with 0.2 deg of pitch and 3 cm sideways with -0.1 deg of yaw, on both grids' points.
    peak_xi = torch.tensor([[-0.03, 0.05, 0.0, math.radians(0.2), math.radians(-0.1), 0.0]], dtype=torch.float64)
    peak = perturb(T, peak_xi)[0].double()

    class Ridged:  # a stand-in objective: narrow across each ridge (the turn), wide along it (the shift)
        def set_reference(self, T):
            self.reference = T

        def scores(self, poses, blur_px):
            delta = poses.double() @ torch.linalg.inv(peak)
            turn = torch.stack([delta[:, 2, 1], delta[:, 0, 2]], 1)  # rotation about x and y (small angles)
            shift = delta[:, :2, 3]
            return (-(turn / 1e-3).pow(2).sum(1) - (shift / 0.05).pow(2).sum(1))[:, None]

    objective = Ridged()
    walked = walk_ridges(objective, T, 1.0, RidgeWalk(0.08, 0.4, 8))
    errors = pose_errors(walked[None], peak.float()[None])
    assert float(errors.translation) < 0.003 and math.degrees(float(errors.angle)) < 0.02
    assert abs(float(walked[2, 3] - T[2, 3])) < 2e-3  # Z is not a ridge axis: it stays
    before, after = (float(objective.scores(P[None], 1.0)) for P in (T, walked))
    assert after >= before
    with pytest.raises(ValueError, match="steps"):
        RidgeWalk(0.08, 0.4, 0)
    with pytest.raises(ValueError, match="reach_m and reach_deg"):
        RidgeWalk(0.08, -0.4, 8)
    # A grid that does not reach the peak stops at its end, nearer than it started.
    short = walk_ridges(objective, T, 1.0, RidgeWalk(0.02, 0.1, 2))
    assert float(pose_errors(short[None], peak.float()[None]).translation) < float(
        pose_errors(T[None], peak.float()[None]).translation
    )


def test_within_reach_clamps_each_axis_of_the_move_and_leaves_a_pose_inside_alone():
    start = vec_to_transform(torch.tensor([0.1, -0.2, 0.3]), torch.tensor([0.5, -0.2, 1.0]))
    box = torch.tensor([0.1, 0.1, 0.1, 0.02, 0.02, 0.02], dtype=torch.float64)
    inside = perturb(start, torch.tensor([[0.05, 0.0, -0.05, 0.01, 0.0, -0.01]]))[0]
    assert torch.equal(within_reach(inside, start, box), inside)
    far = perturb(start, torch.tensor([[0.3, 0.0, -0.05, 0.0, 0.1, 0.0]]))[0]
    expected = torch.tensor([0.1, 0.0, -0.05, 0.0, 0.02, 0.0], dtype=torch.float64)
    assert torch.allclose(correction_between(start, within_reach(far, start, box)), expected, atol=1e-5)
    turned = perturb(start, torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.2, 0.0]]))[0]  # a turn moves se(3)'s translation
    kept = within_reach(turned, start, box, held=("tx",))
    assert torch.equal(kept[0, 3], start[0, 3]) and not torch.allclose(kept[2, 3], start[2, 3])

"""Whether a search result may replace the start: the tests behind "never a pose the frames rate worse".

:func:`kcalib.refine.calibrate_rig` returns its search result only when :class:`NeverWorse` passes it: a mean gain
over the frames (or point subsets of one or two frames) above a number of standard errors, a small move that most
frames and most halves of their images prefer, and with one or two frames a gain on both halves of the image.
:func:`mean_edge_alignment` is the depth-edge cue it checks a result of one or two frames against, and
:func:`judge` the whole decision: the test, then that veto and the surfaces' incidence (:func:`incidence_gain`, one
or two frames), or, with 3 or more frames, the edges' rescue of a gain under the bar, and last the check of the
result's rotation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import torch

from kcalib.data.frame import Frame
from kcalib.geometry.se3 import extrinsic_change
from kcalib.refine.objectives import edge_alignment, prepare_frame
from kcalib.refine.rig_objective import RigObjective


def significantly_better(new: torch.Tensor, old: torch.Tensor, errors: float) -> bool:
    """Whether ``new`` beats ``old`` by more than ``errors`` standard errors of their mean paired difference.

    ``new`` and ``old`` are ``(K,)`` paired scores: one per frame, or per point fold of one or two frames.

    Example:
        >>> old = torch.ones(4)
        >>> significantly_better(old + torch.tensor([1.0, 2, 3, 4]), old, 1.0), significantly_better(old, old, 1.0)
        (True, False)
    """
    gain = (new - old).double()
    return float(gain.mean()) > 0 and float(gain.mean()) > errors * float(gain.std()) / math.sqrt(len(gain))


def is_small_move(T_start: torch.Tensor, T: torch.Tensor, within: tuple[float, float] | None) -> bool:
    """Whether ``T`` lies less than ``within = (deg, m)`` from ``T_start`` in both angle and translation.

    ``T_start`` and ``T`` are ``(4, 4)`` extrinsics (LiDAR -> camera); ``within=None``: no move is small.

    Example:
        >>> from kcalib.geometry import vec_to_transform
        >>> turned = vec_to_transform(torch.tensor([0.0, 0.01, 0.0]), torch.zeros(3))  # 0.57 deg
        >>> is_small_move(torch.eye(4), turned, (1.0, 0.1)), is_small_move(torch.eye(4), turned, (0.5, 0.1))
        (True, False)
    """
    if within is None:
        return False
    move = extrinsic_change(T_start, T)
    return move["angle"] < within[0] and move["translation"] < 100 * within[1]


def too_small_a_gain(gains: torch.Tensor, errors: float, folds: int = 1) -> str:
    """Say why the paired ``gains`` ``(K,)`` do not pass :func:`significantly_better` at ``errors`` standard errors.

    ``folds`` point subsets per frame make the ``K`` samples (1: one per frame).

    Example:
        >>> too_small_a_gain(torch.tensor([3e-3, -1e-3, 4e-3, 2e-3]), 4.0)
        'the search result gains +2.0e-03 on average over 4 frames: under 4 standard errors, 4.3e-03'
        >>> too_small_a_gain(torch.tensor([-1e-3, -2e-3]), 1.0, folds=2)
        'the search result scores below the start: -1.5e-03 on average over 2 point subsets of 1 frame'
    """
    gains = gains.double()
    frames = len(gains) // folds
    samples = (
        f"{len(gains)} frames" if folds == 1 else f"{len(gains)} point subsets of {frames} frame" + "s" * (frames > 1)
    )
    mean = float(gains.mean())
    if mean <= 0:
        return f"the search result scores below the start: {mean:+.1e} on average over {samples}"
    bar = errors * float(gains.std()) / math.sqrt(len(gains))
    unit = "standard error" + "s" * (errors != 1)
    return f"the search result gains {mean:+.1e} on average over {samples}: under {errors:g} {unit}, {bar:.1e}"


def most_frames_gain(gains: torch.Tensor, level: float = 0.05) -> bool:
    """Whether every one of the paired gains ``(K,)`` is positive, or so many are that chance would give it ``< level``.

    The ``K`` gains are independent samples (frames, or halves of frames). The second is a one-sided sign test; it
    decides from 8 samples on (7 of them must gain, 9 of 10), where it lets some lose. Below that every sample must
    gain (3 or 4 cannot reach 5% by signs alone).

    Example:
        >>> most_frames_gain(torch.tensor([1.0, 2, 3, 4, 5])), most_frames_gain(torch.tensor([1.0, 2, 3, 4, -5]))
        (True, False)
    """
    frames, gaining = len(gains), int((gains > 0).sum())
    chance = sum(math.comb(frames, k) for k in range(gaining, frames + 1)) / 2**frames
    return gaining == frames or chance < level


def half_gains(objective: RigObjective, T: torch.Tensor, T_start: torch.Tensor, blur_px: float) -> torch.Tensor:
    """Return ``(F, 2)``: each frame's gain of ``T`` over ``T_start`` on the left and on the right half of its image.

    ``T`` and ``T_start`` are ``(4, 4)`` extrinsics (LiDAR -> camera) scored by ``objective`` at ``blur_px``; the
    halves are split where the points land at the objective's reference pose. They share no structure, so they are
    independent samples of a gain where interleaved point subsets are not.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> objective = RigObjective([Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))] * 2, torch.eye(4))
        >>> half_gains(objective, torch.eye(4), torch.eye(4), 1.0)  # a pose against itself gains nothing
        tensor([[0., 0.],
                [0., 0.]])
    """
    halves = objective.scores(torch.stack([T, T_start]), blur_px, folds=2, partition="columns")  # (2, F * 2)
    return (halves[0] - halves[1]).view(-1, 2)


def gains_on_both_sides(objective: RigObjective, T: torch.Tensor, T_start: torch.Tensor, blur_px: float) -> bool:
    """Whether ``T`` scores above ``T_start`` on the left and on the right half of the images (means over frames).

    ``T`` and ``T_start`` are ``(4, 4)`` extrinsics (LiDAR -> camera) scored by ``objective`` at ``blur_px``.

    Example:
        >>> from kcalib.data import Frame
        >>> from kcalib.geometry import vec_to_transform
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> objective = RigObjective([Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))], torch.eye(4))
        >>> turned = vec_to_transform(torch.tensor([0.0, 0.02, 0.0]), torch.zeros(3))
        >>> isinstance(gains_on_both_sides(objective, torch.eye(4), turned, 1.0), bool)
        True
    """
    return bool((half_gains(objective, T, T_start, blur_px).mean(0) > 0).all())


@dataclass
class NeverWorse:
    """The test a search result must pass to replace the start (:func:`kcalib.refine.calibrate_rig`, step 3).

    ``objective`` scores both poses with the occlusion seen from the result (set by the caller); ``folds`` point
    subsets per frame are the samples of the paired gains, ``errors`` the standard errors their mean must exceed.
    ``T_start`` is ``(4, 4)``; ``both_sides`` asks for :func:`gains_on_both_sides` too, and ``consensus_within``
    ``(deg, m)`` for :func:`most_frames_gain` over the frames and over their image halves (:func:`half_gains`) on
    moves smaller than that.
    """

    objective: RigObjective
    T_start: torch.Tensor
    blur_px: float
    folds: int
    errors: float
    both_sides: bool
    consensus_within: tuple[float, float] | None = None

    def __call__(self, T: torch.Tensor) -> tuple[bool, str]:
        """Whether ``T`` beats the start, and why not (``""`` when it does).

        ``T`` is ``(4, 4)``. The reasons: its mean gain is below the bar (:func:`too_small_a_gain`), the halves
        test refused it, or it is a small move (``consensus_within``) that too few frames or frame halves prefer.
        """
        with torch.no_grad():
            new = self.objective.scores(T, self.blur_px, self.folds)
            old = self.objective.scores(self.T_start, self.blur_px, self.folds)
            if not significantly_better(new, old, self.errors):
                return False, too_small_a_gain(new - old, self.errors, self.folds)
            if self.both_sides and not gains_on_both_sides(self.objective, T, self.T_start, self.blur_px):
                return False, "the search result scores below the start on one half of the image"
            if not is_small_move(self.T_start, T, self.consensus_within):
                return True, ""
            move = extrinsic_change(self.T_start, T)
            halves = half_gains(self.objective, T, self.T_start, self.blur_px).flatten()
        for gains, samples in ((new - old, "frames"), (halves, "frame halves")):
            if not most_frames_gain(gains):
                return False, (
                    f"a move of {move['angle']:.2f} deg / {move['translation']:.1f} cm that only "
                    f"{int((gains > 0).sum())} of {len(gains)} {samples} prefer"
                )
        return True, ""


def edge_alignments(frames: Sequence[Frame], mounts: torch.Tensor, poses: Sequence[torch.Tensor]) -> torch.Tensor:
    """:func:`~kcalib.refine.edge_alignment` of each pose on each frame, ``(P, F)``.

    Each pose is a ``(4, 4)`` extrinsic (LiDAR -> reference camera); frame ``i`` is seen through ``mounts[i] @ pose``
    (``mounts``: ``(F, 4, 4)``, identities for frames of one camera).

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> frame = Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))
        >>> edge_alignments([frame] * 3, torch.eye(4).expand(3, 4, 4), [torch.eye(4), torch.eye(4)]).shape
        torch.Size([2, 3])
    """
    prepared = [prepare_frame(f) for f in frames]
    with torch.no_grad():
        return torch.stack(
            [
                torch.stack([edge_alignment(p, m @ pose) for p, m in zip(prepared, mounts, strict=True)])
                for pose in poses
            ]
        ).float()


def mean_edge_alignment(
    frames: Sequence[Frame], mounts: torch.Tensor, poses: Sequence[torch.Tensor]
) -> tuple[float, ...]:
    """:func:`~kcalib.refine.edge_alignment` of each pose, mean over the frames (see :func:`edge_alignments`).

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> frame = Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))
        >>> len(mean_edge_alignment([frame], torch.eye(4)[None], [torch.eye(4), torch.eye(4)]))
        2
    """
    return tuple(float(v) for v in edge_alignments(frames, mounts, poses).mean(1))


def incidence_gain(
    objective: RigObjective, T: torch.Tensor, T_start: torch.Tensor, blur_px: float, folds: int
) -> float:
    """Mean gain of ``T`` over ``T_start`` (``(4, 4)`` each) on ``objective`` scored on ``folds`` point subsets a frame.

    ``objective`` is meant to score the surfaces' incidence (``RigObjective(cues=("incidence",))``), a cue that does
    not share reflectance NMI's false maxima; the vetoes of :func:`judge` and the veto's record use it.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> frame = Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))
        >>> incidence_gain(RigObjective([frame], torch.eye(4), cues=("incidence",)), torch.eye(4), torch.eye(4), 1.0, 8)
        0.0
    """
    with torch.no_grad():
        return float((objective.scores(T, blur_px, folds) - objective.scores(T_start, blur_px, folds)).mean())


@dataclass
class Judgement:
    """What :func:`judge` decided about a search result.

    Attributes:
        accepted: the result replaces the start.
        refusal: why :class:`NeverWorse` refused it (``""`` when it passed); kept when the edges rescue it.
        vetoed: it passed, and the depth edges fit it worse than the start (the edge veto refused it).
        rescued: it was refused for a gain under the bar, and the depth edges of every frame prefer it.
        edge_scores: the mean depth-edge alignment of the result and of the start, where the edges were asked.
        incidence_vetoed: it passed (and the edges did not refuse it), and the surfaces' incidence scores it no
            higher than the start (the incidence veto refused it).
        incidence_gain: the mean gain of the result over the start by the surfaces' incidence, where it was asked.
        unseen_rotation: it passed every other test, and the health check around it finds these rotation axes not
            observable (``calibrate_rig``'s ``unobservable_veto``): a false maximum, refused.
    """

    accepted: bool
    refusal: str = ""
    vetoed: bool = False
    rescued: bool = False
    edge_scores: tuple[float, float] | None = None
    incidence_vetoed: bool = False
    incidence_gain: float | None = None
    unseen_rotation: tuple[str, ...] = ()


def judge(
    test: NeverWorse,
    T: torch.Tensor,
    frames: Sequence[Frame],
    mounts: torch.Tensor,
    edge_veto: bool,
    edge_rescue: bool,
    rescue_beyond: tuple[float, float] | None,
    incidence: RigObjective | None = None,
    unseen_rotation: Callable[[torch.Tensor], Sequence[str]] | None = None,
) -> Judgement:
    """Decide whether the search result ``T (4, 4)`` replaces ``test.T_start``: :class:`NeverWorse`, then the vetoes.

    With ``edge_veto`` a result the test passed is refused when :func:`mean_edge_alignment` prefers the start (NMI's
    false maxima on one or two frames can outscore the truth). With ``incidence``, the same frames scored by the
    surfaces' incidence (``RigObjective(cues=("incidence",))``, occlusion seen from ``T``), a result is then refused
    when that cue scores it no higher than the start over ``test.folds`` point subsets (:func:`incidence_gain`): a
    cue of the scans' shape alone, which a false maximum of their reflectance seldom fools. With ``edge_rescue`` a
    result refused for a positive
    mean gain under the bar (no other reason), at least ``rescue_beyond`` ``(deg, m)`` from the start (any result when
    ``None``, see :func:`is_small_move`), is accepted when the depth edges of every frame prefer it
    (:func:`edge_alignments`): the frames' gains disagree because some have a false maximum near the start. Last,
    ``unseen_rotation(T)`` (the rotation axes the health check around ``T`` finds not observable, see
    :attr:`kcalib.refine.Landscape.unseen_rotation`) refuses a result that passed everything else when it names any:
    at a right extrinsic the frames agree about the rotation. ``T`` and ``test.T_start`` are ``T_cam_lidar`` (LiDAR ->
    the reference camera); ``frames`` and ``mounts (F, 4, 4)`` are those of ``test.objective``.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> frame = Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))
        >>> test = NeverWorse(RigObjective([frame], torch.eye(4)), torch.eye(4), 1.0, 8, 4.0, both_sides=False)
        >>> judgement = judge(test, torch.eye(4), [frame], torch.eye(4)[None], True, False, None)
        >>> judgement.accepted, judgement.refusal.startswith("the search result")  # the start itself gains nothing
        (False, True)
    """
    judgement = _test_and_edge_vetoes(test, T, frames, mounts, edge_veto, edge_rescue, rescue_beyond, incidence)
    if judgement.accepted and unseen_rotation is not None:
        unseen = tuple(unseen_rotation(T))
        if unseen:
            return replace(judgement, accepted=False, unseen_rotation=unseen)
    return judgement


def _test_and_edge_vetoes(
    test: NeverWorse,
    T: torch.Tensor,
    frames: Sequence[Frame],
    mounts: torch.Tensor,
    edge_veto: bool,
    edge_rescue: bool,
    rescue_beyond: tuple[float, float] | None,
    incidence: RigObjective | None,
) -> Judgement:
    """:func:`judge` up to the rotation's check: the test, the edge and incidence vetoes, the edges' rescue."""
    accepted, refusal = test(T)
    edge_scores = None
    if accepted and edge_veto:
        scores = mean_edge_alignment(frames, mounts, (T, test.T_start))
        edge_scores = (scores[0], scores[1])
        if edge_scores[0] < edge_scores[1]:
            return Judgement(False, refusal, vetoed=True, edge_scores=edge_scores)
    if accepted and incidence is not None:
        gain = incidence_gain(incidence, T, test.T_start, test.blur_px, test.folds)
        return Judgement(gain > 0, refusal, edge_scores=edge_scores, incidence_vetoed=gain <= 0, incidence_gain=gain)
    if accepted:
        return Judgement(True, refusal, edge_scores=edge_scores)
    if not accepted and edge_rescue and not is_small_move(test.T_start, T, rescue_beyond):
        with torch.no_grad():  # the samples the test judged (point folds with 1-2 frames)
            new = test.objective.scores(T, test.blur_px, test.folds)
            old = test.objective.scores(test.T_start, test.blur_px, test.folds)
        if float((new - old).mean()) > 0 and not significantly_better(new, old, test.errors):
            per_frame = edge_alignments(frames, mounts, (T, test.T_start))
            rescued = bool((per_frame[0] > per_frame[1]).all())
            edge_scores = (float(per_frame[0].mean()), float(per_frame[1].mean()))
            return Judgement(rescued, refusal, rescued=rescued, edge_scores=edge_scores)
    return Judgement(accepted, refusal)

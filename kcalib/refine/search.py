"""One extrinsic for a rig from several frames: rank the candidates, search globally, refine, never return worse.

:func:`calibrate_rig` is the training-free path from a rough start (the paper's +-10 deg / +-0.25 m) to one
``T_cam_lidar``:

1. **Candidates** (the start, a network's estimate on every frame when a model is given, the median of those, and
   for cameras that look around the best poses of a rotation grid about the start) are each improved by a short
   gradient ascent on a blur pyramid and ranked by the score they reach; the search continues from the best.
   Ranked as given, the start often outscores a network estimate 2 deg off, and a wide sampling search finds the
   objective's false maxima: it has no funnel at that distance, while its local gradient on a blurred image still
   points the right way (measured on KITTI training 000001-000005). Cameras that look every way leave a wrong
   rotation no image to fit by chance, so there the grid's best poses are near the truth (simulated rigs).
2. **Local search, coarse to fine**: a cross-entropy method in se(3) (sample a population of corrections around
   the current mean, keep the best quarter, refit the mean and spread), batched over poses, bounded to the start's
   range. When the winner's ascent went far (3 deg or 15 cm), the first stage also runs from the winner as given
   and the better of the two goes on: a long ascent can end on a false maximum. With 3 or more frames it scores
   the points nearer and farther than 15 m with a histogram each (``range_split_m``): far points fix the rotation,
   near ones the translation, and weighed by count the near ones leave a sideways shift traded for a turn. Z, which
   only near points see, is then placed alone on all points as one; a 2-D grid over each lateral ridge (a vertical
   shift against pitch, a sideways one against yaw) jumps to the ridge's best point, which a local search that
   entered it elsewhere does not reach; then once more the other axes on the split with that Z held, and Z on all
   points. The score is flat along the ridges, so where a search ends depends on its random
   draws: ``restarts`` runs it again from the same candidate and keeps the end the search's objective rates best.
3. **Never worse**: with one or two frames, the translation keeps the start's value (on real frames their
   translation was no better than the start's on average, and every run it made worse came from it), and the
   rotation is searched again around it. The result then replaces the start only when its score at the finest
   level beats the start's by more than one standard error of the paired gains over frames, or, with one or two
   frames, four over disjoint point subsets of them (8 in all). With 3 or more frames a move of less than 1 deg and
   10 cm must also gain on most frames and on most halves of their images (sign tests): a good start is not nudged
   by the objective's scatter. A result that passes from one or two frames is still refused when it does not also score
   above the start on the left and on the right half of the images (halves share no structure; a false maximum
   aligns one side at the other's expense), or when its LiDAR depth edges fit the image edges worse than the
   start's (:func:`~kcalib.refine.edge_alignment`, mean over frames), or when the surfaces' incidence (a cue of the
   scans' shape alone, :func:`kcalib.geometry.surface_incidence`) scores it no higher than the start: independent
   evidence against NMI's false maxima. With 3 or more frames, a move beyond 1 deg or 10 cm whose mean gain is
   positive but under the bar still replaces the start when the depth edges of every frame prefer it: the frames'
   gains disagree then because some have a false maximum near the start. Last, with 3 or more frames, a result
   around which the health check finds a rotation axis not observable is refused: at a right extrinsic the frames
   agree about the rotation, at a false maximum that one frame carries they do not. The tests live in
   :mod:`kcalib.refine.acceptance`.
4. **Restarts after a false maximum** (``veto_restarts``: a result refused by that test, or by any test after it
   moved more than 1 deg or 10 cm, ``consensus_within``): the start was then farther off than the search reaches
   from it, so the poses of a rotation grid about the start that every frame scores well are ascended together,
   and the search and its tests run again from the best ends whose rotation the frames see, until a result passes.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import torch
from kornia.geometry.liegroup import Se3

from kcalib._checks import check_transform
from kcalib.data.frame import Frame, repeated_scenes
from kcalib.geometry.metrics import pose_errors
from kcalib.geometry.se3 import extrinsic_change
from kcalib.models.calibrator import Calibrator
from kcalib.refine.acceptance import Judgement, NeverWorse, judge
from kcalib.refine.landscape import AXES, ROTATION_AXES, Landscape, health_check, landscape, perturb
from kcalib.refine.local_search import (
    DEFAULT_STAGES,
    RIDGE_WALK,
    SECOND_PASS,
    TRANSLATION_AXES,
    RidgeWalk,
    SearchStage,
    correction_between,
    decoupled,
    forward_on_all_points,
    hold_translation,
    local_search,
    walk_ridges,
    within_reach,
)
from kcalib.refine.plausibility import warn_if_implausible
from kcalib.refine.rig_objective import RANGE_SPLIT_M, RigObjective, cues_for, range_split_for, rig_mounts

VETO_RESTARTS = 3
"""How many times :func:`calibrate_rig` searches again after its result is refused as a false maximum."""
RESTART_POSES = 40
"""Rotation-grid poses (the best by their worst frame) ascended together before those searches."""
RESTART_ENDS_CHECKED = 10
"""How many of their ascended ends, best score first, the rotation sweeps look at for one every frame sees."""


@dataclass
class RigCalibration:
    """The result of :func:`calibrate_rig`.

    Attributes:
        T_cam_lidar: ``(4, 4)`` extrinsic (LiDAR -> camera) of the rig.
        score: mean objective over the frames at the finest level, at the result.
        start_score: the same at ``T_init``.
        candidates: ``name -> score`` every candidate reached in the screening (the restarts' too), best first.
        winner: which candidate the search started from, and whether its result was kept (``"... -> search"``) or
            the start was returned.
        accepted: whether the search result replaced the start.
        seconds: wall time of candidates, search and acceptance (not of the check).
        check: the health check around the result (:func:`kcalib.refine.landscape`), when asked for.
        history: best mean score after each stage.
        kept_axes: translation axes left at the start's value: those held by the caller (``hold``), and all three
            with fewer than 3 frames (``keep_translation``), else those the frames cannot see (``keep_unobservable``).
        edge_scores: :func:`kcalib.refine.edge_alignment` (mean over frames) of the search result and of the start,
            when the result passed the NMI test and was checked against the depth edges (the result is kept only if
            the first is not lower), or when its gain was too small and the edges were asked to rescue it
            (``edge_rescue``).
        frame_gains: ``frame name -> score of the search result minus the start's`` at the finest level, whether
            or not the result was kept; a frame with a negative gain disagrees with the others (a moving object,
            a time offset, a false maximum of that frame).
        T_init: ``(4, 4)`` the start the search began from (``None`` when not recorded).
        repeats: names of the frames left out because their image repeats an earlier frame's of the same camera
            (``distinct_scenes``).
        held: the translation axes the caller held at the start (``hold``): measured, so the check's verdict on
            them does not make the result unreliable.
        T_searched: ``(4, 4)`` the search's result (its held translation axes at the start), whether or not it
            replaced the start: when the start was kept, the move the frames did not support (``None``: not recorded).
        rescued_by_edges: whether the result replaced the start although its mean gain was under the bar, because
            the depth edges of every frame preferred it (``edge_rescue``): weaker evidence than a significant gain.
        at_reach_edge: the axes (``tx`` ... ``rz``, the search's se(3) correction from the start) along which the
            search's result (``T_searched``, taken or not) lies at the edge of the search's reach (``max_rot_deg``,
            ``max_trans_m``): the start may be farther off than the reach allows, or the search ran into the edge
            of a false maximum.
        incidence_gain: the search result's mean gain over the start by the surfaces' incidence
            (``incidence_veto``; the result is kept only if it is positive), when it was asked.
        cues: what of the points the objective matched with the grey level (``"reflectance"``, or
            ``"incidence"`` for scans without intensity; see :func:`calibrate_rig`).
        unseen_rotation: the rotation axes the health check around the search result found not observable, when
            that refused it (``unobservable_veto``): the search likely ended on a false maximum, and the start was
            probably farther off than the search reaches from it (a network's estimate or a closer start helps).
        veto_restarts: how many times the search ran again, from ascended poses of a rotation grid about the
            start, after its first result was refused as a false maximum (by that veto, or by any test after a move
            beyond ``consensus_within``; ``veto_restarts``); the winner then reads ``"restart k: ..."``.
        restart_poses: how many rotation-grid poses were ascended for those searches (0: the first result was not
            refused so; when some were but no search ran, none of their ends had a rotation the frames see).
    """

    T_cam_lidar: torch.Tensor
    score: float
    start_score: float
    candidates: dict[str, float]
    winner: str
    accepted: bool
    seconds: float
    check: Landscape | None = None
    history: list[float] = field(default_factory=list)
    kept_axes: list[str] = field(default_factory=list)
    edge_scores: tuple[float, float] | None = None
    frame_gains: dict[str, float] = field(default_factory=dict)
    T_init: torch.Tensor | None = None
    repeats: list[str] = field(default_factory=list)
    held: list[str] = field(default_factory=list)
    T_searched: torch.Tensor | None = None
    rescued_by_edges: bool = False
    at_reach_edge: list[str] = field(default_factory=list)
    incidence_gain: float | None = None
    cues: tuple[str, ...] = ("reflectance",)
    unseen_rotation: list[str] = field(default_factory=list)
    veto_restarts: int = 0
    restart_poses: int = 0

    @property
    def correction(self) -> dict[str, float]:
        """How far the result lies from the start: ``tx, ty, tz`` in cm, ``rx, ry, rz`` in deg, camera axes.

        The translation is the change of ``T_cam_lidar``'s translation, the rotation the rotation vector of
        ``R R_init^T``; ``angle`` (deg) and ``translation`` (cm) are their sizes. Empty when the start was not
        recorded.
        """
        return {} if self.T_init is None else extrinsic_change(self.T_init, self.T_cam_lidar)

    @property
    def searched_correction(self) -> dict[str, float]:
        """How far the search's result lies from the start (as :attr:`correction`), whether it was kept or not."""
        if self.T_init is None or self.T_searched is None:
            return {}
        return extrinsic_change(self.T_init, self.T_searched)

    @property
    def disagreeing_frames(self) -> list[str]:
        """The frames that score the search result below the start (see ``frame_gains``)."""
        return [name for name, gain in self.frame_gains.items() if gain < 0]

    @property
    def reliable(self) -> bool:
        """Whether the check found every axis observable but those held as measured (``False`` without a check)."""
        return self.check is not None and all(
            not a.verdict.startswith("not observable") for name, a in self.check.axes.items() if name not in self.held
        )

    @property
    def uncertainty(self) -> dict[str, float]:
        """Per-axis uncertainty of the result (cm, deg) from the check's bootstrap over frames (empty without).

        The larger of the axis' spread with the other axes held and with its pair partner free (a ridge), so an
        error along the tx-ry or ty-rx ridge shows. Blind to errors the frames share (see
        :mod:`kcalib.refine.landscape`).
        """
        if self.check is None:
            return {}
        return {k: max(a.uncertainty, a.profiled_uncertainty or 0.0) for k, a in self.check.axes.items()}

    def to_dict(self) -> dict:
        """Return a JSON-ready record of how the result was reached (for the calibration file); no tensors."""
        return {
            "frames": self.check.frames if self.check else None,
            "winner": self.winner,
            "accepted": self.accepted,
            "rescued_by_edges": self.rescued_by_edges,
            "at_reach_edge": self.at_reach_edge,
            "score": self.score,
            "start_score": self.start_score,
            "candidates": self.candidates,
            "seconds": self.seconds,
            "reliable": self.reliable,
            "uncertainty_cm_deg": self.uncertainty,
            "translation_axes_kept_at_start": self.kept_axes,
            "translation_axes_held_as_given": self.held,
            "edge_scores_result_start": self.edge_scores,
            "incidence_gain": self.incidence_gain,
            "cues": list(self.cues),
            "search_result_rotation_not_observable": self.unseen_rotation,
            "restarts_after_a_false_maximum": self.veto_restarts,
            "rotation_grid_poses_ascended_for_them": self.restart_poses,
            "frame_gains": self.frame_gains,
            "frames_left_out_repeating_a_scene": self.repeats,
            "correction_from_start_cm_deg": self.correction,
            "search_result_from_start_cm_deg": self.searched_correction,
            "search_result_T_cam_lidar": None if self.T_searched is None else self.T_searched.tolist(),
            "verdicts": {k: a.verdict for k, a in self.check.axes.items()} if self.check else None,
            "frames_needed": {k: a.frames_needed for k, a in self.check.axes.items() if a.frames_needed}
            if self.check
            else None,
        }


def _ascend(objective, T_start, xi, blurs, steps, lr, bound, translation_scale=1.0):
    """Adam ascent of each pose's mean score over ``exp(xi) @ T_start`` from ``xi (C, 6)``, all in one batch.

    One pyramid level after another. Translation steps are ``translation_scale`` times the rotation steps (metres
    against radians): a 25 cm start error must be walked off in tens of steps. Adam's steps are per element, so each
    pose follows the path it would follow alone, up to float rounding (which the ascent amplifies). Returns the
    final ``xi (C, 6)`` and each one's score ``(C,)`` at the last level.
    """
    scale = torch.tensor([translation_scale] * 3 + [1.0] * 3, dtype=torch.float64)
    u = (xi / scale).clone().requires_grad_(True)
    for blur in blurs:
        optimizer = torch.optim.Adam([u], lr=lr)
        for _ in range(steps):
            with torch.enable_grad():
                T = (Se3.exp(u * scale).matrix() @ T_start.double()).float()
                loss = -objective.scores(T, blur).mean(1).sum()
                optimizer.zero_grad()
                loss.backward()
            optimizer.step()
            with torch.no_grad():
                u.copy_(torch.maximum(torch.minimum(u * scale, bound), -bound) / scale)
        lr *= 0.5
    xi = (u * scale).detach()
    with torch.no_grad():
        values = objective.scores(perturb(T_start, xi), blurs[-1]).mean(1)
    return xi, values


def _candidate_pool(
    frames: Sequence[Frame],
    T_start: torch.Tensor,
    model: Calibrator | None,
    candidates: Mapping[str, torch.Tensor] | None,
    mounts: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """Collect the candidates ``name -> (4, 4)`` (reference camera's extrinsics).

    The start, the network's estimate on every frame, the given ones, and the median of the network's estimates.
    """
    pool: dict[str, torch.Tensor] = {"start": T_start}
    if model is not None:
        with torch.no_grad():
            for i, f in enumerate(frames):
                T_net = model.calibrate(f.image, f.points, f.camera, mounts[i] @ T_start)  # type: ignore[attr-defined]
                # Back to the reference camera's extrinsic (the identity for frames of one camera).
                pool[f"network on {f.name or f'frame {i}'}"] = torch.linalg.inv(mounts[i]) @ T_net.detach().float()
    for name, T in (candidates or {}).items():
        check_transform(T, f"candidates[{name!r}]")
        pool[name] = T.detach().float()
    networks = [correction_between(T_start, T) for name, T in pool.items() if name.startswith("network on")]
    if len(networks) >= 2:  # the per-frame estimates scatter; their median is often nearer than any one of them
        pool["network median"] = perturb(T_start, torch.stack(networks).median(0).values[None])[0]
    return pool


def cameras_look_around(mounts: torch.Tensor, min_deg: float = 90.0) -> bool:
    """Whether two cameras of a rig look at least ``min_deg`` apart (optical axes), as on a car seen all around.

    Args:
        mounts: ``(F, 4, 4)`` reference camera -> camera ``i`` (:func:`kcalib.refine.camera_rig`).
        min_deg: the angle between two optical axes that counts as looking around.

    Example:
        >>> side = torch.tensor([[0.0, 0, -1, 0], [0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1]])  # turned 90 deg
        >>> cameras_look_around(torch.stack([torch.eye(4), side])), cameras_look_around(torch.eye(4)[None])
        (True, False)
    """
    axes = mounts[:, 2, :3].double()  # camera i's optical axis in the reference camera's frame (row 3 of R_i)
    cosines = axes @ axes.T
    return bool((cosines <= math.cos(math.radians(min_deg)) + 1e-9).any())


def rotation_grid(
    objective: RigObjective,
    T_start: torch.Tensor,
    top: int,
    blur_px: float = 4.0,
    step_deg: float = 5.0,
    extent_deg: float = 10.0,
    by: str = "mean",
) -> dict[str, torch.Tensor]:
    """Return the ``top`` best rotations of a grid about the start, the translation held: candidates for far starts.

    Every rotation vector on the grid ``{-extent, ..., 0, ..., extent}^3`` deg (``step_deg`` apart; 125 poses by
    default) is applied to ``T_start`` as ``[exp(omega) R | t]`` and scored by ``objective`` at ``blur_px``; the
    start itself is left out (it is a candidate already).

    Args:
        objective: the multi-frame score (a point subset is enough: it ranks poses degrees apart).
        T_start: ``(4, 4)`` extrinsic (LiDAR -> camera) at the grid's centre.
        top: how many poses to return.
        blur_px, step_deg, extent_deg: the grid's blur (pixels), spacing and half-width (degrees).
        by: rank the poses by the frames' ``"mean"`` score or by their ``"worst"`` (the lowest frame's): a pose
            that one frame's false maximum carries ranks high by the mean, and not by the worst frame.

    Returns:
        ``"rotation grid k" -> (4, 4)``, best first.

    Example:
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(2000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> objective = RigObjective([Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))], torch.eye(4))
        >>> list(rotation_grid(objective, torch.eye(4), top=2))
        ['rotation grid 0', 'rotation grid 1']
    """
    if top < 0:
        raise ValueError(f"top must be >= 0, got {top}")
    if step_deg <= 0 or extent_deg < step_deg:
        raise ValueError(f"need 0 < step_deg <= extent_deg, got step_deg={step_deg}, extent_deg={extent_deg}")
    if by not in ("mean", "worst"):
        raise ValueError(f'by must be "mean" or "worst", got {by!r}')
    if top == 0:
        return {}
    half = int(extent_deg // step_deg)
    values = torch.arange(-half, half + 1, dtype=torch.float64) * math.radians(step_deg)
    omega = torch.cartesian_prod(values, values, values)
    omega = omega[omega.abs().sum(1) > 0]  # the start is a candidate already
    poses = decoupled(T_start, torch.cat([torch.zeros_like(omega), omega], 1))
    with torch.no_grad():
        per_frame = objective.scores(poses, blur_px)
    scores = per_frame.mean(1) if by == "mean" else per_frame.min(1).values
    best = scores.argsort(descending=True)[:top]
    return {f"rotation grid {k}": poses[j] for k, j in enumerate(best.tolist())}


@dataclass
class _Screening:
    """The candidates after their ascent, best score first: names, scores, ``xi (C, 6)`` reached and as given."""

    names: list[str]
    reached: list[float]
    ascended: torch.Tensor
    given: torch.Tensor

    @property
    def ranking(self) -> dict[str, float]:
        return dict(zip(self.names, self.reached, strict=True))


def _screen_candidates(
    objective: RigObjective,
    T_start: torch.Tensor,
    pool: Mapping[str, torch.Tensor],
    bound: torch.Tensor,
    blurs: Sequence[float],
    steps: int,
    lr: float,
    max_candidates: int,
    always: Sequence[str] = (),
) -> _Screening:
    """Ascend the start, the network median and the best-scoring others (``max_candidates`` in all) in one batch.

    The candidates named in ``always`` are ascended too, beyond ``max_candidates``. Returns them all, best first,
    each as the correction ``xi`` about ``T_start`` it reached and as given.
    """
    with torch.no_grad():
        initial = objective.scores(torch.stack(list(pool.values())), blurs[0]).mean(1)
    first = [n for n in ("start", "network median") if n in pool]
    others = sorted(
        (n for n in pool if n not in first and n not in always), key=lambda n: -float(initial[list(pool).index(n)])
    )
    names = (first + others)[:max_candidates] + [n for n in always if n in pool]
    starts = torch.stack([correction_between(T_start, pool[name]).clamp(-bound, bound) for name in names])
    # Every candidate is ascended with the occlusion seen from its own start.
    objective.set_reference(perturb(T_start, starts))
    ascended, reached = _ascend(objective, T_start, starts, blurs, steps, lr, bound)
    order = sorted(range(len(names)), key=lambda k: -float(reached[k]))
    return _Screening([names[k] for k in order], [float(reached[k]) for k in order], ascended[order], starts[order])


def _moved_beyond(xi: torch.Tensor, xi_given: torch.Tensor, deg: float, m: float) -> bool:
    """Whether ``exp(xi)`` lies more than ``deg`` or ``m`` from ``exp(xi_given)`` (both ``(6,)`` about one pose)."""
    ends = perturb(torch.eye(4, dtype=torch.float64), torch.stack([xi, xi_given]).double())
    errors = pose_errors(ends[:1], ends[1:])
    return bool(errors.angle > deg or errors.translation > m)


@dataclass
class _Search:
    """Where one local search from the winning candidate ended: the pose, the path it took, its stage scores."""

    T: torch.Tensor
    name: str
    history: list[float]
    fine: RigObjective


@dataclass
class _Attempt:
    """One pass of :func:`calibrate_rig` over a pool of candidates: the search's result and what judged it."""

    T: torch.Tensor
    name: str
    history: list[float]
    held: dict[str, str]
    frozen: list[str]
    new_scores: torch.Tensor
    old_scores: torch.Tensor
    judgement: Judgement


def _search_paths(
    frames: Sequence[Frame],
    mounts: torch.Tensor,
    T_start: torch.Tensor,
    paths: Mapping[str, tuple[torch.Tensor, RigObjective]],
    wide: RigObjective,
    sparse: RigObjective | None,
    stages: Sequence[SearchStage],
    second_pass: SearchStage | None,
    ridge_walk: RidgeWalk | None,
    hold: Sequence[str],
    split: float | None,
    bound: torch.Tensor,
    generator: torch.Generator,
    max_points: int | None,
    seed: int,
) -> _Search:
    """Search locally from the winning candidate.

    ``paths``: ``name -> (xi (6,), objective)``, the candidate ascended and maybe as given, each with the objective
    of the points that can reach the image from it. Every path runs the first stage and the best on all points goes
    on through the others; with a range split, Z is then placed on all points, the ridge walk crosses the lateral
    ridges, and the second pass searches the other axes again with Z held (see :func:`calibrate_rig`).
    """
    ends = []
    for name, (path, fine) in paths.items():
        coarse = sparse if any(st.coarse for st in stages) and sparse is not None else fine
        ends.append((name, *local_search(fine, coarse, T_start, path, stages[:1], bound, generator), fine, coarse))
    if len(ends) > 1:
        poses = perturb(T_start, torch.stack([end[1] for end in ends]))
        wide.set_reference(poses)
        with torch.no_grad():
            values = wide.scores(poses, stages[-1].blur_px).mean(1)
        ends = [ends[int(values.argmax())]]
    name, xi, history, fine, coarse = ends[0]
    xi, later = local_search(fine, coarse, T_start, xi, stages[1:], bound, generator)
    T = perturb(T_start, xi[None])[0]
    if split is not None and "tz" not in hold:
        # The split found the rotation and the lateral axes; Z, which only near points see, had half its weight.
        whole = RigObjective(frames, T, max_points=max_points, margin_deg=4.0, seed=seed, mounts=mounts, cues=wide.cues)
        T = forward_on_all_points(whole, T, stages[-1].blur_px)
        if ridge_walk is not None:
            T = walk_ridges(fine, T, stages[-1].blur_px, ridge_walk)
        # Once more: the other axes again on the split with the new Z held, then Z again on all points. The first
        # pass found them with Z where the split left it (a second round: 2.34 -> 2.19 cm, 0.9 s more; not kept).
        if second_pass is not None:
            T = hold_translation(fine, T, T, ["tz"], second_pass, bound, generator)
            T = forward_on_all_points(whole, T, stages[-1].blur_px)
    return _Search(T, name, history + later, fine)


def _without_repeated_scenes(
    frames: Sequence[Frame], mounts: torch.Tensor
) -> tuple[list[Frame], torch.Tensor, list[str]]:
    """Leave out the frames (and mounts) whose image repeats an earlier frame's, with a warning naming them."""
    repeats = repeated_scenes(frames, mounts=mounts)
    names = [frames[i].name or f"frame {i}" for i in repeats]
    if not repeats:
        return list(frames), mounts, names
    warnings.warn(
        f"{len(repeats)} of {len(frames)} frames repeat an earlier frame's scene and are left out (not "
        f"independent samples): {', '.join(names[:5])}" + (" ..." if len(repeats) > 5 else ""),
        stacklevel=3,
    )
    kept = [i for i in range(len(frames)) if i not in repeats]
    return [frames[i] for i in kept], mounts[kept], names


def _held_axes(
    given: Sequence[str],
    translation_reason: str,
    keep_unobservable: bool,
    objective: RigObjective,
    T: torch.Tensor,
    blur_px: float,
    seed: int,
) -> dict[str, str]:
    """Return the translation axes the result keeps at the start, each with the reason (see :func:`calibrate_rig`).

    ``translation_reason``: why all three are kept (``""``: they are not).
    """
    held = dict.fromkeys(given, "held as given")
    if translation_reason:
        held.update({a: translation_reason for a in TRANSLATION_AXES if a not in held})
    elif keep_unobservable and len(held) < 3:
        # An axis the frames cannot see stays where the start put it: the search would only have moved it by noise.
        probe = landscape(objective, T, blur_px=blur_px, pair_steps=0, bootstrap=100, seed=seed)
        held.update(
            {
                a: "not observable"
                for a in TRANSLATION_AXES
                if a not in held and probe.axes[a].verdict.startswith("not observable")
            }
        )
    return held


def _winner_text(best: str, judgement: Judgement, held: Mapping[str, str]) -> str:
    """Say which candidate the search went on from, or why the start stayed (:attr:`RigCalibration.winner`)."""
    accepted, refusal = judgement.accepted, judgement.refusal
    winner = f"{best} -> search" if accepted else "start"
    if judgement.rescued:
        winner += (
            f" ({refusal.replace('the search result gains', 'it gains')}; the depth edges of every frame prefer it)"
        )
    elif refusal:
        winner += f" ({refusal})"
    if judgement.vetoed:
        winner += " (the search result's depth edges fit the image worse than the start's)"
    if judgement.incidence_vetoed:
        winner += " (the surfaces' incidence scores the search result no higher than the start)"
    if judgement.unseen_rotation:
        winner += (
            f" (the frames cannot see the search result's {', '.join(judgement.unseen_rotation)}: a false maximum)"
        )
    if accepted and held:
        reasons: dict[str, list[str]] = {}
        for axis in (a for a in TRANSLATION_AXES if a in held):
            reasons.setdefault(held[axis], []).append(axis)
        winner += " (" + "; ".join(f"{', '.join(axes)} kept at the start: {why}" for why, axes in reasons.items()) + ")"
    return winner


def calibrate_rig(
    frames: Sequence[Frame],
    T_init: torch.Tensor,
    model: Calibrator | None = None,
    candidates: Mapping[str, torch.Tensor] | None = None,
    stages: Sequence[SearchStage] = DEFAULT_STAGES,
    second_pass: SearchStage | None = SECOND_PASS,
    ridge_walk: RidgeWalk | None = RIDGE_WALK,
    restarts: int = 0,
    max_points: int | None = None,
    coarse_points: int = 4000,
    ascent_blurs: Sequence[float] = (8.0, 4.0, 2.0),
    ascent_steps: int = 20,
    ascent_lr: float = 3e-3,
    ascent_reach: tuple[float, float] | None = (3.0, 0.15),
    max_candidates: int = 4,
    grid_candidates: int | None = None,
    max_rot_deg: float = 12.0,
    max_trans_m: float = 0.3,
    keep_unobservable: bool | None = None,
    keep_translation: bool | None = None,
    hold: Sequence[str] = (),
    check: bool = True,
    edge_veto: bool | None = None,
    incidence_veto: bool | None = None,
    unobservable_veto: bool | None = None,
    veto_restarts: int = VETO_RESTARTS,
    edge_rescue: bool | None = None,
    both_sides: bool | None = None,
    consensus_within: tuple[float, float] | None = (1.0, 0.1),
    mounts: torch.Tensor | None = None,
    distinct_scenes: bool = True,
    range_split_m: float | None = RANGE_SPLIT_M,
    cues: Sequence[str] | None = None,
    seed: int = 0,
) -> RigCalibration:
    """Calibrate one rig from frames that share its extrinsic, training-free, with a network's help if given.

    Args:
        frames: frames of one rig: image ``(3, H, W)`` in ``[0, 1]``, points ``(N, 4)`` with intensity (any
            scale), ``K``; their own ``T_cam_lidar`` is ignored. They are taken as independent samples (see
            ``distinct_scenes``).
        T_init: ``(4, 4)`` starting extrinsic (LiDAR -> camera), e.g. a CAD value or the previous calibration.
        model: optional object with ``calibrate(image, points, K, T_init) -> T_cam_lidar`` (a
            :class:`kcalib.CalibDNN` or :class:`kcalib.Cascade`); its estimate on every frame becomes a candidate.
        candidates: more named ``(4, 4)`` candidates.
        stages: the coarse-to-fine schedule.
        second_pass: with 3 or more frames and a range split, once Z is placed on all points, the other five axes are
            searched again on the split with that Z held, at this stage's spread and size, and Z is placed again
            (``None``: Z placed once). Without the ridge walk twice the last stage's population did better (on the 5
            development frames from the paper's range, 24 starts, 48 poses for 12 generations: 0.11 deg / 1.80 cm,
            83 % within 1 deg / 5 cm, against 0.11 deg / 2.34 cm, 79 % with 24 for 8); after the walk, 24 for 8 gave
            0.09 deg / 1.26 cm, 96 % against 0.10 deg / 1.36 cm, 92 % with 48 for 12 (and 1.31 cm, 96 % against
            1.31 cm, 92 % from +-2 deg / +-10 cm), for 384 poses fewer.
        ridge_walk: with 3 or more frames and a range split, once Z is placed, the search crosses the two lateral ridges
            (:data:`~kcalib.refine.local_search.LATERAL_RIDGES`: a vertical shift against pitch, a sideways shift
            against yaw) on 2-D grids of the split, the other axes held (:class:`RidgeWalk`), before the second pass
            (``None``: no walk). A local search that entered a ridge at the wrong place stays there, 4-6 cm off in Y or
            X with the compensating turn; of 4 development misses from the paper's range, the grid took 2 (Y 5.6 and 4.2
            cm) to Y within 1.5 cm, and left the results that were good within about 1 cm. On the 5 development frames,
            24 starts, with the second pass of 48 poses for 12 generations that came before it: from the paper's range
            0.10 deg / 1.36 cm, 92 % within 1 deg / 5 cm, against 0.11 deg / 1.69 cm, 83 % without; from +-2 deg / +-10
            cm 0.11 / 1.31 cm, 92 % against 0.11 / 1.33, 83 %; 578 poses more.
        restarts: extra runs of the local search (every stage, the Z step, the ridge walk and the second pass) from
            the winning candidate, each with its own random draws; the end that scores best on the search's objective
            (the range split when there is one) is kept. A search ends where its draws leave it along the
            objective's flat ridges, and some ends lie in a lower basin. Each restart costs about the search's time
            again: on the 5 development frames from the paper's range, 24 starts, before the ridge walk, 1 gave 0.11
            deg / 1.44 cm, 88 % within 1 deg / 5 cm, against 0.11 deg / 1.80 cm, 83 % with none, in 17.1 s a
            calibration against 10.0 s (a slower machine's).
        max_points: points per frame (a fixed random subset; ``None``: every point that can reach the image).
        coarse_points: points per frame in the coarse stages (a subset makes the candidates' ascent unreliable).
        ascent_blurs, ascent_steps, ascent_lr: every candidate is first improved by Adam gradient ascent
            (``ascent_steps`` per pyramid level, ``ascent_lr`` radians and metres, halved per level), and the
            candidates are ranked by the score they reach at the last level (``ascent_steps=0``: ranked as given).
        ascent_reach: ``(deg, m)``: when the winning candidate's ascent carried it farther than this, the first
            stage of the search also runs from the candidate as given, and the better of the two (scored over all
            frames at the last stage's blur) goes on (the winner then reads ``"... as given -> search"``); ``None``:
            only from the ascended candidate. On the 5 development frames from +-2 deg / +-10 cm over 24 starts,
            the one ascent beyond 3 deg (5.1) had climbed to a false maximum 6.35 deg / 32 cm from the truth.
        max_candidates: how many candidates are ascended: the start, the network median, then the others by their
            score at the first ascent level.
        grid_candidates: how many of the best poses of a rotation grid about the start (:func:`rotation_grid`,
            5 deg apart within ``max_rot_deg``, scored on the coarse points at 4 px) join the candidates, ascended
            beyond ``max_candidates``. ``None`` (default): 3 when the cameras look around
            (:func:`cameras_look_around`), else 0. On 5 simulated 4-camera rigs looking every way, from the paper's
            range without a network, 95% of 40 runs ended within 1 deg / 5 cm with it against 42% without (scored at
            8 px 80%, at 2 px 90%).
        max_rot_deg, max_trans_m: the search stays within this of ``T_init`` along each axis (the start's
            uncertainty; the paper's range is 10 deg / 0.25 m). A start known better deserves a smaller reach: it
            keeps the search off false maxima farther out (single development frames from +-2 deg / +-10 cm:
            rotation 0.61 deg, never worse 90 % with 4 deg / 0.2 m, against 0.68 deg, 88 % with the default; the 5
            frames together the same). The rotation grid needs a reach of 5 deg or more.
        keep_unobservable: translation axes the check around the result finds not observable keep the start's
            value, and the rotation is searched again with them held; ``None`` (default): only with fewer than 3
            frames, where the acceptance test has no independent frames to go by (on 5 KITTI frames the search's
            forward translation beat the start's on average although its bootstrap spread was 8 cm). By default
            ``keep_translation`` holds all three there; this applies when it is ``False``.
        keep_translation: the translation keeps the start's value on every axis, and the rotation is searched again with
            it held; ``None`` (default): only with fewer than 3 frames, or without the reflectance (``cues``). On single
            development frames from +-2 deg / +-10 cm every run whose translation ended farther from the truth than the
            start had moved it (e.g. Z 0.5 -> 12 cm), and one or two frames' translation gained nothing on average
            (three development pairs from +-2 deg / +-10 cm: 4.09-5.74 cm against 4.64 at the start, never worse in
            62-88% of runs; held, 100%). Takes precedence over ``keep_unobservable``.
        hold: translation axes (``"tx"``, ``"ty"``, ``"tz"``, camera frame) to keep at ``T_init``'s value whatever
            the frames say, e.g. a lever arm measured on the rig; the other axes are searched with them held.
            Forward (``"tz"``) is the axis to hold when it is known: a single KITTI frame's optimum along it
            scatters by about +-14 cm, and 5 frames leave it about +-6 cm off.
        check: run the health check (:func:`kcalib.refine.landscape`) around the result.
        edge_veto: keep the start when the search result, although NMI prefers it, fits the image edges worse than
            the start by :func:`kcalib.refine.edge_alignment`; ``None`` (default): only with fewer than 3 frames,
            where NMI's false maxima can outscore the truth (with 5 development frames from the paper's range NMI
            was right and the veto refused a good result in 1 of 8 runs: 0.13 -> 0.35 deg).
        incidence_veto: keep the start when the surfaces' incidence (``RigObjective(cues=("incidence",))``, the
            scans' shape alone) scores the search result no higher than the start, over the acceptance test's point
            subsets, after the other tests passed it; ``None`` (default): only with fewer than 3 frames. A false
            maximum of the reflectance is seldom one of the incidence: single frames from +-2 deg / +-10 cm were
            never worse in 92 % of 40 runs on the 5 development frames (88 % without; rotation 0.61 against 0.68
            deg), from the paper's range with the network in 90 % (80 %); on the report frames 100 % on 000114 /
            000007 (100 %; rotation 0.57 against 0.50 deg: it refused some good results too) and 000000 (unchanged),
            96 % on the nuScenes cameras (92 %). About 0.5 s more per calibration (the surfaces' normals).
        unobservable_veto: keep the start when the health check around the search result (the sweeps of
            :func:`~kcalib.refine.health_check` along the rotation axes, whose verdicts the final check repeats)
            finds one of its rotation axes not observable, after the other tests passed it; ``None`` (default): with 3
            or more frames and the reflectance. The frames agree about the rotation at a right extrinsic; at a false
            maximum that one frame carries they do not. On the 5 development frames from the paper's range without a
            network, all 22 of 24 results that ended more than 1 deg / 5 cm off (5-17 deg) had one to three rotation
            axes not observable and the 2 good ones none; of 96 results of the development frames, RIG7 and the nuScenes
            rig (from the paper's range with the network, or from +-2 deg / +-10 cm) none within 1 deg / 5 cm had
            one. About 0.5 s per calibration.
        veto_restarts: when that veto refuses the search result, or any test refuses a result that lies beyond
            ``consensus_within`` of the start (a far move that does not pay: a false maximum too, where a search
            from a right start moves less), the :data:`RESTART_POSES` poses of the rotation
            grid about the start (5 deg apart within ``max_rot_deg``, the start's translation) that their worst frame
            scores best are ascended together as the candidates are; their ends are looked at best score first
            (:data:`RESTART_ENDS_CHECKED` of them), and the search runs again from each end around which the
            rotation sweeps find every rotation axis observable, up to this many times, until a result passes every
            test (the winner then reads ``"restart k: rotation grid j (worst frame) -> search"``); ``0``: the start
            is kept. Ranked by the frames' mean, the grid puts first the poses one frame's false maximum carries,
            15-20 deg off; by the worst frame the poses every frame scores well, but as given their scores say little
            (the truth's neighbours ranked 1st-38th of 40 on the development frames). Ascended, an end in the truth's
            basin scores best or nearly (within the 10 best ends for 22 of 24 starts), and the false maxima's ends
            have rotation axes the frames cannot see: of 24 development starts the first end whose rotation they see
            was within 1.5 deg of the truth in 21, and no such end was found in the other 3. On those 24 starts
            0.39 deg / 2.32 cm, 88 % within 1 deg / 5 cm, never worse 100 %, 28.6 s a calibration (batches of 8 in
            grid order: 50 %; no restarts: 8 %). Needs ``max_rot_deg >= 5`` and the rotation veto (3 or more
            frames). Costs the ascent of 40 poses (10-20 s on 5 KITTI frames), a rotation sweep per end looked at
            (0.4 s) and a search per restart, spent only where the first result was refused.
        edge_rescue: with 3 or more frames, a search result at least ``consensus_within`` away from the start (any
            result when that is ``None``) whose mean gain over the frames is positive but under the standard-error
            bar still replaces the start when the depth edges of every frame prefer it
            (:func:`kcalib.refine.acceptance.edge_alignments`). The frames' gains then disagree because some of
            them have a false maximum near the start, and the edges, an independent cue, tell which frames are
            right. ``None`` (default): on with 3 or more frames. On the 5 development frames from the paper's
            range one start of 24, 10.1 deg / 18.4 cm off, was kept so, against a result 0.16 deg / 1.8 cm off that
            3 frames preferred by 7-16e-3 and 2 (000001, 000005) rejected by 5-10e-3; the edges of all five
            preferred it (0.14 against 0.07 on 000001).
        both_sides: keep the start unless the search result also scores above it on the left and on the right half
            of the images (means over frames): the halves share no structure, and a false maximum of one frame aligns
            one side at the other's expense; ``None`` (default): only with fewer than 3 frames (on single development
            frames from +-2 deg / +-10 cm it refused two of the three 6-8 deg results and no improvement; with 5
            frames it changed nothing).
        consensus_within: ``(deg, m)``: with 3 or more frames, a result that lies within this angle and translation
            of the start also needs most frames and most halves of their images (left and right, which share no
            structure) to prefer it: one-sided sign tests at 5% (:func:`kcalib.refine.acceptance.most_frames_gain`:
            every frame up to 7, then 7 of 8, 9 of 10, ...; every half of 3 frames, 9 of 10 halves of 5 frames, 11
            of 14 of 7); ``None``: the mean gain alone decides. A move that small is the size of the objective's
            own scatter. Started at the truth, the 5 development frames moved 0.21 deg / 4.6 cm without it (4 of 5
            frames gaining), and with the network's candidates 0.16 deg / 2.68 cm (Z 6.4) that every frame but only
            7 of 10 halves preferred; they stay at it now. From +-2 deg / +-10 cm and from the paper's range nothing
            changed; from +-0.5 deg / +-5 cm it kept the start in 6 of 16 runs (0.16 deg / 2.91 cm, never worse 62%,
            against 0.14 deg / 2.88 cm and 44% without it).
        mounts: ``(F, 4, 4)`` for the cameras of one rig around one LiDAR (:func:`kcalib.refine.camera_rig`):
            frame ``i`` is seen through ``mounts[i] @ T``, and ``T_init`` and the result are the reference camera's
            extrinsic; ``None``: frames of one camera.
        distinct_scenes: leave out, with a warning, every frame whose image nearly repeats an earlier frame's of the
            same camera (:func:`kcalib.data.repeated_scenes`: the rig stood still, or a frame was given twice). The
            acceptance test and the check take the frames as independent samples; two copies of one nuScenes
            keyframe made the check report spreads of +-0.00.
        range_split_m: with 3 or more frames, the local search scores each frame's points nearer and farther than
            this range (m) with a histogram each and averages the two NMIs (:class:`RigObjective`
            ``range_split_m``), then Z alone is placed on all points as one (the best of a 1-cm grid within
            +-10 cm, unless held), and once more the other axes on the split with that Z held and Z on all points;
            the candidates' ascent and the acceptance test score all points as one. The many near points otherwise
            rule the score, and they cannot tell a sideways shift from a turn: the results lay
            along the tx-yaw and ty-pitch ridges. The split alone took X and Y off them but cost Z, which only near
            points see; Z placed afterwards on all points gets it back (see ``docs/experiments.md``, "Near and far
            points weighed alike"). ``None``: one histogram, no Z step. One or two frames never split (their far
            points' rotation is noisier).
        cues: what of the points the objective matches with the grey level (:class:`RigObjective`'s ``cues``);
            ``None`` (default): :func:`~kcalib.refine.rig_objective.cues_for` the frames: their reflectance, or,
            when a scan has no intensity, their surfaces' incidence, with a warning. Without the reflectance the
            translation keeps the start's value (``keep_translation``), and the incidence veto is not asked. Scans
            stripped of their intensity, the 5 development frames from +-2 deg / +-10 cm: rotation 0.11 deg (0.72 at
            the start; 0.09 with the intensity), never worse 100 %; each frame alone 0.69 deg, never worse 88 %;
            with the translation searched it ended 9.0 cm off (4.6 at the start).
        seed: seed of the search and the point subsets.

    Returns:
        :class:`RigCalibration`: the extrinsic, which candidate won, whether it beat the start, and the check.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4, generator=g) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2, -1, 5, 0])
        >>> frame = Frame(torch.rand(3, 64, 128, generator=g), pts, K, torch.eye(4))
        >>> quick = (SearchStage(2.0, 1.0, 0.05, generations=2, population=8, coarse=True),)
        >>> result = calibrate_rig([frame], torch.eye(4), stages=quick, check=False)
        >>> result.T_cam_lidar.shape, result.winner.startswith("start")  # no network: the start, searched or kept
        (torch.Size([4, 4]), True)
    """
    if len(frames) == 0:
        raise ValueError("frames is empty")
    check_transform(T_init, "T_init")
    if T_init.shape != (4, 4):
        raise ValueError(f"T_init must be one (4, 4) transform, got {tuple(T_init.shape)}")
    if len(stages) == 0:
        raise ValueError("stages is empty")
    if model is not None and not isinstance(model, Calibrator):
        raise TypeError(f"model must have a calibrate() method or be None, got {type(model).__name__}")
    unknown = [a for a in hold if a not in TRANSLATION_AXES]
    if unknown or isinstance(hold, str):
        raise ValueError(f"hold must be a sequence of translation axes {TRANSLATION_AXES}, got {hold!r}")
    mounts = rig_mounts(mounts, len(frames))
    repeated_names: list[str] = []
    if distinct_scenes:
        frames, mounts, repeated_names = _without_repeated_scenes(frames, mounts)
    implausible = warn_if_implausible(frames, T_init, mounts, "T_init")
    cues = cues_for(frames) if cues is None else tuple(cues)
    if grid_candidates is None:
        grid_candidates = 3 if cameras_look_around(mounts) else 0
    if grid_candidates < 0:
        raise ValueError(f"grid_candidates must be >= 0, got {grid_candidates}")
    if ascent_reach is not None and (len(ascent_reach) != 2 or min(ascent_reach) < 0):
        raise ValueError(f"ascent_reach must be None or (deg, m), both >= 0, got {ascent_reach!r}")
    if restarts < 0 or veto_restarts < 0:
        raise ValueError(f"restarts and veto_restarts must be >= 0, got {restarts} and {veto_restarts}")
    if not (max_rot_deg > 0 and max_trans_m > 0):
        raise ValueError(f"max_rot_deg and max_trans_m must be positive, got {max_rot_deg} and {max_trans_m}")
    if consensus_within is not None and (len(consensus_within) != 2 or min(consensus_within) <= 0):
        raise ValueError(f"consensus_within must be None or (deg, m), both > 0, got {consensus_within!r}")
    start_time = time.perf_counter()
    generator = torch.Generator().manual_seed(seed)
    T_start = T_init.detach().float()
    bound = torch.tensor([max_trans_m] * 3 + [math.radians(max_rot_deg)] * 3, dtype=torch.float64)

    pool = _candidate_pool(frames, T_start, model, candidates, mounts)
    sparse = None
    if grid_candidates or any(st.coarse for st in stages):
        sparse = RigObjective(frames, T_start, max_points=coarse_points, seed=seed, mounts=mounts, cues=cues)
    grid_step = 5.0
    grid: dict[str, torch.Tensor] = {}
    if sparse is not None and grid_candidates and max_rot_deg >= grid_step:
        extent = grid_step * (max_rot_deg // grid_step)
        grid = rotation_grid(sparse, T_start, grid_candidates, step_deg=grid_step, extent_deg=extent)
        pool.update(grid)
    wide = RigObjective(frames, T_start, max_points=max_points, seed=seed, mounts=mounts, cues=cues)
    split = range_split_for(len(frames), range_split_m)

    # The local search stays within a few degrees of its start: only points that can reach the image from there.
    # Built once for all restarts (each search sets the references it scores from).
    def near(T: torch.Tensor) -> RigObjective:
        """Build the objective of the points that can reach the image within a few degrees of ``T``."""
        return RigObjective(
            frames, T, max_points=max_points, margin_deg=4.0, seed=seed, mounts=mounts, range_split_m=split, cues=cues
        )

    few = len(frames) < 3  # the acceptance test then has no independent frames to go by
    shape_only = "reflectance" not in cues  # the incidence places the rotation, not the translation
    if keep_translation is None or keep_translation:
        reason = (
            "fewer than 3 frames" if few else "no intensity, and the incidence does not place it" if shape_only else ""
        )
        translation_reason = (reason or "asked") if keep_translation else reason
    else:
        translation_reason = ""
    keep_unobservable = few if keep_unobservable is None else keep_unobservable
    edge_veto = few if edge_veto is None else edge_veto
    incidence_veto = few and "incidence" not in cues if incidence_veto is None else incidence_veto
    edge_rescue = not few if edge_rescue is None else edge_rescue
    both_sides = few if both_sides is None else both_sides
    if unobservable_veto is None:
        unobservable_veto = not few and not shape_only
    last_blur = stages[-1].blur_px
    # With 1-2 frames, disjoint point subsets are the samples. Independent frames: a gain above 1 standard error
    # (on the 5 development frames from the paper's range, 2 kept a 10-degree start in 2 of 8 runs, 1.36 deg / 5.03
    # cm; 1 kept none, 0.13 deg / 2.58 cm, and changed nothing from +-2 deg / +-10 cm or at the truth). Point folds
    # of one image share its structure, so their spread understates the noise: a stricter bar (4; on single
    # development frames it halved the moves away from the truth).
    # Judged on the points around the start (wide margin), so the start is not scored on the winner's point set.
    accepts = NeverWorse(
        wide,
        T_start,
        last_blur,
        folds=8 // len(frames) if few else 1,
        errors=4.0 if few else 1.0,
        both_sides=both_sides,
        consensus_within=None if few else consensus_within,
    )
    # The axes the result keeps at the start, each with the reason. Only the result with them held can be
    # returned, so only that one is tested (testing the 6-D result first kept the start whenever its discarded
    # translation moves did not pay).
    given = [a for a in TRANSLATION_AXES if a in hold]
    by_incidence = None
    if incidence_veto:
        by_incidence = RigObjective(
            frames, T_start, max_points=max_points, seed=seed, mounts=mounts, cues=("incidence",)
        )

    def unseen_rotation(T_result: torch.Tensor) -> list[str]:
        """Return the rotation axes the final check would find not observable around ``T_result``."""
        return health_check(
            frames,
            T_result,
            mounts,
            blur_px=last_blur,
            range_split_m=range_split_m,
            seed=seed,
            plausibility=False,
            cues=cues,
            pair_steps=0,
            axes=ROTATION_AXES,
        ).unseen_rotation

    def attempt(screening: _Screening, k: int, name: str) -> _Attempt:
        """Search from the ``k``-th candidate of ``screening`` (called ``name``), hold what is held, and judge."""
        best_name, xi, xi_given = name, screening.ascended[k], screening.given[k]
        # An ascent that went far may have climbed a false maximum that its candidate as given would not reach.
        starts = {best_name: xi}
        if ascent_reach is not None and _moved_beyond(xi, xi_given, *ascent_reach):
            starts[best_name + " as given"] = xi_given
        paths = {name: (path, near(perturb(T_start, path[None])[0])) for name, path in starts.items()}
        searches = [
            _search_paths(
                frames,
                mounts,
                T_start,
                paths,
                wide,
                sparse,
                stages,
                second_pass,
                ridge_walk,
                hold,
                split,
                bound,
                generator,
                max_points,
                seed,
            )
            for _ in range(1 + restarts)
        ]
        if len(searches) > 1:
            # Each search ends where its draws left it along the objective's flat ridges, some in a lower basin: keep
            # the best by the objective the search maximised, seen from one point set.
            ends = torch.stack([found.T for found in searches])
            referee = near(ends[0])
            referee.set_reference(ends)
            with torch.no_grad():
                values = referee.scores(ends, stages[-1].blur_px).mean(1)
            searches = [searches[int(values.argmax())]]
        T, best_name, history, fine = searches[0].T, searches[0].name, searches[0].history, searches[0].fine
        held = _held_axes(given, translation_reason, keep_unobservable, fine, T, last_blur, seed)
        frozen = [a for a in TRANSLATION_AXES if a in held]
        if frozen:
            T = hold_translation(fine, T, T_start, frozen, stages[-1], bound, generator)
        T = within_reach(T, T_start, bound, frozen)  # the later steps search about the pose they are given
        wide.set_reference(T)  # both poses are scored with the occlusion seen from the result
        with torch.no_grad():
            new_scores = wide.scores(T, last_blur)
            old_scores = wide.scores(T_start, last_blur)
        if by_incidence is not None:
            by_incidence.set_reference(T)
        judgement = judge(
            accepts,
            T,
            frames,
            mounts,
            edge_veto,
            edge_rescue,
            consensus_within,
            by_incidence,
            unseen_rotation if unobservable_veto else None,
        )
        return _Attempt(T, best_name, history, held, frozen, new_scores, old_scores, judgement)

    screening = _screen_candidates(
        wide, T_start, pool, bound, ascent_blurs, ascent_steps, ascent_lr, max_candidates, always=list(grid)
    )
    first = attempt(screening, 0, screening.names[0])
    tried, attempts, rankings = first, [first], [screening.ranking]
    restart_poses = 0
    refused_far = not first.judgement.accepted and (
        bool(first.judgement.unseen_rotation)
        or (
            consensus_within is not None
            and _moved_beyond(
                correction_between(T_start, first.T), torch.zeros(6, dtype=torch.float64), *consensus_within
            )
        )
    )
    if refused_far and unobservable_veto and veto_restarts and max_rot_deg >= grid_step:
        # A false maximum: the start is farther off than the search reaches from it. Ascend the poses of a rotation
        # grid about the start that every frame scores well, all together, and search from the best ends whose
        # rotation the frames see (at a false maximum they do not, at the truth's basin they do), until one passes.
        if sparse is None:
            sparse = RigObjective(frames, T_start, max_points=coarse_points, seed=seed, mounts=mounts, cues=cues)
        extent = grid_step * (max_rot_deg // grid_step)
        ranked = {
            f"{name} (worst frame)": pose
            for name, pose in rotation_grid(
                sparse, T_start, RESTART_POSES, step_deg=grid_step, extent_deg=extent, by="worst"
            ).items()
        }
        restart_poses = len(ranked)
        grid_screening = _screen_candidates(
            wide, T_start, ranked, bound, ascent_blurs, ascent_steps, ascent_lr, 0, always=list(ranked)
        )
        for k, name in enumerate(grid_screening.names[:RESTART_ENDS_CHECKED]):
            if len(attempts) > veto_restarts:
                break
            if unseen_rotation(perturb(T_start, grid_screening.ascended[k][None])[0]):
                continue
            again = attempt(grid_screening, k, f"restart {len(attempts)}: {name}")
            attempts.append(again)
            if again.judgement.accepted:
                tried = again
                break
        rankings.append(grid_screening.ranking)
    T, best_name, history, held, frozen = tried.T, tried.name, tried.history, tried.held, tried.frozen
    new_scores, old_scores, judgement = tried.new_scores, tried.old_scores, tried.judgement
    restarts_run = len(attempts) - 1
    every = {name: value for ranking in rankings for name, value in ranking.items()}
    ranking = dict(sorted(every.items(), key=lambda item: -item[1]))
    accepted = judgement.accepted
    result_T = T if accepted else T_start
    reached = correction_between(T_start, T).abs() >= 0.98 * bound  # float rounding of a clamped axis
    at_edge = [axis for axis, edge in zip(AXES, reached.tolist(), strict=True) if edge and axis not in frozen]
    winner = _winner_text(best_name, judgement, held)
    if restart_poses and not accepted:
        grid_poses = f"the {restart_poses} rotation-grid poses that every frame scores well"
        if restarts_run:
            plural = "s" * (restarts_run > 1)
            winner += f" (and {restarts_run} restart{plural} from {grid_poses} found no result the tests pass)"
        else:
            winner += f" (and none of {grid_poses} climbed to a pose whose rotation the frames see)"
    seconds = time.perf_counter() - start_time
    # The check `kcalib check` would make of the result, on the points its sweeps can bring into view.
    health = None
    if check:
        health = health_check(
            frames,
            result_T,
            mounts,
            blur_px=last_blur,
            range_split_m=range_split_m,
            seed=seed,
            plausibility=not implausible,
            cues=cues,  # said once, of the start
        )
    score = float((new_scores if accepted else old_scores).mean())
    gains = {
        (f.name or f"frame {i}"): float(g) for i, (f, g) in enumerate(zip(frames, new_scores - old_scores, strict=True))
    }
    return RigCalibration(
        result_T.to(T_init.dtype),
        score,
        float(old_scores.mean()),
        ranking,
        winner,
        accepted,
        seconds,
        health,
        history,
        frozen if accepted else [],
        judgement.edge_scores,
        gains,
        T_start.to(T_init.dtype),
        repeated_names,
        given,
        T.to(T_init.dtype),
        judgement.rescued,
        at_edge,
        judgement.incidence_gain,
        cues,
        list(judgement.unseen_rotation),
        restarts_run,
        restart_poses,
    )

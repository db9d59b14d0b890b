"""Measure refinement on frames that share one calibration: fixed random miscalibrations, multi- and single-frame."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch

from kcalib.data.frame import Frame
from kcalib.eval.metrics import concat_errors, rate_interval, summarize_errors
from kcalib.geometry import PoseErrors, pose_errors, random_miscalibration
from kcalib.refine.local_search import DEFAULT_STAGES, TRANSLATION_AXES
from kcalib.refine.objectives import prepare_frame
from kcalib.refine.refine import refine, score_frames
from kcalib.refine.rig_objective import RigObjective, cues_for
from kcalib.refine.search import RigCalibration, calibrate_rig

MISS_CAUSES = ("objective", "search", "start kept")
"""Why a multi-frame run missed (see :func:`miss_cause`)."""
SUCCESS_DEG, SUCCESS_M = 1.0, 0.05  # a run within both is a success (the table's ``success_1deg_5cm``)


def group_by_calibration(frames: Sequence[Frame], atol: float = 1e-4) -> list[list[Frame]]:
    """Group frames whose ``T_cam_lidar`` and ``K`` agree within ``atol`` (one group per rig / recording day)."""
    groups: list[list[Frame]] = []
    for frame in frames:
        for group in groups:
            ref = group[0]
            if torch.allclose(ref.T_cam_lidar, frame.T_cam_lidar, atol=atol) and torch.allclose(
                ref.K, frame.K, atol=atol
            ):
                group.append(frame)
                break
        else:
            groups.append([frame])
    return groups


@dataclass
class RefineReport:
    """Summaries (see :func:`kcalib.eval.summarize_errors`) of the input, the optional network, and refinements.

    ``runs`` holds one record per multi-frame run of :func:`evaluate_rig`: start and result errors, the winner,
    the scores of the result and of the truth, why a miss happened, each frame's gain of the search result over the
    start (:attr:`kcalib.refine.RigCalibration.frame_gains`), and the result's ``T_cam_lidar``; it is empty
    for :func:`evaluate_refinement`.
    """

    summary: dict
    seconds_per_refinement: float
    samples: int
    runs: list[dict] = field(default_factory=list)


def miss_cause(result: RigCalibration, result_score: float, truth_score: float) -> str:
    """Whose fault a run that missed the truth is, from the rig score at the result and at the truth.

    Args:
        result: the run's :func:`kcalib.refine.calibrate_rig` result.
        result_score, truth_score: the mean score over the frames at the result and at the truth, on one point set
            and at one blur.

    Returns:
        ``"objective"`` when the result scores at least as high as the truth (no search could have done better on
        this score), ``"search"`` when the truth scores higher and the search result was kept, ``"start kept"`` when
        the truth scores higher and the acceptance test returned the start.

    Example:
        >>> import torch
        >>> run = RigCalibration(torch.eye(4), 1.02, 1.01, {}, "start -> search", True, 1.0)
        >>> miss_cause(run, 1.020, 1.018), miss_cause(run, 1.018, 1.020)
        ('objective', 'search')
    """
    if result_score >= truth_score:
        return "objective"
    return "search" if result.accepted else "start kept"


def _scores_at(
    frames: Sequence[Frame], poses: torch.Tensor, mounts: torch.Tensor | None, blur_px: float, cues: Sequence[str]
) -> list:
    """Mean rig score over the frames at each of ``poses`` ``(P, 4, 4)``, the first pose's point set for all.

    All points as one, as the acceptance test scores them (the local search may split them by range), by ``cues``.
    """
    objective = RigObjective(frames, poses[0], mounts=mounts, cues=cues)
    objective.set_reference(poses)
    with torch.no_grad():
        return objective.scores(poses, blur_px).mean(-1).tolist()


def evaluate_refinement(
    frames: Sequence[Frame],
    samples: int = 10,
    max_rot_deg: float = 2.0,
    max_trans_m: float = 0.1,
    seed: int = 0,
    single_frame: bool = True,
    initializer: Callable[[Frame, torch.Tensor], torch.Tensor] | None = None,
    **refine_kwargs: object,
) -> RefineReport:
    """Refine fixed miscalibrations of one calibration group and summarise the errors.

    Each of ``samples`` perturbations is refined with all frames together and (optionally) with each frame alone.

    Args:
        frames: frames sharing one ``T_cam_lidar`` (the ground truth of the measurement).
        samples: number of perturbations ``T_rand`` (drawn from ``seed``, as the paper draws them).
        max_rot_deg, max_trans_m: their range.
        seed: seed of the perturbations.
        single_frame: also refine on each frame alone.
        initializer: optional ``(frame, T_init) -> T`` run first on every frame (e.g. a CalibDNN's ``calibrate``);
            the multi-frame refinement starts from the per-frame estimate with the best objective.
        refine_kwargs: passed to :func:`kcalib.refine.refine`.
    """
    T_gt = frames[0].T_cam_lidar
    prepared = [prepare_frame(f) for f in frames]  # image edges and LiDAR features once, not per refinement
    T_rand = random_miscalibration(samples, max_rot_deg, max_trans_m, torch.Generator().manual_seed(seed))
    rows: dict[str, list] = {"initial": [], "multi_frame": []}
    if initializer is not None:
        rows["network"] = []
    if single_frame:
        rows["single_frame"] = []
    seconds, runs = 0.0, 0
    for i in range(samples):
        T_init = T_rand[i] @ T_gt
        rows["initial"].append(pose_errors(T_init[None], T_gt[None]))
        start = T_init
        if initializer is not None:
            estimates = [initializer(p.frame, T_init) for p in prepared]
            rows["network"].append(pose_errors(torch.stack(estimates), T_gt.expand(len(frames), 4, 4)))
            objective = str(refine_kwargs.get("objective", "nmi"))
            start = max(estimates, key=lambda T: score_frames(prepared, T, objective))
        result = refine(prepared, start, **refine_kwargs)
        seconds, runs = seconds + result.seconds, runs + 1
        rows["multi_frame"].append(pose_errors(result.T_cam_lidar[None], T_gt[None]))
        if single_frame:
            singles = [refine([p], start, **refine_kwargs).T_cam_lidar for p in prepared]
            rows["single_frame"].append(pose_errors(torch.stack(singles), T_gt.expand(len(frames), 4, 4)))
    summary = {key: summarize_errors(concat_errors(value)) for key, value in rows.items()}
    return RefineReport(summary, seconds / max(runs, 1), samples)


def winner_kind(winner: str) -> str:
    """Return the winner of :func:`kcalib.refine.calibrate_rig` without the frame a network estimate came from.

    Counted together: the per-frame network candidates, whichever frame's estimate won; the small moves that too
    few frames (or frame halves) preferred, whatever their size; the gains below the acceptance bar, whatever their
    size, kept or rescued by the depth edges.

    Example:
        >>> winner_kind("network on training/000004 -> search")
        'network on a frame -> search'
        >>> winner_kind("network on training/000004 as given -> search")  # its ascent lost the race
        'network on a frame as given -> search'
        >>> winner_kind("rotation grid 0 -> search")
        'rotation grid 0 -> search'
        >>> winner_kind("start (a move of 0.21 deg / 4.6 cm that only 4 of 5 frames prefer)")
        'start (a small move that too few frames prefer)'
        >>> winner_kind("start (a move of 0.31 deg / 6.5 cm that only 7 of 10 frame halves prefer)")
        'start (a small move that too few frame halves prefer)'
        >>> winner_kind("start (the search result gains +2.5e-04 on average over 8 point subsets of 2 frames: under "
        ...             "4 standard errors, 2.0e-03)")
        'start (a gain below the bar)'
        >>> winner_kind("start (the frames cannot see the search result's rx, rz: a false maximum)")
        'start (the frames cannot see the rotation: a false maximum)'
        >>> winner_kind("network median -> search (it gains +4.1e-03 on average over 5 frames: under 1 standard error, "
        ...             "5.0e-03; the depth edges of every frame prefer it)")
        'network median -> search (a gain below the bar; the depth edges of every frame prefer it)'
        >>> winner_kind("restart 2: rotation grid 11 (worst frame) -> search")  # after a false maximum, any restart
        'restart: a rotation grid pose -> search'
        >>> winner_kind("start (...) (and 2 restarts from the 40 rotation-grid poses that ...)")
        'start (...) (and the restarts from the rotation-grid poses that ...)'
        >>> winner_kind("start (...) (and none of the 40 rotation-grid poses that ...)")
        'start (...) (and none of the rotation-grid poses that ...)'
    """
    winner = re.sub(
        r"a move of [\d.]+ deg / [\d.]+ cm that only \d+ of \d+ (frames|frame halves) prefer",
        r"a small move that too few \1 prefer",
        winner,
    )
    winner = re.sub(r"the search result gains [^)]*", "a gain below the bar", winner)
    winner = re.sub(r"cannot see the search result's [^:]*:", "cannot see the rotation:", winner)
    winner = re.sub(r"it gains [^;]*;", "a gain below the bar;", winner)
    winner = re.sub(r"restart \d+: rotation grid \d+ \(worst frame\)", "restart: a rotation grid pose", winner)
    winner = re.sub(r"and \d+ restarts? from the \d+", "and the restarts from the", winner)
    winner = re.sub(r"none of the \d+ rotation-grid", "none of the rotation-grid", winner)
    winner = re.sub(r"(the search result scores below the start): [^)]*", r"\1", winner)
    if not winner.startswith("network on "):
        return winner
    name, arrow, rest = winner.partition(" -> ")
    as_given = " as given" if name.endswith(" as given") else ""
    return "network on a frame" + as_given + (arrow + rest if arrow else "")


def evaluate_rig(
    frames: Sequence[Frame],
    samples: int = 10,
    max_rot_deg: float = 10.0,
    max_trans_m: float = 0.25,
    seed: int = 0,
    single_frame: bool = True,
    model: object | None = None,
    mounts: torch.Tensor | None = None,
    hold: Sequence[str] = (),
    reach: tuple[float, float] | None = None,
    **search_kwargs: object,
) -> RefineReport:
    """Measure :func:`kcalib.refine.calibrate_rig` on fixed miscalibrations of one calibration group.

    Each of ``samples`` perturbations (drawn from ``seed`` as the paper draws them) is calibrated with all frames
    together and, optionally, with each frame alone. Besides the error summaries, ``summary[key]["never_worse"]``
    is the fraction of runs whose result is no farther from the truth than the start in both rotation angle and
    translation norm, ``summary[key]["start_kept"]`` counts the runs whose search result was refused and
    ``summary[key]["refused_never_worse"]`` those of them whose refused result was never worse (what the acceptance
    test cost), ``summary["winners"]`` counts which candidate each multi-frame run kept, and
    ``summary["misses"]`` counts the multi-frame runs outside 1 deg / 5 cm by cause (:func:`miss_cause`, scored at
    the search's finest blur); ``report.runs`` has every multi-frame run, and with ``single_frame`` each frame's
    result alone from the same start (``"single_frame"``: its error, winner and whether it is never worse). Each
    run's ``"searched"`` is the error of the search's result, whether it replaced the start or not: what the
    acceptance test refused. ``success_interval`` and ``never_worse_interval`` are the 95% Wilson intervals of the
    two rates (:func:`kcalib.eval.metrics.rate_interval`): 8 runs tell a rate only to about +-30 points.

    Args:
        frames: frames sharing one ``T_cam_lidar`` (the ground truth of the measurement).
        samples: number of perturbations.
        max_rot_deg, max_trans_m: their range per axis.
        seed: seed of the perturbations.
        single_frame: also calibrate on each frame alone.
        model: optional network whose per-frame estimates become candidates.
        mounts: ``(F, 4, 4)`` when the frames are cameras of one rig around one LiDAR
            (:func:`kcalib.refine.camera_rig`); the truth and the errors are then the reference camera's, and a single
            camera's result is mapped to the reference camera through its mount.
        hold: translation axes taken as known (a lever arm measured on the rig): every start has the truth's
            value along them, and :func:`kcalib.refine.calibrate_rig` holds them there.
        reach: ``(deg, m)``: how far from its start each calibration may search along each axis
            (:func:`kcalib.refine.calibrate_rig`'s ``max_rot_deg``, ``max_trans_m``); ``None``: its defaults, whatever
            the perturbations' range.
        search_kwargs: passed to :func:`kcalib.refine.calibrate_rig`.
    """
    if reach is not None:
        if len(reach) != 2:
            raise ValueError(f"reach must be (deg, m), got {reach!r}")
        search_kwargs = {**search_kwargs, "max_rot_deg": reach[0], "max_trans_m": reach[1]}
    T_gt = frames[0].T_cam_lidar if mounts is None else torch.linalg.inv(mounts[0]) @ frames[0].T_cam_lidar
    T_rand = random_miscalibration(samples, max_rot_deg, max_trans_m, torch.Generator().manual_seed(seed))
    if "cues" not in search_kwargs:
        search_kwargs = {**search_kwargs, "cues": cues_for(frames)}  # decided (and warned of) once
    rows: dict[str, list] = {"initial": [], "multi_frame": []}
    if single_frame:
        rows["single_frame"] = []
    never_worse: dict[str, list[torch.Tensor]] = {"multi_frame": [], "single_frame": []}
    start_kept = {"multi_frame": 0, "single_frame": 0}
    refused_never_worse = {"multi_frame": 0, "single_frame": 0}
    winners: dict[str, int] = {}
    misses = dict.fromkeys(MISS_CAUSES, 0)
    records: list[dict] = []
    blur_px = search_kwargs.get("stages", DEFAULT_STAGES)[-1].blur_px  # type: ignore[index]
    seconds = 0.0
    for i in range(samples):
        T_init = T_rand[i] @ T_gt
        for axis in hold:
            index = TRANSLATION_AXES.index(axis)
            T_init[index, 3] = T_gt[index, 3]
        start = pose_errors(T_init[None], T_gt[None])
        rows["initial"].append(start)
        result = calibrate_rig(
            frames, T_init, model=model, check=False, mounts=mounts, hold=hold, seed=seed + i, **search_kwargs
        )
        seconds += result.seconds
        winner = winner_kind(result.winner)
        winners[winner] = winners.get(winner, 0) + 1
        end = pose_errors(result.T_cam_lidar[None], T_gt[None])
        poses = torch.stack([T_gt, result.T_cam_lidar])
        truth_score, result_score = _scores_at(frames, poses, mounts, blur_px, search_kwargs["cues"])
        missed = not (float(end.angle) <= SUCCESS_DEG and float(end.translation) <= SUCCESS_M)
        cause = miss_cause(result, result_score, truth_score) if missed else None
        if cause is not None:
            misses[cause] += 1
        records.append(
            {
                "seed": seed + i,
                "start": _error_record(start),
                "result": _error_record(end),
                "searched": _searched_record(result, T_gt),
                "winner": result.winner,
                "at_reach_edge": result.at_reach_edge,
                "veto_restarts": result.veto_restarts,
                "frame_gains": result.frame_gains,
                "T_cam_lidar": result.T_cam_lidar.tolist(),
                "result_score": result_score,
                "truth_score": truth_score,
                "miss": cause,
            }
        )
        runs = {"multi_frame": [result]}
        if single_frame:
            alone = [
                calibrate_rig(
                    [f],
                    T_init,
                    model=model,
                    check=False,
                    mounts=None if mounts is None else mounts[j : j + 1],
                    hold=hold,
                    seed=seed + i,
                    **search_kwargs,
                )
                for j, f in enumerate(frames)
            ]
            runs["single_frame"] = alone
        for key, results in runs.items():
            truth = T_gt.expand(len(results), 4, 4)
            errors = pose_errors(torch.stack([r.T_cam_lidar for r in results]), truth)
            rows[key].append(errors)
            kept = _no_farther(errors, start)
            never_worse[key].append(kept)
            refused = torch.tensor([not r.accepted for r in results])
            start_kept[key] += int(refused.sum())
            if refused.any():
                searched = pose_errors(torch.stack([r.T_searched for r in results]), truth)
                refused_never_worse[key] += int(_no_farther(searched, start)[refused].sum())
            if key == "single_frame":
                records[-1]["single_frame"] = [
                    {
                        "frame": f.name or f"frame {j}",
                        "result": _error_record(PoseErrors(*(field[j] for field in errors))),
                        "searched": _searched_record(r, T_gt),
                        "winner": r.winner,
                        "never_worse": bool(kept[j]),
                    }
                    for j, (f, r) in enumerate(zip(frames, alone, strict=True))
                ]
    summary: dict = {key: summarize_errors(concat_errors(value)) for key, value in rows.items()}
    for key, flags in never_worse.items():
        if flags:
            kept = torch.cat(flags)
            summary[key]["never_worse"] = float(kept.double().mean())
            summary[key]["never_worse_interval"] = list(rate_interval(int(kept.sum()), len(kept)))
            successes = round(summary[key]["success_1deg_5cm"] * len(kept))
            summary[key]["success_interval"] = list(rate_interval(successes, len(kept)))
            summary[key]["start_kept"] = start_kept[key]
            summary[key]["refused_never_worse"] = refused_never_worse[key]
    if single_frame and samples:
        summary["single_frame"]["worse_by_frame"] = worse_by_frame(records)
    summary["winners"] = winners
    summary["misses"] = misses
    return RefineReport(summary, seconds / max(samples, 1), samples, records)


def worse_by_frame(runs: Sequence[dict]) -> dict[str, int]:
    """Count, per frame, the single-frame calibrations that ended farther from the truth than their start.

    ``runs`` are :attr:`RefineReport.runs` records with their ``single_frame`` lists. A frame that fails from many
    starts has a maximum of its own beside the truth: a property of the frame, not of the start. Most first.

    Example:
        >>> runs = [{"single_frame": [{"frame": "a", "never_worse": False}, {"frame": "b", "never_worse": True}]}] * 2
        >>> worse_by_frame(runs)
        {'a': 2}
    """
    worse: dict[str, int] = {}
    for run in runs:
        for alone in run.get("single_frame", []):
            if not alone["never_worse"]:
                worse[alone["frame"]] = worse.get(alone["frame"], 0) + 1
    return dict(sorted(worse.items(), key=lambda item: (-item[1], item[0])))


def _percent_range(interval: Sequence[float]) -> str:
    low, high = interval
    return f"{low:.0%}-{high:.0%}"


def _no_farther(errors: PoseErrors, start: PoseErrors) -> torch.Tensor:
    """``(B,)`` whether each pose is no farther from the truth than the start, in rotation angle and translation."""
    return (errors.angle <= start.angle + 1e-6) & (errors.translation <= start.translation + 1e-6)


def _searched_record(result, T_gt: torch.Tensor) -> dict[str, float] | None:
    """Return the errors of the search's result (:attr:`kcalib.refine.RigCalibration.T_searched`), kept or not."""
    if result.T_searched is None:
        return None
    return _error_record(pose_errors(result.T_searched[None], T_gt[None]))


def _error_record(errors: PoseErrors) -> dict[str, float]:
    """One pose's errors as plain numbers: rotation in degrees, translation in centimetres."""
    rotation = {f"{k}_deg": float(getattr(errors, k)) for k in ("roll", "pitch", "yaw", "angle")}
    translation = {f"{k}_cm": 100 * float(getattr(errors, k)) for k in ("x", "y", "z", "translation")}
    return {**rotation, **translation}


def format_refine_table(report: RefineReport) -> str:
    """Format a refinement report as text: per-axis errors, success and never-worse rates, winners and time.

    Rows are the summaries of :func:`evaluate_rig` / :func:`evaluate_refinement` (``initial``, ``multi_frame``,
    ``single_frame``); rotation in degrees, translation in centimetres, means of absolute per-axis errors.
    """
    columns = ("roll", "pitch", "yaw", "X cm", "Y cm", "Z cm", "rot", "trans")
    lines = [
        f"{'':>13} " + " ".join(f"{c:>6}" for c in columns) + "  success never-worse  (mean abs per axis; "
        "rot/trans: means of the per-axis means, deg / cm;",
        " " * 13 + " success: <= 1 deg and <= 5 cm)",
    ]
    for label, s in report.summary.items():
        if label in ("winners", "misses"):
            continue
        never = f"{s['never_worse']:7.0%}" if "never_worse" in s else ""
        values = (
            s["roll_deg"],
            s["pitch_deg"],
            s["yaw_deg"],
            100 * s["x_m"],
            100 * s["y_m"],
            100 * s["z_m"],
            s["mean_rotation_deg"],
            100 * s["mean_translation_m"],
        )
        lines.append(
            f"{label:>13} " + " ".join(f"{v:6.2f}" for v in values) + f"  {s['success_1deg_5cm']:6.0%} {never:>11}"
        )
    intervals = [
        f"{label} ({round(s['samples'])} runs): success {_percent_range(s['success_interval'])}, never worse "
        f"{_percent_range(s['never_worse_interval'])}"
        for label, s in report.summary.items()
        if isinstance(s, dict) and "success_interval" in s
    ]
    if intervals:
        lines.append("95% intervals of the rates (Wilson): " + "; ".join(intervals))
    if "winners" in report.summary:
        lines.append("winners: " + ", ".join(f"{k} {v}" for k, v in report.summary["winners"].items()))
    if "misses" in report.summary:
        misses = report.summary["misses"]
        lines.append(
            f"multi-frame misses (> 1 deg or > 5 cm): {sum(misses.values())}; the objective's "
            f"{misses['objective']} (the result scores at least as high as the truth), the search's "
            f"{misses['search']}, the start kept {misses['start kept']}"
        )
    kept = [(label, s) for label, s in report.summary.items() if isinstance(s, dict) and "start_kept" in s]
    if kept:
        lines.append(
            "start kept (the search's result refused): "
            + "; ".join(
                f"{label} {s['start_kept']} of {round(s['samples'])}"
                + (
                    f" (its result would have been never worse in {s['refused_never_worse']})"
                    if s["start_kept"]
                    else ""
                )
                for label, s in kept
            )
        )
    worse = report.summary.get("single_frame", {}).get("worse_by_frame")
    if worse:
        lines.append(
            "single frames that ended farther from the truth than they started: "
            + ", ".join(f"{name} {count} of {report.samples}" for name, count in worse.items())
        )
    lines.append(f"{report.seconds_per_refinement:.1f} s per multi-frame calibration")
    return "\n".join(lines)

"""Does the health check tell a good extrinsic from a wrong one? Measured on frames with a known calibration.

:func:`evaluate_check` runs :func:`kcalib.refine.landscape` (what ``kcalib check`` runs) at the frames' own
calibration and at that calibration moved along one se(3) axis at a time, by ``+-rot_deg`` or ``+-trans_m``. A good
check calls the truth ``ok`` on every axis it can observe and, on each moved extrinsic, names the moved axis as the
worst one, with a correction of the opposite sign.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from kcalib.data.frame import Frame
from kcalib.refine.landscape import AXES, health_check, perturb
from kcalib.refine.rig_objective import RANGE_SPLIT_M

_NOT_OBSERVABLE = "not observable"


@dataclass
class CheckMove:
    """The check of the calibration moved along one axis.

    Attributes:
        axis: the moved axis (``tx`` ... ``rz``, as in :data:`kcalib.refine.AXES`).
        offset: the move, cm for translations and deg for rotations.
        worst_axis: the axis the check names (``None``: it called none off).
        verdict: the check's verdict on the moved axis.
        peak: the correction the check finds along the moved axis (same unit); about ``-offset`` when right.
        named: whether the check named the moved axis as the worst and its correction has the opposite sign.
        flagged: whether the check called the moved axis off with a correction of the opposite sign (it may name
            another axis as the worst: one that trades off with it, e.g. yaw for a sideways shift).
    """

    axis: str
    offset: float
    worst_axis: str | None
    verdict: str
    peak: float
    named: bool
    flagged: bool


@dataclass
class CheckReport:
    """The check at the truth and at the moved extrinsics.

    Attributes:
        frames: names of the frames.
        truth_verdicts: axis -> verdict at the frames' own calibration.
        moves: one :class:`CheckMove` per axis and sign.
    """

    frames: list[str]
    truth_verdicts: dict[str, str]
    moves: list[CheckMove]

    @property
    def truth_ok(self) -> bool:
        """Whether every observable axis is ``ok`` at the truth (an axis it cannot observe is not held against it)."""
        return all(v == "ok" or v.startswith(_NOT_OBSERVABLE) for v in self.truth_verdicts.values())

    @property
    def named_rate(self) -> float:
        """Fraction of the moves whose axis the check named as the worst, with the right sign of correction."""
        return sum(m.named for m in self.moves) / max(len(self.moves), 1)

    @property
    def flagged_rate(self) -> float:
        """Fraction of the moves whose axis the check called off, with the right sign of correction."""
        return sum(m.flagged for m in self.moves) / max(len(self.moves), 1)

    def to_dict(self) -> dict:
        """Return a JSON-ready record."""
        return {
            "frames": self.frames,
            "truth_verdicts": self.truth_verdicts,
            "truth_ok_on_observable_axes": self.truth_ok,
            "named_rate": self.named_rate,
            "flagged_rate": self.flagged_rate,
            "moves": [vars(m) for m in self.moves],
        }


def evaluate_check(
    frames: Sequence[Frame],
    rot_deg: float = 1.0,
    trans_m: float = 0.05,
    blur_px: float = 1.0,
    bootstrap: int = 100,
    axes: Sequence[str] = AXES,
    mounts: torch.Tensor | None = None,
    seed: int = 0,
    range_split_m: float | None = RANGE_SPLIT_M,
) -> CheckReport:
    """Run the health check at the frames' calibration and at it moved by ``+-rot_deg`` / ``+-trans_m`` per axis.

    Args:
        frames: frames that share one ``T_cam_lidar`` (the truth of the measurement).
        rot_deg: the rotation move, degrees (issue 13's goal: 1).
        trans_m: the translation move, metres (the goal: 0.05).
        blur_px: image blur of the check, pixels.
        bootstrap: bootstrap resamples over frames per check.
        axes: the axes to move (default: all six).
        mounts: ``(F, 4, 4)`` when the frames are cameras of one rig around one LiDAR
            (:func:`kcalib.refine.camera_rig`): the truth and the moves are then the reference camera's extrinsic.
        seed: seed of the bootstraps.
        range_split_m: the check's range split with 3 or more frames (:func:`kcalib.refine.health_check`; ``None``:
            one histogram).

    Returns:
        :class:`CheckReport` with two moves per axis.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> report = evaluate_check([Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))], bootstrap=0)
        >>> len(report.moves), sorted(report.truth_verdicts) == sorted(AXES)
        (12, True)
    """
    if len(frames) == 0:
        raise ValueError("frames is empty")
    if rot_deg <= 0 or trans_m <= 0:
        raise ValueError(f"rot_deg and trans_m must be positive, got {rot_deg} and {trans_m}")
    unknown = [a for a in axes if a not in AXES]
    if unknown:
        raise ValueError(f"axes: unknown {unknown}; choose from {list(AXES)}")
    T = frames[0].T_cam_lidar.float()
    if mounts is not None:
        T = torch.linalg.inv(mounts[0].float()) @ T
    else:
        differ = [not torch.allclose(f.T_cam_lidar.float(), T, atol=1e-6) for f in frames]
        others = [f.name or str(i) for i, (f, d) in enumerate(zip(frames, differ, strict=True)) if d]
        if others:
            raise ValueError(
                f"frames must share one calibration (the truth of the measurement), but {others} differ from the "
                "first; see kcalib.eval.group_by_calibration, or give mounts for cameras of one rig"
            )

    def check_at(pose: torch.Tensor):
        return health_check(
            frames, pose, mounts, blur_px, range_split_m=range_split_m, seed=seed, pair_steps=0, bootstrap=bootstrap
        )

    truth = check_at(T)
    moves = []
    for axis in axes:
        index = AXES.index(axis)
        rotation = axis.startswith("r")
        for sign in (-1.0, 1.0):
            xi = torch.zeros(1, 6, dtype=torch.float64)
            xi[0, index] = sign * (math.radians(rot_deg) if rotation else trans_m)
            moved = perturb(T, xi)[0]
            check = check_at(moved)
            result = check.axes[axis]
            offset = sign * (rot_deg if rotation else 100.0 * trans_m)
            flagged = result.verdict.startswith("off") and result.peak * offset < 0
            named = flagged and check.worst_axis == axis
            moves.append(CheckMove(axis, offset, check.worst_axis, result.verdict, result.peak, named, flagged))
    return CheckReport([f.name for f in frames], {k: a.verdict for k, a in truth.axes.items()}, moves)


def format_check_table(report: CheckReport) -> str:
    """Format a :class:`CheckReport` as text: the truth's verdicts, then one line per move."""
    lines = [f"check at the calibration of {len(report.frames)} frame(s):"]
    lines += [f"  {axis}: {verdict}" for axis, verdict in report.truth_verdicts.items()]
    lines.append(f"  -> {'ok on every observable axis' if report.truth_ok else 'NOT ok on an observable axis'}")
    lines.append(f"{'moved':>12} {'named':>8} {'correction':>11}  verdict on the moved axis")
    for m in report.moves:
        unit = "deg" if m.axis.startswith("r") else "cm"
        lines.append(
            f"{m.axis} {m.offset:+5.1f} {unit:<3} {m.worst_axis or '-':>8} {m.peak:+8.2f} {unit:<3}  "
            f"{m.verdict}{'' if m.named else '  (flagged, another axis named)' if m.flagged else '  (missed)'}"
        )
    count = len(report.moves)
    lines.append(
        f"moved axis named as the worst: {sum(m.named for m in report.moves)} of {count}; "
        f"called off with the right sign: {sum(m.flagged for m in report.moves)} of {count}"
    )
    return "\n".join(lines)


__all__ = ["CheckMove", "CheckReport", "evaluate_check", "format_check_table"]

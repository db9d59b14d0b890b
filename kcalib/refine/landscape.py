"""The health check of an extrinsic: the objective swept along each se(3) axis and over the pairs that trade off.

Around a given ``T_cam_lidar`` the multi-frame objective (:class:`~kcalib.refine.rig_objective.RigObjective`) is
scored along each axis of the correction ``T = exp(xi) @ T_cam_lidar`` (``xi`` = camera-frame translation x right,
y down, z forward, then rotation-vector components about those axes), one at a time with the others held. Each
axis gets its peak offset, the width of its peak, an uncertainty from a bootstrap over the frames, and a verdict:

- ``ok``: the peak lies within the tolerance of the given extrinsic, or within two bootstrap standard deviations;
- ``off by about ...``: the peak is elsewhere, by that much (the sign is the correction to apply along the axis);
- ``not observable from these frames``: the score hardly changes along the axis, or the frames disagree about where
  its peak is (bootstrap spread above the limit). A calibration is never called good along such an axis. Where the
  frames disagree, ``frames_needed`` says about how many frames like them would bring the spread under the limit.

The pairs ``(tx, ry)``, ``(ty, rx)`` and ``(tz, rx)`` (a sideways shift against yaw, a vertical shift against pitch,
a forward shift against pitch) are scored on 2-D grids, because a ridge along a pair cannot be seen one axis at a
time. Each axis of a pair also gets ``profiled_uncertainty``: the bootstrap spread of its peak when, at every offset,
its partner takes its best value (the profile along the ridge; for rx the larger over its two pairs).

With 3 or more frames, :func:`health_check` scores each frame's points nearer and farther than 15 m with a
histogram each, as :func:`~kcalib.refine.calibrate_rig`'s local search does, and every sweep that moves tz scores
all points as one, where the search places Z. On the 5 KITTI development frames moved by 5 cm along tx, the check
with one histogram named yaw (the near points cannot tell a sideways shift from a turn); the split names tx.

``uncertainty`` (the spread with the other axes held) decides the verdicts; it does not see an error along a ridge.
When the rig search's results lay along the tx-ry ridge (5 KITTI development frames, +-2 deg / +-10 cm starts, before
its range split), their errors along tx, rx and ry were a median 6.9, 5.5 and 9.9 times it, and 2.6, 0.7 and 3.8
times the larger of the two spreads (:attr:`kcalib.refine.RigCalibration.uncertainty`). Since the search splits its
points by range, its errors along tx, ty, tz and rx are 0.2-0.9 times that larger spread, along ry 1.3 and along rz
2.5: the -0.1 deg of roll all five frames prefer. Neither spread sees an error that all the frames share, so read it
as a lower bound still (``examples/check_uncertainty.py`` measures it on your frames).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from kornia.geometry.liegroup import Se3

from kcalib._checks import check_transform
from kcalib.data.frame import Frame
from kcalib.refine.plausibility import warn_if_implausible
from kcalib.refine.rig_objective import RANGE_SPLIT_M, RigObjective, cues_for, range_split_for

AXES = ("tx", "ty", "tz", "rx", "ry", "rz")
ROTATION_AXES = AXES[3:]
PAIRS = (("tx", "ry"), ("ty", "rx"), ("tz", "rx"))
UNITS = {"t": ("cm", 100.0), "r": ("deg", 180.0 / math.pi)}
# The check scores the points that its sweeps (2 deg, 20 cm) can bring into view, with a margin: within 4 deg of the
# view of a camera moved by up to 25 cm. At the calibration of the 5 KITTI development frames that keeps 29k points
# a frame where RigObjective's default (15 deg, rotation only, meant for searches from far) keeps 36k, for the same
# peaks within 0.2 cm / 0.01 deg, and `kcalib eval-check` there takes 24 s instead of 36 s. The rotation margin alone
# (24k points, what calibrate_rig's check used before) leaves out near points a move of the camera brings into view:
# its tx peak moved 0.6 cm, and the tz peak of the 2 report frames of that rig 11 cm.
CHECK_MARGIN_DEG = 4.0
CHECK_REACH_M = 0.25


SHAPE_ONLY_VERDICT = "not observable from the surfaces' incidence (scans without intensity)"
"""The verdict on a translation axis checked without the reflectance (see :func:`health_check`)."""


@dataclass
class CheckTolerances:
    """Limits of the verdicts, in centimetres and degrees.

    Attributes:
        ok_cm, ok_deg: a peak within this of the given extrinsic is ``ok``.
        observable_cm, observable_deg: a bootstrap spread of the peak above this is ``not observable``.
        min_contrast: the score range along an axis (in NMI units, mean over frames) below which the axis is
            ``not observable``.
    """

    ok_cm: float = 2.0
    ok_deg: float = 0.25
    observable_cm: float = 4.0
    observable_deg: float = 0.4
    min_contrast: float = 2e-4


@dataclass
class AxisCheck:
    """One axis of a :class:`Landscape` (offsets and peaks in cm for translations, degrees for rotations)."""

    axis: str
    unit: str
    offsets: list[float]
    score: list[float]  # mean over frames
    per_frame: list[list[float]]  # one curve per frame
    peak: float
    per_frame_peaks: list[float]
    width: float  # span of the offsets scoring above half the score's range (every bump, see _width)
    uncertainty: float  # bootstrap std of the peak over frames, other axes held (one frame: a quarter of the width)
    contrast: float  # score range along the axis
    gain: float  # score at the peak minus the score at the given extrinsic
    at_sweep_end: bool
    verdict: str
    frames_needed: int | None = None  # see frames_needed(); None where the axis is observable or only 1 frame was given
    profiled_uncertainty: float | None = None  # the same with its pair partner free (None: no pair; see landscape())


@dataclass
class Landscape:
    """The objective around an extrinsic, per axis and per pair (see the module docstring)."""

    T_cam_lidar: torch.Tensor
    frames: list[str]
    blur_px: float
    axes: dict[str, AxisCheck]
    pairs: dict[str, dict] = field(default_factory=dict)
    range_split_m: float | None = None  # the objective's range split (None: one histogram); tz scored all points

    @property
    def ok(self) -> bool:
        """Whether every axis is ``ok`` (an unobservable axis is not)."""
        return all(a.verdict == "ok" for a in self.axes.values())

    @property
    def worst_axis(self) -> str | None:
        """The observable axis that is not ``ok`` and whose peak gains the most score; ``None`` when all are ok.

        An error along one axis shows on the axes that trade off with it too (1 deg of yaw looks like 19 cm of X at
        11 m); the axis it really lies on gains the most score when corrected.
        """
        off = [a for a in self.axes.values() if a.verdict.startswith("off")]
        return max(off, key=lambda a: a.gain).axis if off else None

    @property
    def unseen_rotation(self) -> list[str]:
        """The rotation axes not observable from 3 or more frames: the sign of a false maximum (else empty).

        At a right extrinsic the frames agree about the rotation; at a false maximum that one frame carries they do
        not (on the 5 KITTI development frames every one of 22 results 5-17 deg off had one to three such axes, and
        none of 96 results within 1 deg / 5 cm of them, RIG7 and the nuScenes rig had one). 1 deg off along one
        rotation axis is enough: on 3 of them, the other rotation axes were not observable in 5 of 6 such moves. One
        or two frames have no spread over frames to go by: empty.
        """
        if len(self.frames) < 3:
            return []
        return [a for a in ROTATION_AXES if a in self.axes and self.axes[a].verdict.startswith("not observable")]

    def summary(self) -> str:
        """One line per axis: peak, uncertainty and verdict."""
        if self.ok:
            lines = ["every axis ok"]
        elif self.worst_axis:
            lines = [f"worst axis: {self.worst_axis}"]
        elif self.unseen_rotation:
            lines = [
                f"the frames disagree about the rotation ({', '.join(self.unseen_rotation)} not observable): at a "
                "right extrinsic they agree, so this one is probably off by a degree or more (a false maximum)"
            ]
        elif all(a.verdict.startswith("not observable") for a in self.axes.values()):
            lines = ["no axis is observable from these frames"]
        else:
            lines = ["no axis is off, but not every axis is observable from these frames"]
        far_off = bool(self.unseen_rotation)  # more frames would not help there: no frame count is advised
        for a in self.axes.values():
            more = ""
            if a.frames_needed and not far_off:
                more = f" (about {a.frames_needed} frames like these would make it observable)"
            free = ""
            if a.profiled_uncertainty is not None:
                partners = " or ".join(
                    p["axes"][1 - p["axes"].index(a.axis)] for p in self.pairs.values() if a.axis in p["axes"]
                )
                free = f"; +-{a.profiled_uncertainty:.2f} with {partners} free"
            peak = f"peak {a.peak:+.2f} {a.unit} (+-{a.uncertainty:.2f}{free}, width {a.width:.2f})"
            lines.append(f"{a.axis}: {peak} -> {a.verdict}{more}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Return a JSON-ready record (what ``kcalib check`` writes as ``check.json``)."""
        return {
            "T_cam_lidar": self.T_cam_lidar.tolist(),
            "direction": "T_cam_lidar maps LiDAR points into the camera frame: p_cam = T @ p_lidar",
            "axes_convention": "correction T' = exp(xi) @ T, xi = (tx, ty, tz) in the camera frame (x right, y down, "
            "z forward), then the rotation vector (rx, ry, rz) about those axes; rx ~ pitch, ry ~ yaw, rz ~ roll",
            "frames": self.frames,
            "blur_px": self.blur_px,
            "range_split_m": self.range_split_m,
            "all_ok": self.ok,
            "worst_axis": self.worst_axis,
            "axes": {name: vars(a) for name, a in self.axes.items()},
            "pairs": self.pairs,
        }


def check_objective(
    frames: Sequence[Frame],
    T_cam_lidar: torch.Tensor,
    mounts: torch.Tensor | None = None,
    seed: int = 0,
    range_split_m: float | None = None,
    cues: Sequence[str] = ("reflectance",),
) -> RigObjective:
    """Build the multi-frame objective that checks ``T_cam_lidar``: the points its sweeps can bring into view.

    Args:
        frames: the frames of one rig.
        T_cam_lidar: ``(4, 4)`` extrinsic to check (LiDAR -> camera; the reference camera's with ``mounts``).
        mounts: ``(F, 4, 4)`` for cameras of one rig around one LiDAR (:func:`kcalib.refine.camera_rig`), or ``None``.
        seed: seed of the point subsets.
        range_split_m: :class:`~kcalib.refine.rig_objective.RigObjective`'s ``range_split_m`` (``None``: one
            histogram of all points).
        cues: :class:`~kcalib.refine.rig_objective.RigObjective`'s ``cues``.

    Returns:
        :class:`~kcalib.refine.rig_objective.RigObjective` with its occlusion seen from ``T_cam_lidar``.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> len(check_objective([Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))], torch.eye(4)))
        1
    """
    return RigObjective(
        frames,
        T_cam_lidar,
        margin_deg=CHECK_MARGIN_DEG,
        reach_m=CHECK_REACH_M,
        seed=seed,
        mounts=mounts,
        range_split_m=range_split_m,
        cues=cues,
    )


def health_check(
    frames: Sequence[Frame],
    T_cam_lidar: torch.Tensor,
    mounts: torch.Tensor | None = None,
    blur_px: float = 1.0,
    range_split_m: float | None = RANGE_SPLIT_M,
    seed: int = 0,
    plausibility: bool = True,
    cues: Sequence[str] | None = None,
    **sweeps,
) -> Landscape:
    """Check ``T_cam_lidar`` as ``kcalib check`` does: :func:`landscape` on :func:`check_objective`'s points.

    With 3 or more frames (:func:`~kcalib.refine.rig_objective.range_split_for`) the sweeps score the points nearer
    and farther than ``range_split_m`` with a histogram each, and those that move tz score all points as one: the
    objectives :func:`~kcalib.refine.calibrate_rig` places each axis with.

    Args:
        frames: the frames of one rig.
        T_cam_lidar: ``(4, 4)`` extrinsic to check (LiDAR -> camera; the reference camera's with ``mounts``).
        mounts: ``(F, 4, 4)`` for cameras of one rig around one LiDAR (:func:`kcalib.refine.camera_rig`), or ``None``.
        blur_px: pyramid level of the sweeps.
        range_split_m: the range split, metres (``None``: one histogram for every sweep).
        seed: seed of the point subsets and of the bootstrap.
        plausibility: first warn when ``T_cam_lidar`` cannot be near a right extrinsic at all
            (:func:`kcalib.refine.plausibility.implausible_extrinsic`: given inverted, or in other axes), where the
            sweeps still find peaks.
        cues: what of the points the sweeps match with the grey level (``RigObjective``'s ``cues``; ``None``:
            :func:`~kcalib.refine.rig_objective.cues_for` the frames: their reflectance, or without it their
            surfaces' incidence, whose translation verdicts say little).
        **sweeps: :func:`landscape`'s other arguments (ranges, steps, ``pair_steps``, ``bootstrap``, ``tolerances``,
            ``axes``).

    Returns:
        :class:`Landscape`.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> frame = Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))
        >>> health_check([frame], torch.eye(4), pair_steps=0, bootstrap=0).range_split_m is None  # one frame
        True
    """
    if plausibility:
        warn_if_implausible(frames, T_cam_lidar, mounts, "T_cam_lidar", "the verdicts around it say nothing")
    cues = cues_for(frames) if cues is None else tuple(cues)
    split = range_split_for(len(frames), range_split_m)
    if split is None:
        whole = check_objective(frames, T_cam_lidar, mounts, seed, cues=cues)
        checked = landscape(whole, T_cam_lidar, blur_px=blur_px, seed=seed, **sweeps)
    else:
        parts = check_objective(frames, T_cam_lidar, mounts, seed, range_split_m=split, cues=cues)
        # Only the sweeps that move tz score all points as one.
        swept_tz = "tz" in sweeps.get("axes", AXES)
        whole = check_objective(frames, T_cam_lidar, mounts, seed, cues=cues) if swept_tz else None
        checked = landscape(parts, T_cam_lidar, blur_px=blur_px, seed=seed, forward_objective=whole, **sweeps)
    if "reflectance" not in cues:
        # The incidence's translation peaks are broad and its Z peak lies about 10 cm back (5 KITTI frames at their
        # calibration): a verdict on them would name an error that is not there.
        for axis in (a for a in ("tx", "ty", "tz") if a in checked.axes):
            checked.axes[axis].verdict = SHAPE_ONLY_VERDICT
            checked.axes[axis].frames_needed = None
    return checked


def perturb(T: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """Apply corrections ``xi (P, 6)`` (camera-frame translation, then rotation vector) to ``T (4, 4)``.

    Returns ``exp(xi) @ T`` as ``(P, 4, 4)`` float32, without gradients; ``T`` is ``T_cam_lidar`` (LiDAR -> camera).

    Example:
        >>> perturb(torch.eye(4), torch.tensor([[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]]))[0, 0, 3].item()
        0.10000000149011612
    """
    with torch.no_grad():  # kornia's Se3 holds its rotation as a Parameter
        return (Se3.exp(xi.double()).matrix() @ T.double()).float()


def _peak(offsets: torch.Tensor, values: torch.Tensor) -> tuple[float, bool]:
    """Peak offset with parabolic interpolation between grid points; and whether it sits at the sweep's end."""
    i = int(values.argmax())
    if i == 0 or i == len(values) - 1:
        return float(offsets[i]), True
    y0, y1, y2 = (float(values[j]) for j in (i - 1, i, i + 1))
    denominator = y0 - 2 * y1 + y2
    step = float(offsets[1] - offsets[0])
    shift = 0.5 * (y0 - y2) / denominator if denominator < 0 else 0.0
    return float(offsets[i]) + max(-0.5, min(0.5, shift)) * step, False


def _width(offsets: torch.Tensor, values: torch.Tensor) -> float:
    """Span of the offsets scoring above half the score's range, a second bump included: multimodal is uncertain.

    Only the run around the maximum (the usual half-height width) called 000005's Z, whose sweep rises to its end at
    +20 cm beside a bump near the truth, "off by at least 20 cm" on that frame alone; the span calls it not
    observable.
    """
    half = values.min() + 0.5 * (values.max() - values.min())
    above = offsets[values >= half]
    return float(above.max() - above.min()) if len(above) else 0.0


def _profiled_spread(
    per_frame: torch.Tensor, offsets: torch.Tensor, bootstrap: int, generator: torch.Generator
) -> float:
    """Bootstrap std over frames of the peak along the first dimension of ``per_frame`` ``(A, B, F)``, the second free.

    For every offset along the first axis the best score over the second is taken (the profile along a ridge); one
    frame has no spread to resample, and a quarter of the profile's width stands in, as for one axis.
    """
    frames = per_frame.shape[-1]
    if frames < 2 or bootstrap < 2:
        return _width(offsets, per_frame.mean(2).max(1).values) / 4
    peaks = []
    for _ in range(bootstrap):
        pick = torch.randint(frames, (frames,), generator=generator)
        peaks.append(_peak(offsets, per_frame[:, :, pick].mean(2).max(1).values)[0])
    return float(torch.tensor(peaks).std())


def frames_needed(uncertainty: float, limit: float, frames: int) -> int | None:
    """About how many frames would bring an axis' bootstrap spread over frames from ``uncertainty`` under ``limit``.

    ``uncertainty`` and ``limit`` share one unit (cm for a translation axis, deg for a rotation axis); ``frames`` is
    the number of frames the spread was measured on.

    If the frames' peaks scatter as noise, the spread of their mean's peak falls as ``1 / sqrt(frames)``, so
    ``frames * (uncertainty / limit) ** 2`` frames like them reach the limit. Measured on the 7 KITTI frames of one rig,
    the rig score's Z error fell that way (11 cm for one frame, 3 cm for 7; ``examples/z_bias.py --subsets``), and the
    Z spread gave about the same answer from 5 of them as from all 7 (23 and 24 frames; 22 and 16 on the points of
    :func:`check_objective`): a rough estimate.

    Returns:
        The number of frames, or ``None`` when the spread is already within the limit or ``frames < 2`` (one frame
        has no spread over frames).

    Example:
        >>> frames_needed(8.55, 4.0, 5)
        23
    """
    if frames < 2 or uncertainty <= limit:
        return None
    return math.ceil(frames * (uncertainty / limit) ** 2)


def _limits(axis: str, tol: CheckTolerances) -> tuple[float, float]:
    """``(ok, observable)`` limits of an axis in its unit (cm or deg)."""
    return (tol.ok_cm, tol.observable_cm) if axis[0] == "t" else (tol.ok_deg, tol.observable_deg)


def _verdict(axis: str, peak: float, uncertainty: float, contrast: float, at_end: bool, tol: CheckTolerances) -> str:
    unit = UNITS[axis[0]][0]
    ok, observable = _limits(axis, tol)
    if contrast < tol.min_contrast or uncertainty > observable:
        return "not observable from these frames"
    if at_end:
        return f"off by at least {abs(peak):.2g} {unit} (peak at the end of the sweep, {peak:+.2g} {unit})"
    if abs(peak) <= max(ok, 2.0 * uncertainty):  # within the tolerance, or not significantly away from 0
        return "ok"
    return f"off by about {peak:+.2g} {unit}"


def landscape(
    objective: RigObjective,
    T_cam_lidar: torch.Tensor,
    blur_px: float = 1.0,
    trans_range_m: float = 0.2,
    trans_step_m: float = 0.01,
    rot_range_deg: float = 2.0,
    rot_step_deg: float = 0.1,
    pair_steps: int = 21,
    bootstrap: int = 200,
    tolerances: CheckTolerances | None = None,
    seed: int = 0,
    forward_objective: RigObjective | None = None,
    axes: Sequence[str] = AXES,
) -> Landscape:
    """Sweep the multi-frame objective around ``T_cam_lidar`` and judge each axis.

    Args:
        objective: the frames' objective (built around ``T_cam_lidar`` or near it).
        T_cam_lidar: ``(4, 4)`` extrinsic to check (LiDAR -> camera).
        blur_px: pyramid level of the sweep.
        trans_range_m, trans_step_m: translation sweep ``[-range, range]`` and step, metres.
        rot_range_deg, rot_step_deg: rotation sweep and step, degrees.
        pair_steps: grid points per side of each 2-D pair (the translation sweep's range, half the rotation
            sweep's: a ridge within +-20 cm of a frame 9 m deep spans +-1.3 deg); 0 skips the pairs and the
            profiled uncertainties.
        bootstrap: resamples of the frames for the peak's uncertainty.
        tolerances: limits of the verdicts.
        seed: seed of the bootstrap.
        forward_objective: the objective of the sweeps that move tz (the tz axis and the tz-rx pair), on the same
            frames; ``None``: ``objective`` (see :func:`health_check`).
        axes: the axes to sweep and judge (:data:`AXES` by default); the result's ``axes`` holds only these, and a
            pair is swept only when both its axes are.

    Returns:
        :class:`Landscape`.

    Example:
        >>> from kcalib.data import Frame
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(3000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> frame = Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))
        >>> check = landscape(RigObjective([frame], torch.eye(4)), torch.eye(4), pair_steps=0, bootstrap=0)
        >>> sorted(check.axes)
        ['rx', 'ry', 'rz', 'tx', 'ty', 'tz']
    """
    check_transform(T_cam_lidar, "T_cam_lidar")
    if T_cam_lidar.shape != (4, 4):
        raise ValueError(f"T_cam_lidar must be one (4, 4) transform, got {tuple(T_cam_lidar.shape)}")
    for name, value in (
        ("trans_step_m", trans_step_m),
        ("rot_step_deg", rot_step_deg),
        ("trans_range_m", trans_range_m),
        ("rot_range_deg", rot_range_deg),
    ):
        if not value > 0:
            raise ValueError(f"{name} must be positive, got {value}")
    if forward_objective is not None and len(forward_objective) != len(objective):
        raise ValueError(
            f"forward_objective must score the frames of objective ({len(objective)}), got {len(forward_objective)}"
        )
    unknown = [a for a in axes if a not in AXES]
    if unknown or isinstance(axes, str) or not axes:
        raise ValueError(f"axes must be a non-empty sequence of names from {AXES}, got {axes!r}")
    swept = tuple(axes)
    forward_objective = forward_objective or objective
    tol = tolerances or CheckTolerances()
    generator = torch.Generator().manual_seed(seed)
    n_frames = len(objective)
    trans = torch.arange(-round(trans_range_m / trans_step_m), round(trans_range_m / trans_step_m) + 1) * trans_step_m
    rot = torch.arange(-round(rot_range_deg / rot_step_deg), round(rot_range_deg / rot_step_deg) + 1) * rot_step_deg
    axes: dict[str, AxisCheck] = {}
    with torch.no_grad():
        for index, axis in enumerate(AXES):
            if axis not in swept:
                # Its bootstrap's draws all the same: each axis' verdict is the one the full check gives.
                for _ in range(bootstrap if n_frames > 1 else 0):
                    torch.randint(n_frames, (n_frames,), generator=generator)
                continue
            offsets = trans if index < 3 else torch.deg2rad(rot.double()).float()
            unit, factor = UNITS[axis[0]]
            xi = torch.zeros(len(offsets), 6)
            xi[:, index] = offsets
            scorer = forward_objective if axis == "tz" else objective
            per_frame = scorer.scores(perturb(T_cam_lidar, xi), blur_px)  # (P, F)
            mean = per_frame.mean(1)
            shown = offsets.double() * factor
            peak, at_end = _peak(shown, mean)
            peaks = []
            for _ in range(bootstrap if n_frames > 1 else 0):
                pick = torch.randint(n_frames, (n_frames,), generator=generator)
                peaks.append(_peak(shown, per_frame[:, pick].mean(1))[0])
            # One frame has no spread to resample: a quarter of the peak's width stands in (a crude curvature).
            uncertainty = float(torch.tensor(peaks).std()) if len(peaks) > 1 else _width(shown, mean) / 4
            contrast = float(mean.max() - mean.min())
            gain = float(mean.max() - mean[len(offsets) // 2])
            observable = _limits(axis, tol)[1]
            needed = frames_needed(uncertainty, observable, n_frames) if contrast >= tol.min_contrast else None
            axes[axis] = AxisCheck(
                axis,
                unit,
                shown.tolist(),
                mean.tolist(),
                per_frame.T.tolist(),
                peak,
                [_peak(shown, per_frame[:, f])[0] for f in range(n_frames)],
                _width(shown, mean),
                uncertainty,
                contrast,
                gain,
                at_end,
                _verdict(axis, peak, uncertainty, contrast, at_end, tol),
                needed,
            )
        pairs = {}
        if pair_steps:
            for first, second in (pair for pair in PAIRS if pair[0] in swept and pair[1] in swept):
                grids = []
                for axis in (first, second):
                    span = trans_range_m if axis[0] == "t" else math.radians(rot_range_deg) / 2
                    grids.append(torch.linspace(-span, span, pair_steps))
                a, b = torch.meshgrid(grids[0], grids[1], indexing="ij")
                xi = torch.zeros(a.numel(), 6)
                xi[:, AXES.index(first)] = a.reshape(-1)
                xi[:, AXES.index(second)] = b.reshape(-1)
                scorer = forward_objective if "tz" in (first, second) else objective
                per_frame = scorer.scores(perturb(T_cam_lidar, xi), blur_px).view(pair_steps, pair_steps, -1)
                grid = per_frame.mean(2)
                i, j = divmod(int(grid.argmax()), pair_steps)
                fa, fb = UNITS[first[0]][1], UNITS[second[0]][1]
                shown = (grids[0].double() * fa, grids[1].double() * fb)
                spreads = {}
                for k, axis in enumerate((first, second)):
                    spreads[axis] = _profiled_spread(per_frame.movedim(k, 0), shown[k], bootstrap, generator)
                    known = axes[axis].profiled_uncertainty
                    axes[axis].profiled_uncertainty = max(spreads[axis], known or 0.0)
                pairs[f"{first}-{second}"] = {
                    "axes": [first, second],
                    "offsets": [shown[0].tolist(), shown[1].tolist()],
                    "score": grid.tolist(),
                    "peak": [float(shown[0][i]), float(shown[1][j])],
                    "profiled_uncertainty": spreads,
                }
    frames = [f.name for f in objective.frames]
    split = getattr(objective, "range_split_m", None)  # any object with frames and scores() may be swept
    return Landscape(T_cam_lidar.detach().double().cpu(), frames, float(blur_px), axes, pairs, split)

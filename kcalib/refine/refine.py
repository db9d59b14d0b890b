"""Test-time refinement of an extrinsic over one or many frames, by gradient ascent of an agreement score."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from kornia.geometry.liegroup import Se3

from kcalib._checks import check_transform
from kcalib.data.frame import Frame
from kcalib.geometry import geodesic_error
from kcalib.models.calibrator import Calibrator
from kcalib.refine.objectives import OBJECTIVES, FrameObjective, prepare_frame, score


@dataclass
class RefineResult:
    """The refined extrinsic and how much to trust it.

    Attributes:
        T_cam_lidar: refined ``(4, 4)`` extrinsic (LiDAR -> camera).
        score: objective at the result (mean over frames, finest scale; higher is better).
        initial_score: objective at ``T_init``.
        curvature: ``(6,)`` negative second derivative of the score along each se(3) axis at the result
            (translation x, y, z per metre^2, then rotation x, y, z per rad^2): large = sharply determined, near
            zero or negative = flat or not at a maximum.
        restart_spread_deg, restart_spread_m: largest rotation (deg) and translation (m) distance between the
            results of the restarts (0 without restarts): a large spread means the optimum is not well defined.
        seconds: wall time.
        history: score after each scale.
    """

    T_cam_lidar: torch.Tensor
    score: float
    initial_score: float
    curvature: torch.Tensor
    restart_spread_deg: float
    restart_spread_m: float
    seconds: float
    history: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        """Return a JSON-ready record of the refinement's quality (for the calibration file); no tensors."""
        return {
            "score": self.score,
            "initial_score": self.initial_score,
            "curvature": self.curvature.tolist(),
            "restart_spread_deg": self.restart_spread_deg,
            "restart_spread_m": self.restart_spread_m,
            "seconds": self.seconds,
        }


def _total(objs: Sequence[FrameObjective], T: torch.Tensor, objective: str, scale: float) -> torch.Tensor:
    return torch.stack([score(o, T, objective, scale) for o in objs]).mean()


def _ascend(objs, T_init, objective, scales, steps, lr) -> tuple[torch.Tensor, list[float]]:
    T_init = T_init.detach()
    xi = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    history = []
    for scale in scales:
        optimizer = torch.optim.Adam([xi], lr=lr)
        for _ in range(steps):
            T = Se3.exp(xi[None]).matrix()[0] @ T_init
            loss = -_total(objs, T.float(), objective, scale)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        history.append(-loss.item())
        lr *= 0.5
    with torch.no_grad():
        return Se3.exp(xi[None]).matrix()[0] @ T_init, history


_CURVATURE_STEP_RAD = math.radians(0.2)


def _curvature(objs, T, objective, scale, step_rad=_CURVATURE_STEP_RAD, step_m=0.01) -> torch.Tensor:
    center = float(_total(objs, T.float(), objective, scale))
    out = torch.zeros(6, dtype=torch.float64)
    for axis in range(6):
        h = step_m if axis < 3 else step_rad
        values = []
        for sign in (1.0, -1.0):
            xi = torch.zeros(1, 6, dtype=torch.float64)
            xi[0, axis] = sign * h
            values.append(float(_total(objs, (Se3.exp(xi).matrix()[0] @ T).float(), objective, scale)))
        out[axis] = -(values[0] + values[1] - 2 * center) / (h * h)
    return out


def _prepared(frames: Sequence[Frame | FrameObjective]) -> list[FrameObjective]:
    return [f if isinstance(f, FrameObjective) else prepare_frame(f) for f in frames]


def score_frames(
    frames: Sequence[Frame | FrameObjective], T_cam_lidar: torch.Tensor, objective: str = "nmi", scale: float = 2.0
) -> float:
    """Return the mean objective of ``frames`` at ``T_cam_lidar (4, 4)`` (higher is better); no optimisation.

    ``frames`` may hold :func:`~kcalib.refine.objectives.prepare_frame` results to avoid recomputing image edges.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    with torch.no_grad():
        return float(_total(_prepared(frames), T_cam_lidar.float(), objective, scale))


def refine(
    frames: Sequence[Frame | FrameObjective],
    T_init: torch.Tensor,
    objective: str = "nmi",
    scales: Sequence[float] = (16.0, 8.0, 4.0, 2.0),
    steps_per_scale: int = 40,
    lr: float = 3e-3,
    restarts: int = 0,
    restart_deg: float = 0.5,
    restart_m: float = 0.05,
    seed: int = 0,
) -> RefineResult:
    """Refine ``T_init`` so that the LiDAR agrees with the images of ``frames``, which share one extrinsic.

    The correction ``T = exp(xi) @ T_init`` (kornia ``Se3``, ``xi`` = translation then rotation vector, in the camera
    frame as everywhere in kcalib) maximises the mean of the objective over the frames, coarse to fine over
    ``scales`` (pixels of edge-map smoothing), with Adam. No training and no ground truth: the frames' own
    ``T_cam_lidar`` is ignored.

    Args:
        frames: frames (image, points, K) of one rig, or their :func:`~kcalib.refine.objectives.prepare_frame`
            results; more frames make the objective better conditioned.
        T_init: ``(4, 4)`` start, e.g. the output of :meth:`kcalib.CalibDNN.calibrate`.
        objective: ``"nmi"`` (default, measured best), ``"edges"`` or ``"soft_edges"`` (see
            :mod:`kcalib.refine.objectives`).
        scales: coarse-to-fine smoothing schedule in pixels.
        steps_per_scale: Adam steps per scale.
        lr: Adam step (radians and metres); halved at each scale.
        restarts: extra runs from ``T_init`` perturbed by up to ``restart_deg`` / ``restart_m``; the best score wins
            and their spread is reported.
        restart_deg, restart_m: size of the restart perturbations.
        seed: seed of the restart perturbations.

    Returns:
        :class:`RefineResult`. When no run ends with a better score than ``T_init`` has, its ``T_cam_lidar`` is
        ``T_init`` (and ``score == initial_score``): refinement never returns a pose its objective rates worse.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if len(frames) == 0:
        raise ValueError("frames is empty")
    if len(scales) == 0 or any(not scale > 0 for scale in scales):
        raise ValueError(f"scales must be one or more positive pixel sizes, got {tuple(scales)!r}")
    if not isinstance(steps_per_scale, int) or steps_per_scale < 1:
        raise ValueError(f"steps_per_scale must be an int >= 1, got {steps_per_scale!r}")
    check_transform(T_init, "T_init")
    if T_init.shape != (4, 4):
        raise ValueError(f"T_init must be one (4, 4) transform, got {tuple(T_init.shape)}")
    start = time.perf_counter()
    objs = _prepared(frames)
    T0 = T_init.double()
    with torch.no_grad():
        initial = float(_total(objs, T0.float(), objective, scales[-1]))
    generator = torch.Generator().manual_seed(seed)
    candidates = []
    for attempt in range(restarts + 1):
        T_start = T0
        if attempt:
            noise = torch.rand(6, generator=generator, dtype=torch.float64) * 2 - 1
            noise[:3] *= restart_m
            noise[3:] *= math.radians(restart_deg)
            with torch.no_grad():
                T_start = Se3.exp(noise[None]).matrix()[0] @ T0
        T, history = _ascend(objs, T_start, objective, scales, steps_per_scale, lr)
        with torch.no_grad():
            candidates.append((float(_total(objs, T.float(), objective, scales[-1])), T, history))
    best_score, best_T, history = max(candidates, key=lambda c: c[0])
    if best_score < initial:  # every run ended below the start (e.g. drifted off the image): keep the start
        best_score, best_T = initial, T0
    spread_deg = spread_m = 0.0
    for _, T_a, _ in candidates:
        for _, T_b, _ in candidates:
            angle = float(geodesic_error(T_a[:3, :3], T_b[:3, :3]))
            spread_deg, spread_m = max(spread_deg, angle), max(spread_m, float((T_a[:3, 3] - T_b[:3, 3]).norm()))
    with torch.no_grad():
        curvature = _curvature(objs, best_T, objective, scales[-1])
    return RefineResult(
        best_T.to(T_init.dtype),
        best_score,
        initial,
        curvature,
        spread_deg,
        spread_m,
        time.perf_counter() - start,
        history,
    )


class PerFrameRefinement:
    """A network followed by :func:`refine` of every frame on its own: the same ``calibrate()`` as the network.

    For data where every frame may have its own extrinsic (the simulated test set, a rig that moves): the network's
    estimate brings the pose into the basin of the training-free objective, which then sharpens it on that frame
    alone. Where frames share one extrinsic, :func:`calibrate_and_refine` over all of them is better conditioned.

    Args:
        model: object with ``calibrate(image, pts, K, T_init, lengths=None) -> T_cam_lidar`` (a
            :class:`kcalib.CalibDNN` or :class:`kcalib.Cascade`), or ``None`` to refine from ``T_init`` itself
            (refinement alone, the baseline that shows what the network adds).
        refine_kwargs: passed to :func:`refine` (``objective``, ``scales``, ``steps_per_scale``, ...).

    Example:
        >>> pipeline = PerFrameRefinement(None, objective="nmi", scales=(2.0,), steps_per_scale=2)  # no network
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(400, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> pipeline.calibrate(torch.rand(3, 64, 128), pts, K, torch.eye(4)).shape
        torch.Size([4, 4])
    """

    def __init__(self, model: Calibrator | None, **refine_kwargs: object) -> None:
        if model is not None and not isinstance(model, Calibrator):
            raise TypeError(f"model must have a calibrate() method or be None, got {type(model).__name__}")
        objective = refine_kwargs.get("objective", "nmi")
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        self.model = model
        self.refine_kwargs = refine_kwargs

    def calibrate(
        self,
        image: torch.Tensor,
        pts: torch.Tensor,
        K: torch.Tensor,
        T_init: torch.Tensor,
        lengths: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Network estimate, then per-frame refinement; shapes as :meth:`kcalib.CalibDNN.calibrate`.

        Each batch item is refined on its own image and its own ``lengths[b]`` points, at the size given.

        Args:
            image: RGB ``(B, 3, H, W)`` or ``(3, H, W)`` in ``[0, 1]``.
            pts: LiDAR points ``(B, N, 4)`` or ``(N, 4)`` (x, y, z, intensity; the NMI objective uses the intensity).
            K: camera matrices ``(B, 3, 3)`` or ``(3, 3)`` of the given image.
            T_init: initial extrinsics ``(B, 4, 4)`` or ``(4, 4)``.
            lengths: valid points per padded cloud ``(B,)`` (a scalar for unbatched input).

        Returns:
            Refined ``T_cam_lidar`` (LiDAR -> camera) ``(B, 4, 4)`` (``(4, 4)`` for unbatched input).
        """
        unbatched = isinstance(image, torch.Tensor) and image.dim() == 3
        if unbatched:
            image, pts, K, T_init = image[None], pts[None], K[None], T_init[None]
            lengths = lengths.reshape(1) if lengths is not None else None
        if self.model is None:
            T_net = T_init
        else:
            T_net = self.model.calibrate(image, pts, K, T_init, lengths=lengths)  # type: ignore[attr-defined]
        refined = []
        for b in range(T_net.shape[0]):
            count = int(lengths[b]) if lengths is not None else pts.shape[1]
            frame = Frame(image[b], pts[b, :count], K[b], T_net[b], name=f"batch item {b}")
            refined.append(refine([frame], T_net[b], **self.refine_kwargs).T_cam_lidar)  # type: ignore[arg-type]
        T = torch.stack(refined)
        return T[0] if unbatched else T


def calibrate_and_refine(
    model: Calibrator, frames: Sequence[Frame], T_init: torch.Tensor, **refine_kwargs: object
) -> RefineResult:
    """Run a network on every frame, then :func:`refine` over all ``frames`` (which share the extrinsic).

    The network (a :class:`kcalib.CalibDNN` or :class:`kcalib.Cascade`, anything with ``calibrate``) runs on every
    frame; refinement starts from the per-frame estimate with the best objective, which is robust to the network
    failing on some frames.

    Args:
        model: object with ``calibrate(image, points, K, T_init) -> T_cam_lidar``.
        frames: frames of one rig (their own ``T_cam_lidar`` is ignored).
        T_init: ``(4, 4)`` initial extrinsic (LiDAR -> camera).
        refine_kwargs: passed to :func:`refine` (``objective``, ``restarts``, ...).
    """
    objs = _prepared(frames)
    estimates = [model.calibrate(o.frame.image, o.frame.points, o.frame.camera, T_init) for o in objs]  # type: ignore[attr-defined]
    objective = str(refine_kwargs.get("objective", "nmi"))
    start = max(estimates, key=lambda T: score_frames(objs, T, objective))
    return refine(objs, start, **refine_kwargs)  # type: ignore[arg-type]

"""The local search's moves in se(3) about one extrinsic, each scored in batches by a :class:`RigObjective`.

:func:`kcalib.refine.calibrate_rig` runs them from its winning candidate (see :mod:`kcalib.refine.search`):

- :func:`cross_entropy_stage`: a population of corrections about a mean, the best quarter kept, mean and spread
  refit; :func:`local_search` runs the coarse-to-fine :class:`SearchStage` schedule with it.
- :func:`hold_translation`: translation axes set back to a pose's value and the rest searched again.
- :func:`forward_on_all_points`: the forward translation (camera z) alone on a 1-cm grid.
- :func:`walk_ridges`: a 2-D grid over each lateral pair that trades a shift for a turn (:class:`RidgeWalk`).

Corrections ``xi = (rho, omega)`` are camera-frame translation then rotation vector, applied as ``exp(xi) @ T``
(:func:`kcalib.refine.landscape.perturb`) or with the translation alone added (:func:`decoupled`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from kornia.geometry.liegroup import Se3

from kcalib.refine.landscape import AXES, perturb
from kcalib.refine.rig_objective import RigObjective


@dataclass(frozen=True)
class SearchStage:
    """One level of the coarse-to-fine search.

    Attributes:
        blur_px: image blur of the level, pixels.
        rot_deg, trans_m: initial spread (standard deviation) of the population, per axis.
        generations: cross-entropy iterations.
        population: poses scored per iteration.
        coarse: score on the point subset (fast) instead of every point.
    """

    blur_px: float
    rot_deg: float
    trans_m: float
    generations: int
    population: int
    coarse: bool


TRANSLATION_AXES = ("tx", "ty", "tz")

DEFAULT_STAGES = (
    SearchStage(4.0, 1.0, 0.05, 12, 48, coarse=False),
    SearchStage(2.0, 0.4, 0.03, 10, 32, coarse=False),
    SearchStage(1.0, 0.15, 0.015, 8, 24, coarse=False),
)
"""From within about 2 deg / 10 cm of the truth to the final answer (tuned on KITTI training 000001-000005 only).
From farther the objective has no funnel (see the module docstring): a network's estimate must bring it there."""

SECOND_PASS = SearchStage(1.0, 0.15, 0.015, 8, 24, coarse=False)
"""With 3 or more frames, the search of the five axes other than Z on the range split once Z is placed on all points
and the ridges walked (see :func:`kcalib.refine.calibrate_rig`'s ``second_pass``): the last stage's spread and size."""


@dataclass(frozen=True)
class RidgeWalk:
    """A grid over each pair of axes that trade off, the other axes held: a jump along the ridge to its best point.

    Attributes:
        reach_m, reach_deg: half-width of the grid along the translation and the rotation axis of a pair.
        steps: grid points on each side of the centre (``2 * steps + 1`` per axis).
    """

    reach_m: float
    reach_deg: float
    steps: int

    def __post_init__(self) -> None:
        if not (self.reach_m > 0 and self.reach_deg > 0):
            raise ValueError(f"reach_m and reach_deg must be > 0, got {self.reach_m} and {self.reach_deg}")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")


LATERAL_RIDGES = (("ty", "rx"), ("tx", "ry"))
"""The pairs of :data:`kcalib.refine.landscape.PAIRS` the ridge walk crosses, in order (Z is placed on all points
instead); the vertical one first: the development misses lay mostly along it."""

RIDGE_WALK = RidgeWalk(0.08, 0.4, 8)
"""With 3 or more frames, the grids the search crosses the lateral ridges with once Z is placed (see
:func:`kcalib.refine.calibrate_rig`'s ``ridge_walk``): 17 x 17 poses a pair, 1 cm by 0.05 deg."""


def decoupled(T: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """Apply corrections with the translation added alone: ``[exp(omega) R | t + rho]`` for each ``xi = (rho, omega)``.

    Unlike :func:`~kcalib.refine.landscape.perturb` (``exp(xi) @ T``), a turn does not move the translation, so an axis
    held at zero in ``rho`` keeps ``T``'s value.

    Args:
        T: ``(4, 4)`` extrinsic ``T_cam_lidar`` (LiDAR -> camera).
        xi: ``(P, 6)`` camera-frame translations (m) then rotation vectors (rad).

    Returns:
        ``(P, 4, 4)`` float32 poses, without gradients.

    Example:
        >>> T = torch.eye(4)
        >>> T[:3, 3] = torch.tensor([0.1, 0.0, 0.0])
        >>> decoupled(T, torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.5, 0.0]]))[0, :3, 3]  # turned, not moved
        tensor([0.1000, 0.0000, 0.0000])
    """
    with torch.no_grad():
        out = T.double().expand(len(xi), 4, 4).clone()
        rotation = Se3.exp(torch.cat([torch.zeros_like(xi[:, :3]), xi[:, 3:]], 1).double()).matrix()[:, :3, :3]
        out[:, :3, :3] = rotation @ out[:, :3, :3]
        out[:, :3, 3] += xi[:, :3].double()
        return out.float()


def correction_between(T_from: torch.Tensor, T_to: torch.Tensor) -> torch.Tensor:
    """Return the correction ``xi (6,)`` float64 with ``exp(xi) @ T_from = T_to`` (see ``perturb``).

    ``T_from`` and ``T_to`` are ``(4, 4)`` extrinsics ``T_cam_lidar`` (LiDAR -> camera); ``xi`` is the se(3) vector,
    translation part (m) then the camera-frame rotation vector (rad): the coordinates the search bounds and moves in.

    Example:
        >>> xi = torch.tensor([[0.1, 0.0, 0.0, 0.0, 0.2, 0.0]])
        >>> torch.allclose(correction_between(torch.eye(4), perturb(torch.eye(4), xi)[0]), xi.double()[0], atol=1e-6)
        True
    """
    return Se3.from_matrix((T_to.double() @ torch.linalg.inv(T_from.double()))[None]).log()[0].detach()


def within_reach(T: torch.Tensor, T_start: torch.Tensor, bound: torch.Tensor, held: Sequence[str] = ()) -> torch.Tensor:
    """``T (4, 4)`` moved into the box ``bound (6,)`` about ``T_start (4, 4)``, as the search bounds its poses.

    Both are ``T_cam_lidar`` (LiDAR -> camera). Each axis of :func:`correction_between` ``(T_start, T)`` is clamped
    to ``bound`` (metres, then radians); a pose inside the box is returned as it is. In those se(3) coordinates a
    turn moves the translation too, so the translation axes in ``held`` (``"tx"``, ``"ty"``, ``"tz"``, camera frame)
    are set back to ``T_start``'s after the clamp. Returns ``(4, 4)`` float32.

    Example:
        >>> box = torch.tensor([0.1, 0.1, 0.1, 0.05, 0.05, 0.05], dtype=torch.float64)
        >>> far = perturb(torch.eye(4), torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.2, 0.0]]))[0]
        >>> moved = within_reach(far, torch.eye(4), box)
        >>> round(float(correction_between(torch.eye(4), moved)[4]), 3)
        0.05
    """
    xi = correction_between(T_start, T)
    bound = bound.double()
    if bool((xi.abs() <= bound).all()):
        return T.float()
    clamped = perturb(T_start, torch.maximum(torch.minimum(xi, bound), -bound)[None])[0]
    for axis in held:
        index = TRANSLATION_AXES.index(axis)
        clamped[index, 3] = T_start[index, 3]
    return clamped


def cross_entropy_stage(
    objective: RigObjective,
    T_start: torch.Tensor,
    mean: torch.Tensor,
    stage: SearchStage,
    bound: torch.Tensor,
    generator: torch.Generator,
    elite_fraction: float = 0.25,
    free: torch.Tensor | None = None,
    poses=perturb,
) -> tuple[torch.Tensor, float]:
    """Search ``poses(T_start, xi)`` with ``|xi| <= bound`` from ``mean``; return the best ``xi`` and its score.

    Args:
        objective: scores ``(P, 4, 4)`` poses ``T_cam_lidar`` (LiDAR -> camera) per frame; the mean over frames is
            maximised at ``stage.blur_px``.
        T_start: ``(4, 4)`` the pose the corrections apply to.
        mean: ``(6,)`` float64 first mean correction (camera-frame translation in m, rotation vector in rad).
        stage: spread, generations and population.
        bound: ``(6,)`` float64 largest correction per axis.
        generator: the random draws.
        elite_fraction: share of each population that refits the mean and spread.
        free: ``(6,)`` 1 for the axes that may move, 0 for those that stay (``None``: all move).
        poses: how a correction applies (:func:`~kcalib.refine.landscape.perturb` or :func:`decoupled`).

    Returns:
        The best ``xi (6,)`` seen (the first mean is always scored) and its mean score.
    """
    spread = torch.tensor([stage.trans_m] * 3 + [math.radians(stage.rot_deg)] * 3, dtype=torch.float64)
    if free is not None:
        spread = spread * free
    best_xi, best = mean.clone(), -math.inf
    elite_count = max(2, int(stage.population * elite_fraction))
    for _ in range(stage.generations):
        xi = mean + spread * torch.randn(stage.population, 6, generator=generator, dtype=torch.float64)
        xi = torch.maximum(torch.minimum(xi, bound), -bound)
        xi[0] = best_xi  # the best so far (the stage's start at first) is always in the population
        with torch.no_grad():
            values = objective.scores(poses(T_start, xi), stage.blur_px).mean(1).double()
        order = values.argsort(descending=True)
        if float(values[order[0]]) > best:
            best, best_xi = float(values[order[0]]), xi[order[0]].clone()
        elite = xi[order[:elite_count]]
        mean = elite.mean(0)
        spread = 0.5 * spread + 0.5 * elite.std(0).clamp_min(1e-6)
        if free is not None:
            spread = spread * free
    return best_xi, best


def local_search(
    fine: RigObjective,
    coarse: RigObjective,
    T_start: torch.Tensor,
    xi: torch.Tensor,
    stages: Sequence[SearchStage],
    bound: torch.Tensor,
    generator: torch.Generator,
) -> tuple[torch.Tensor, list[float]]:
    """Run the cross-entropy stages from ``xi (6,)`` about ``T_start (4, 4)``; return the final ``xi`` and each score.

    Each stage scores on ``coarse`` or ``fine`` (:attr:`SearchStage.coarse`) with the occlusion seen from where it
    starts; ``bound (6,)`` limits the corrections. Returns the final ``xi (6,)`` and the best mean score after each
    stage.
    """
    history = []
    for stage in stages:
        objective = coarse if stage.coarse else fine
        objective.set_reference(perturb(T_start, xi[None])[0])
        xi, value = cross_entropy_stage(objective, T_start, xi, stage, bound, generator)
        history.append(value)
    return xi, history


def hold_translation(
    fine: RigObjective,
    T: torch.Tensor,
    T_start: torch.Tensor,
    axes: Sequence[str],
    stage: SearchStage,
    bound: torch.Tensor,
    generator: torch.Generator,
) -> torch.Tensor:
    """``T (4, 4)`` with the translation ``axes`` set back to ``T_start``'s, and the rest searched again around it.

    ``axes`` are ``"tx"``, ``"ty"``, ``"tz"`` (camera frame); the other axes move by one ``stage`` on ``fine``
    (:func:`decoupled` corrections within ``2 * bound``, ``(6,)``). ``T`` and ``T_start (4, 4)`` are
    ``T_cam_lidar`` (LiDAR -> camera).
    """
    free = torch.ones(6, dtype=torch.float64)
    T = T.clone()
    for axis in axes:
        index = TRANSLATION_AXES.index(axis)
        T[index, 3] = T_start[index, 3]
        free[index] = 0.0
    fine.set_reference(T)
    xi, _ = cross_entropy_stage(
        fine, T, torch.zeros(6, dtype=torch.float64), stage, 2 * bound, generator, free=free, poses=decoupled
    )
    return decoupled(T, xi[None])[0]


def forward_on_all_points(
    objective: RigObjective, T: torch.Tensor, blur_px: float, reach_m: float = 0.1, step_m: float = 0.01
) -> torch.Tensor:
    """``T (4, 4)`` with its forward translation (camera z) at the best of a grid within ``reach_m``, the rest held.

    ``T`` is ``T_cam_lidar`` (LiDAR -> camera); the grid is ``step_m`` apart and applied as ``exp(xi) @ T``.
    ``objective`` scores all points as one (no range split), with the occlusion seen from ``T``.
    """
    steps = round(reach_m / step_m)
    xi = torch.zeros(2 * steps + 1, 6, dtype=torch.float64)
    xi[:, 2] = torch.arange(-steps, steps + 1, dtype=torch.float64) * step_m
    return _best_of(objective, T, xi, blur_px)


def _best_of(objective: RigObjective, T: torch.Tensor, xi: torch.Tensor, blur_px: float) -> torch.Tensor:
    """Return the best pose ``exp(xi) @ T`` (``xi (P, 6)``) by the mean score, occlusion seen from ``T (4, 4)``."""
    poses = perturb(T, xi)
    objective.set_reference(T)
    with torch.no_grad():
        values = objective.scores(poses, blur_px).mean(1)
    return poses[int(values.argmax())]


def walk_ridges(objective: RigObjective, T: torch.Tensor, blur_px: float, walk: RidgeWalk) -> torch.Tensor:
    """``T (4, 4)`` moved to the best pose of a 2-D grid over each of :data:`LATERAL_RIDGES` in turn, the rest held.

    ``T`` is ``T_cam_lidar`` (LiDAR -> camera); each grid point is applied as ``exp(xi) @ T`` (camera axes) and
    scored at ``blur_px``.

    A sideways shift traded for a turn scores nearly the same along a ridge, so a local search that entered it at
    the wrong place stays there; the grid spans the ridge at once. ``objective`` scores with the occlusion seen from
    the grid's centre; the centre is on the grid, so the walk never lowers the score it is judged by.

    Example:
        >>> from kcalib.data import Frame
        >>> g = torch.Generator().manual_seed(0)
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(2000, 4, generator=g) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2, -1, 5, 0])
        >>> objective = RigObjective([Frame(torch.rand(3, 64, 128, generator=g), pts, K, torch.eye(4))], torch.eye(4))
        >>> walked = walk_ridges(objective, torch.eye(4), 1.0, RidgeWalk(0.02, 0.2, 2))
        >>> walked.shape, bool(objective.scores(walked, 1.0) >= objective.scores(torch.eye(4), 1.0))
        (torch.Size([4, 4]), True)
    """
    shifts = torch.linspace(-walk.reach_m, walk.reach_m, 2 * walk.steps + 1, dtype=torch.float64)
    turn = math.radians(walk.reach_deg)
    turns = torch.linspace(-turn, turn, 2 * walk.steps + 1, dtype=torch.float64)
    grid = torch.cartesian_prod(shifts, turns)
    for shift_axis, turn_axis in LATERAL_RIDGES:
        xi = torch.zeros(len(grid), 6, dtype=torch.float64)
        xi[:, AXES.index(shift_axis)] = grid[:, 0]
        xi[:, AXES.index(turn_axis)] = grid[:, 1]
        T = _best_of(objective, T, xi, blur_px)
    return T

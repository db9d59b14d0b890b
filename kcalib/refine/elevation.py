"""Is the LiDAR's own elevation off? The rig score against an elevation offset of every beam, the pose refitted.

Beams that sit too low lower the whole scan like a cone (:func:`kcalib.geometry.raise_elevation`). Cameras that look
every way cannot absorb that with one rigid extrinsic: their calibration comes out shifted vertically and tilted,
and a sweep of the offset at that compensated pose finds nothing (on the nuScenes keyframe its peak stayed at 0).
So each offset is scored at its own best pose: the frames' points are raised by it, and the extrinsic is searched
again near the given one. One camera looking forward takes most of an offset as a pitch, and the profile is flat.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from kcalib._checks import check_transform
from kcalib.data.frame import Frame
from kcalib.geometry.lidar import raise_elevation
from kcalib.refine.acceptance import significantly_better
from kcalib.refine.landscape import perturb
from kcalib.refine.local_search import SearchStage, cross_entropy_stage
from kcalib.refine.rig_objective import RigObjective, cues_for, rig_mounts

PROFILE_STAGE = SearchStage(1.0, 0.2, 0.02, generations=6, population=32, coarse=False)
"""The search at each offset: a short cross-entropy search at 1 px of blur about the given extrinsic."""


@dataclass
class ElevationProfile:
    """The rig score against the LiDAR's elevation offset.

    Attributes:
        degrees: the offsets tried, ascending.
        scores: the best mean score over frames at each offset (the pose searched again for each).
        poses: ``(len(degrees), 4, 4)`` the extrinsic found at each offset (for points raised by it).
        best_deg: the offset that scores highest.
        significant: whether the best offset beats no offset by more than one standard error of the paired
            per-frame gains (3 or more frames; with fewer, ``False``).
    """

    degrees: list[float]
    scores: list[float]
    poses: torch.Tensor
    best_deg: float
    significant: bool

    @property
    def gains(self) -> list[float]:
        """Each offset's score minus the score at no offset."""
        none = self.scores[self.degrees.index(0.0)]
        return [score - none for score in self.scores]

    @property
    def gain(self) -> float:
        """Score at the best offset minus the score at no offset."""
        return self.gains[self.degrees.index(self.best_deg)]

    def to_dict(self) -> dict:
        """Return a JSON-ready record."""
        return {
            "degrees": self.degrees,
            "scores": self.scores,
            "best_deg": self.best_deg,
            "gain": self.gain,
            "significant": self.significant,
        }


def elevation_profile(
    frames: Sequence[Frame],
    T_cam_lidar: torch.Tensor,
    mounts: torch.Tensor | None = None,
    degrees: Sequence[float] = tuple(round(0.1 * k, 1) for k in range(-6, 7)),
    stage: SearchStage = PROFILE_STAGE,
    max_rot_deg: float = 1.5,
    max_trans_m: float = 0.1,
    seed: int = 0,
) -> ElevationProfile:
    """Score the rig at each elevation offset of the LiDAR's beams, each at its own best extrinsic.

    Args:
        frames: frames of one rig (as for :func:`kcalib.refine.calibrate_rig`), points ``(N, 4)`` in the LiDAR
            frame with z up.
        T_cam_lidar: ``(4, 4)`` the extrinsic to search about, LiDAR -> camera (``p_cam = T @ p_lidar``; the
            reference camera's with ``mounts``), e.g. a rig calibration.
        mounts: ``(F, 4, 4)`` for cameras of one rig (:func:`kcalib.refine.camera_rig`); ``None``: one camera.
        degrees: the offsets to try; must include 0.
        stage: the search at each offset (the same random draws for every offset, so the profile is smooth).
        max_rot_deg, max_trans_m: how far from ``T_cam_lidar`` the search may go, per axis.
        seed: seed of the search.

    Returns:
        :class:`ElevationProfile`. A significant best offset other than 0 means the scan fits the images better
        raised by it: calibrate again with the points raised (``--lidar-elevation``).

    Example:
        >>> from kcalib.data import SimulatorConfig, SyntheticFrames
        >>> frame = SyntheticFrames(1, seed=3, config=SimulatorConfig(image_size=(60, 200), focal=120.0, beams=16))[0]
        >>> small = SearchStage(1.0, 0.2, 0.02, generations=1, population=4, coarse=False)
        >>> profile = elevation_profile([frame], frame.T_cam_lidar, degrees=(-0.2, 0.0, 0.2), stage=small)
        >>> profile.degrees, profile.significant  # one frame: no standard error over frames
        ([-0.2, 0.0, 0.2], False)
    """
    degrees = sorted(float(d) for d in degrees)
    if 0.0 not in degrees:
        raise ValueError(f"degrees must include 0 (the scan as it is), got {degrees}")
    if len(frames) == 0:
        raise ValueError("frames is empty")
    check_transform(T_cam_lidar, "T_cam_lidar")
    if T_cam_lidar.shape != (4, 4):
        raise ValueError(f"T_cam_lidar must be one (4, 4) transform, got {tuple(T_cam_lidar.shape)}")
    mounts = rig_mounts(mounts, len(frames))
    T = T_cam_lidar.detach().float()
    bound = torch.tensor([max_trans_m] * 3 + [math.radians(max_rot_deg)] * 3, dtype=torch.float64)
    scores, poses, per_frame = [], [], []
    cues = cues_for(frames)
    for delta in degrees:
        raised = [dataclasses.replace(f, points=raise_elevation(f.points, delta)) for f in frames]
        objective = RigObjective(raised, T, margin_deg=4.0, seed=seed, mounts=mounts, cues=cues)
        generator = torch.Generator().manual_seed(seed)
        xi, best = cross_entropy_stage(objective, T, torch.zeros(6, dtype=torch.float64), stage, bound, generator)
        pose = perturb(T, xi[None])[0]
        with torch.no_grad():
            per_frame.append(objective.scores(pose, stage.blur_px))
        scores.append(float(best))
        poses.append(pose)
    best_index = max(range(len(degrees)), key=scores.__getitem__)
    zero = degrees.index(0.0)
    significant = (
        len(frames) >= 3
        and best_index != zero
        and significantly_better(per_frame[best_index], per_frame[zero], errors=1.0)
    )
    return ElevationProfile(degrees, scores, torch.stack(poses), degrees[best_index], bool(significant))

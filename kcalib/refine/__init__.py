"""Training-free calibration of a rig from several frames: objectives, search, refinement and the health check."""

from kcalib.refine.elevation import ElevationProfile, elevation_profile
from kcalib.refine.landscape import (
    AXES,
    CheckTolerances,
    Landscape,
    check_objective,
    frames_needed,
    health_check,
    landscape,
)
from kcalib.refine.local_search import DEFAULT_STAGES, RidgeWalk, SearchStage
from kcalib.refine.objectives import OBJECTIVES, edge_alignment, prepare_frame, score
from kcalib.refine.plausibility import column_coverage, implausible_extrinsic, lidar_up_in_camera
from kcalib.refine.refine import PerFrameRefinement, RefineResult, calibrate_and_refine, refine, score_frames
from kcalib.refine.rig_objective import RigObjective, camera_rig, reflectance_bins
from kcalib.refine.search import RigCalibration, calibrate_rig, cameras_look_around, rotation_grid

__all__ = [
    "AXES",
    "CheckTolerances",
    "DEFAULT_STAGES",
    "ElevationProfile",
    "Landscape",
    "RidgeWalk",
    "RigCalibration",
    "RigObjective",
    "SearchStage",
    "calibrate_rig",
    "camera_rig",
    "cameras_look_around",
    "check_objective",
    "column_coverage",
    "elevation_profile",
    "frames_needed",
    "health_check",
    "implausible_extrinsic",
    "landscape",
    "lidar_up_in_camera",
    "reflectance_bins",
    "rotation_grid",
    "OBJECTIVES",
    "PerFrameRefinement",
    "RefineResult",
    "calibrate_and_refine",
    "edge_alignment",
    "prepare_frame",
    "refine",
    "score",
    "score_frames",
]

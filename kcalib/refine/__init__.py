"""Training-free, multi-frame refinement of an extrinsic (edge alignment, soft-rasterized edges, NMI)."""

from kcalib.refine.evaluate import RefineReport, evaluate_refinement, group_by_calibration
from kcalib.refine.objectives import OBJECTIVES, lidar_edge_points, prepare_frame, score
from kcalib.refine.refine import PerFrameRefinement, RefineResult, calibrate_and_refine, refine, score_frames

__all__ = [
    "OBJECTIVES",
    "PerFrameRefinement",
    "RefineReport",
    "RefineResult",
    "calibrate_and_refine",
    "evaluate_refinement",
    "group_by_calibration",
    "lidar_edge_points",
    "prepare_frame",
    "refine",
    "score",
    "score_frames",
]

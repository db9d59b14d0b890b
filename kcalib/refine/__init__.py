"""Training-free, multi-frame refinement of an extrinsic (edge alignment, soft-rasterized edges, NMI)."""

from kcalib.refine.objectives import OBJECTIVES, lidar_edge_points, prepare_frame, score
from kcalib.refine.refine import RefineResult, refine

__all__ = ["OBJECTIVES", "RefineResult", "lidar_edge_points", "prepare_frame", "refine", "score"]

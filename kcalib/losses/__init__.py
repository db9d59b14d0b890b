"""Losses of CalibDNN."""

from kcalib.losses.calib import CalibLoss, depth_map_loss, point_cloud_loss, transformation_loss
from kcalib.losses.chamfer import chamfer_distance, nearest_neighbor_indices

__all__ = [
    "CalibLoss",
    "chamfer_distance",
    "depth_map_loss",
    "nearest_neighbor_indices",
    "point_cloud_loss",
    "transformation_loss",
]

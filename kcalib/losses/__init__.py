"""Losses of CalibDNN."""

from kcalib.losses.chamfer import chamfer_distance, nearest_neighbor_indices

__all__ = ["chamfer_distance", "nearest_neighbor_indices"]

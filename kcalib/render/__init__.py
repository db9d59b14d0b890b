"""Depth-map rendering of LiDAR points: a hard z-buffer and a soft differentiable splatting rasterizer."""

from kcalib.render.splat import SoftSplatRasterizer, soft_depth_map
from kcalib.render.zbuffer import densify_depth, depth_map

__all__ = ["SoftSplatRasterizer", "densify_depth", "depth_map", "soft_depth_map"]

"""Depth-map rendering of LiDAR points (a hard z-buffer, a soft differentiable splatting rasterizer) and edges."""

from kcalib.render.edges import image_edges, lidar_edge_points
from kcalib.render.splat import SoftSplatRasterizer, soft_depth_map
from kcalib.render.zbuffer import densify_depth, depth_map, window_max, window_min

__all__ = [
    "SoftSplatRasterizer",
    "densify_depth",
    "depth_map",
    "image_edges",
    "lidar_edge_points",
    "soft_depth_map",
    "window_max",
    "window_min",
]

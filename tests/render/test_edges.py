import math

import pytest
import torch

from kcalib.render import image_edges, lidar_edge_points


def test_lidar_edge_points_are_near_side_of_jumps():
    # Two walls: a near one at 5 m covering azimuths [-10, 10] deg, a far one at 20 m elsewhere.
    az = torch.deg2rad(torch.linspace(-30, 30, 601))
    el = torch.deg2rad(torch.linspace(-5, 5, 8))
    A, E = torch.meshgrid(az, el, indexing="ij")
    rng = torch.where(A.abs() <= math.radians(10), torch.tensor(5.0), torch.tensor(20.0))
    pts = torch.stack([rng * E.cos() * A.cos(), rng * E.cos() * A.sin(), rng * E.sin()], -1).reshape(-1, 3)
    edges = lidar_edge_points(pts, beams=8, columns=3600)
    assert len(edges) > 0 and torch.allclose(edges.norm(dim=1), torch.tensor(5.0), atol=1e-4)


def test_image_edges_find_a_step_and_not_a_flat_image():
    image = torch.zeros(2, 3, 16, 16)
    image[0, :, :, 8:] = 1.0
    edges = image_edges(image)
    assert edges[0, 0, 4:12, 7:9].any(dim=1).all() and not edges[0, 0, :, :5].any()
    assert not edges[1].any()


def test_edge_inputs_are_checked():
    with pytest.raises(ValueError, match="image must have shape"):
        image_edges(torch.zeros(3, 4, 4))

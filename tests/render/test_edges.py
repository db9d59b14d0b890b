import pytest
import torch

from kcalib.render import depth_edges, image_edges


def test_depth_edges_mark_the_near_side_of_a_discontinuity():
    depth = torch.zeros(1, 1, 20, 20)
    depth[..., :, :10] = 5.0  # a wall 5 m away on the left, the background 30 m on the right
    depth[..., :, 10:] = 30.0
    edges = depth_edges(depth, window=5)[0, 0]
    assert edges[:, 8:10].all() and not edges[:, :7].any()  # within 2 px of the jump, on the near side only
    assert not edges[:, 10:].any()
    depth[..., :, 10:] = 5.5  # a 0.5 m step is below min_jump_m (1 m): no edge
    assert not depth_edges(depth, window=5).any()
    far = torch.zeros(1, 1, 5, 5)
    far[..., 2, 1], far[..., 2, 3] = 40.0, 47.0  # 7 m at 40 m is below 20 % of the depth
    assert not depth_edges(far, window=3).any()


def test_image_edges_find_a_step_and_not_a_flat_image():
    image = torch.zeros(2, 3, 16, 16)
    image[0, :, :, 8:] = 1.0
    edges = image_edges(image)
    assert edges[0, 0, 4:12, 7:9].any(dim=1).all() and not edges[0, 0, :, :5].any()
    assert not edges[1].any()


def test_edge_inputs_are_checked():
    with pytest.raises(ValueError, match=r"depth must have shape \(B, 1, H, W\)"):
        depth_edges(torch.zeros(1, 4, 4))
    with pytest.raises(ValueError, match="window must be an odd"):
        depth_edges(torch.zeros(1, 1, 4, 4), window=4)
    with pytest.raises(ValueError, match="image must have shape"):
        image_edges(torch.zeros(3, 4, 4))

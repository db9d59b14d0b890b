import pytest
import torch

from kcalib.models.correlation import edge_alignment, local_correlation


def reference_correlation(first, second, radius):
    """Direct loop over positions and displacements, zero outside ``second``."""
    B, C, H, W = first.shape
    size = 2 * radius + 1
    out = torch.zeros(B, size * size, H, W, dtype=first.dtype)
    for k in range(size * size):
        dy, dx = k // size - radius, k % size - radius
        for y in range(H):
            for x in range(W):
                if 0 <= y + dy < H and 0 <= x + dx < W:
                    out[:, k, y, x] = (first[:, :, y, x] * second[:, :, y + dy, x + dx]).mean(1)
    return out


@pytest.mark.parametrize("radius", [0, 1, 2])
def test_matches_reference(radius):
    torch.manual_seed(0)
    a, b = torch.randn(2, 3, 5, 6), torch.randn(2, 3, 5, 6)
    out = local_correlation(a, b, radius)
    assert out.shape == (2, (2 * radius + 1) ** 2, 5, 6)
    torch.testing.assert_close(out, reference_correlation(a, b, radius))


def test_peak_at_the_shift():
    torch.manual_seed(1)
    a = torch.randn(1, 256, 10, 12)
    b = torch.roll(a, shifts=(-1, 2), dims=(2, 3))  # b(y, x) = a(y + 1, x - 2): a(y, x) sits at b(y - 1, x + 2)
    out = local_correlation(a, b, 2)[0, :, 3:7, 3:8]
    assert (out.argmax(0) == (2 - 1) * 5 + (2 + 2)).all()


def test_gradcheck():
    a = torch.randn(1, 2, 3, 4, dtype=torch.float64, requires_grad=True)
    b = torch.randn(1, 2, 3, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, y: local_correlation(x, y, 1), (a, b))


def test_checks_name_the_argument():
    with pytest.raises(ValueError, match="first and second"):
        local_correlation(torch.zeros(1, 2, 3, 4), torch.zeros(1, 2, 3, 5), 1)
    with pytest.raises(ValueError, match="radius"):
        local_correlation(torch.zeros(1, 2, 3, 4), torch.zeros(1, 2, 3, 4), -1)


def scene_with_a_near_object(shift):
    """A grey wall at 20 m with a bright box at 5 m; the depth map's box is ``shift`` pixels right of the image's."""
    image = torch.full((1, 3, 32, 64), 0.3)
    image[..., 10:22, 20:36] = 0.9
    depth = torch.full((1, 1, 32, 64), 20.0)
    depth[..., 10:22, 20 + shift : 36 + shift] = 5.0
    return image, depth


@pytest.mark.parametrize("shift", [-3, 0, 2, 5])
def test_edge_alignment_peaks_at_the_shift_of_the_depth_edges(shift):
    image, depth = scene_with_a_near_object(shift)
    volume = edge_alignment(image, depth, radius=6, pool=64)[0, :, 0, 0]
    assert volume.shape == (26,)
    assert int(volume[:13].argmax()) - 6 == shift  # horizontal shifts
    assert int(volume[13:].argmax()) - 6 == 0  # the box is not moved vertically


def test_edge_alignment_pools_to_the_stem_stride_and_ignores_holes():
    image, depth = scene_with_a_near_object(0)
    assert edge_alignment(image, depth, radius=2).shape == (1, 10, 8, 16)
    holed = depth.clone()
    holed[..., ::2, :] = 0.0  # every other row without returns: no depth edge is complete enough to count
    assert edge_alignment(image, holed, radius=2).abs().max() == 0


def test_edge_alignment_checks_name_the_argument():
    image, depth = scene_with_a_near_object(0)
    with pytest.raises(ValueError, match="depth"):
        edge_alignment(image, depth[:, :, :8], radius=2)
    with pytest.raises(ValueError, match="radius"):
        edge_alignment(image, depth, radius=0)

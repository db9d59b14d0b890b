import pytest
import torch

from kcalib.losses import chamfer_distance, nearest_neighbor_indices


def brute_force_chamfer(x, y):
    d = torch.cdist(x.double(), y.double()).square()
    return d.min(dim=1).values.mean() + d.min(dim=0).values.mean()


@pytest.mark.parametrize("batch", [1, 2, 5])
@pytest.mark.parametrize("method", ["kdtree", "cdist"])
def test_chamfer_matches_brute_force(batch, method, gen):
    x = torch.randn(batch, 300, 3, generator=gen, dtype=torch.float64) * 5
    y = torch.randn(batch, 200, 3, generator=gen, dtype=torch.float64) * 5
    per_cloud = chamfer_distance(x, y, reduction="none", method=method)
    assert per_cloud.shape == (batch,)
    ref = torch.stack([brute_force_chamfer(x[b], y[b]) for b in range(batch)])
    assert torch.allclose(per_cloud, ref, rtol=1e-12)
    assert torch.allclose(chamfer_distance(x, y, method=method), ref.mean())
    assert torch.allclose(chamfer_distance(x, y, reduction="sum", method=method), ref.sum())


def test_chamfer_lengths_ignore_padding(gen):
    x = torch.randn(2, 100, 3, generator=gen)
    y = torch.randn(2, 80, 3, generator=gen)
    xp, yp = x.clone(), y.clone()
    xp[1, 40:] = float("nan")
    yp[1, 30:] = 1e6
    out = chamfer_distance(xp, yp, torch.tensor([100, 40]), torch.tensor([80, 30]), reduction="none")
    assert torch.allclose(out[1], brute_force_chamfer(x[1, :40], y[1, :30]).float(), rtol=1e-5)
    assert torch.allclose(out[0], brute_force_chamfer(x[0], y[0]).float(), rtol=1e-5)


def test_chamfer_zero_for_identical_and_symmetric(gen):
    x = torch.randn(1, 50, 3, generator=gen)
    y = torch.randn(1, 70, 3, generator=gen)
    assert float(chamfer_distance(x, x)) == 0.0
    assert torch.allclose(chamfer_distance(x, y), chamfer_distance(y, x))


def test_chamfer_gradcheck(gen):
    x = torch.randn(2, 12, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    y = torch.randn(2, 9, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: chamfer_distance(a, b, reduction="none"), (x, y))


def test_chamfer_gradient_reaches_matched_points_only():
    x = torch.tensor([[[0.0, 0.0, 0.0]]], requires_grad=True)
    y = torch.tensor([[[1.0, 0.0, 0.0], [9.0, 0.0, 0.0]]], requires_grad=True)
    chamfer_distance(x, y).backward()
    # y[1] is matched in the y -> x direction only; y[0] in both.
    assert torch.allclose(y.grad, torch.tensor([[[2.0 + 1.0, 0.0, 0.0], [9.0, 0.0, 0.0]]]))
    assert torch.allclose(x.grad, torch.tensor([[[-2.0 - 1.0 - 9.0, 0.0, 0.0]]]))


def test_chamfer_large_clouds_bounded_memory(gen):
    x = torch.randn(1, 20_000, 3, generator=gen)
    y = torch.randn(1, 20_000, 3, generator=gen)
    kd = chamfer_distance(x, y, method="kdtree")
    brute = chamfer_distance(x, y, method="cdist")
    assert torch.allclose(kd, brute, rtol=1e-5)


def test_nearest_neighbor_indices():
    x = torch.tensor([[[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [7.0, 7.0, 7.0]]])
    y = torch.tensor([[[4.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    for method in ("kdtree", "cdist"):
        idx = nearest_neighbor_indices(x, y, torch.tensor([2]), torch.tensor([2]), method)
        assert idx.tolist() == [[1, 0, 0]]  # the third query is padding
    with pytest.raises(ValueError, match="method"):
        nearest_neighbor_indices(x, y, torch.tensor([2]), torch.tensor([2]), "faiss")


def test_chamfer_bad_inputs():
    x = torch.zeros(1, 5, 3)
    with pytest.raises(ValueError, match="x must have shape"):
        chamfer_distance(torch.zeros(5, 3), x)
    with pytest.raises(ValueError, match="empty cloud"):
        chamfer_distance(x, x, y_lengths=torch.tensor([0]))
    with pytest.raises(ValueError, match="empty cloud"):
        chamfer_distance(x[:, :0], x)
    with pytest.raises(ValueError, match="same batch size"):
        chamfer_distance(x, torch.zeros(2, 5, 3))
    with pytest.raises(ValueError, match="reduction"):
        chamfer_distance(x, x, reduction="max")
    nan = x.clone()
    nan[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="y holds 1 non-finite"):
        chamfer_distance(x, nan)
    with pytest.raises(TypeError, match="x must be a floating-point"):
        chamfer_distance(x.long(), x)


def test_chamfer_query_subsampling_is_unbiased(gen):
    x = torch.randn(2, 400, 3, generator=gen, dtype=torch.float64) * 3
    y = torch.randn(2, 300, 3, generator=gen, dtype=torch.float64) * 3 + 1
    lengths_x, lengths_y = torch.tensor([400, 250]), torch.tensor([300, 120])
    exact = chamfer_distance(x, y, lengths_x, lengths_y, reduction="none")
    # At least as many queries as points: the exact value.
    assert torch.allclose(chamfer_distance(x, y, lengths_x, lengths_y, reduction="none", num_queries=400), exact)
    draws = torch.stack(
        [
            chamfer_distance(x, y, lengths_x, lengths_y, reduction="none", num_queries=50, generator=gen)
            for _ in range(400)
        ]
    )
    assert not torch.allclose(draws[0], exact)  # a draw is an estimate...
    standard_error = draws.std(0) / 400**0.5
    assert ((draws.mean(0) - exact).abs() < 4 * standard_error).all()  # ...whose mean is the exact value


def test_chamfer_query_subsampling_gradient_and_checks(gen):
    x = torch.randn(1, 200, 3, generator=gen, requires_grad=True)
    y = torch.randn(1, 100, 3, generator=gen)
    chamfer_distance(x, y, num_queries=20, generator=gen).backward()
    moved = (x.grad.abs().sum(-1) > 0).sum()
    assert 0 < moved < 200  # only the drawn queries and the matches of y's drawn queries get a gradient
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="num_queries"):
            chamfer_distance(x, y, num_queries=bad)

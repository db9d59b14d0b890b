"""CalibDNN's three losses: transformation, depth map (through the soft rasterizer) and point cloud (Chamfer)."""

from __future__ import annotations

import math

import torch
from torch import nn

from kcalib.geometry import backproject_depth, transform_to_vec, vec_to_transform
from kcalib.losses.chamfer import chamfer_distance
from kcalib.render import soft_depth_map


def transformation_loss(
    r_pred: torch.Tensor, t_pred: torch.Tensor, r_gt: torch.Tensor, t_gt: torch.Tensor, alpha: float = 1.0
) -> torch.Tensor:
    """``alpha ||r_pred - r_gt|| + ||t_pred - t_gt||`` (L2 norms), averaged over the batch.

    Args:
        r_pred, r_gt: rotation vectors ``(B, 3)`` in radians.
        t_pred, t_gt: translations ``(B, 3)`` in metres.
        alpha: weight of the rotation term; 1 rad weighs as much as ``1 / alpha`` metres.

    Returns:
        Scalar loss.

    Example:
        >>> transformation_loss(torch.zeros(1, 3), torch.zeros(1, 3), torch.tensor([[0.0, 0.0, 0.1]]), torch.ones(1, 3))
        tensor(1.8321)
    """
    rot = torch.linalg.vector_norm(r_pred - r_gt, dim=-1)
    trans = torch.linalg.vector_norm(t_pred - t_gt, dim=-1)
    return (alpha * rot + trans).mean()


def depth_map_loss(
    pts: torch.Tensor,
    K: torch.Tensor,
    T_pred: torch.Tensor,
    T_gt: torch.Tensor,
    image_size: tuple[int, int],
    lengths: torch.Tensor | None = None,
    sigma: float = 0.25,
    tau: float = 0.1,
    max_depth: float = 80.0,
) -> torch.Tensor:
    """Mean squared difference of the point cloud re-projected with the prediction and with the truth.

    ``y_pred = P T_pred x`` (``T_pred = dT_pred @ T_init``) and ``y_gt = P T_gt x`` are rendered with the soft
    splatting rasterizer, so the loss is differentiable w.r.t. ``T_pred``. Depths are divided by ``max_depth``
    (the network's depth normalisation) so the loss is on the scale of the other terms. Re-projecting the points,
    not warping the input map, avoids holes where points left the image (paper, section 3.3).

    Args:
        pts: LiDAR points ``(B, N, 3|4)``.
        K: camera matrices ``(B, 3, 3)``.
        T_pred: predicted ``T_cam_lidar`` ``(B, 4, 4)``.
        T_gt: true ``T_cam_lidar`` ``(B, 4, 4)``.
        image_size: ``(H, W)`` of the rendered maps.
        lengths: valid points per padded cloud ``(B,)``.
        sigma, tau: soft rasterizer settings (see :func:`kcalib.render.soft_depth_map`).
        max_depth: depth normalisation in metres.

    Returns:
        Scalar: mean over pixels and batch of the squared normalised depth difference.
    """
    pred, gt = _render_pair(pts, K, T_pred, T_gt, image_size, lengths, sigma, tau)
    return _depth_term(pred[0], gt[0], max_depth)


def _render_pair(pts, K, T_pred, T_gt, image_size, lengths, sigma, tau):
    """Soft renders ``(depth, alpha)`` with the prediction (differentiable) and with the truth (no gradient)."""
    pred = soft_depth_map(pts, K, T_pred, image_size, sigma=sigma, tau=tau, lengths=lengths)
    with torch.no_grad():
        gt = soft_depth_map(pts, K, T_gt, image_size, sigma=sigma, tau=tau, lengths=lengths)
    return pred, gt


def _depth_term(pred: torch.Tensor, gt: torch.Tensor, max_depth: float) -> torch.Tensor:
    return ((pred - gt) / max_depth).square().mean()


def _cloud_term(
    pred: tuple[torch.Tensor, torch.Tensor],
    gt: tuple[torch.Tensor, torch.Tensor],
    K: torch.Tensor,
    min_coverage: float,
    skip_empty: bool = False,
    num_queries: int | None = None,
) -> tuple[torch.Tensor, int]:
    """Chamfer between the back-projections of soft renders ``(depth, alpha)``; see :func:`point_cloud_loss`.

    Returns the mean over the samples that have points in both clouds, and the number of samples without
    (``skip_empty=True``; otherwise such a sample raises ``ValueError``).
    """

    def cloud(depth: torch.Tensor, alpha: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        covered = alpha.detach() > min_coverage
        true_depth = torch.where(covered, depth / alpha.clamp_min(min_coverage), torch.zeros_like(depth))
        return backproject_depth(true_depth, K)

    pred_pts, pred_len = cloud(*pred)
    gt_pts, gt_len = cloud(gt[0].detach(), gt[1].detach())
    usable = (pred_len > 0) & (gt_len > 0)
    skipped = int((~usable).sum())
    if skipped and not skip_empty:
        raise ValueError(
            f"point_cloud_loss: a depth map has no covered pixel (predicted {pred_len.tolist()}, truth "
            f"{gt_len.tolist()}); the prediction may have moved every point out of the image"
        )
    if not bool(usable.any()):
        return pred[0].sum() * 0.0, skipped
    keep = usable.nonzero().squeeze(1)
    value = chamfer_distance(pred_pts[keep], gt_pts[keep], pred_len[keep], gt_len[keep], num_queries=num_queries)
    return value, skipped


def point_cloud_loss(
    pts: torch.Tensor,
    K: torch.Tensor,
    T_pred: torch.Tensor,
    T_gt: torch.Tensor,
    image_size: tuple[int, int],
    lengths: torch.Tensor | None = None,
    sigma: float = 0.25,
    tau: float = 0.1,
    min_coverage: float = 0.5,
    num_queries: int | None = None,
) -> torch.Tensor:
    """Chamfer distance between the back-projected predicted and ground-truth depth maps (paper, section 3.3).

    Both maps are soft-rendered; pixels with coverage ``alpha > min_coverage`` are back-projected with their depth
    ``depth / alpha`` (the softmin depth, not the coverage-scaled one) to camera-frame clouds, and
    :func:`kcalib.losses.chamfer_distance` compares them. Gradients reach ``T_pred`` through the predicted depths.

    Args: as :func:`depth_map_loss`, plus ``min_coverage`` in ``(0, 1)`` and ``num_queries``, the query points per
    cloud and direction of a stochastic (unbiased) Chamfer estimate (``None``: exact; see
    :func:`kcalib.losses.chamfer_distance`).

    Returns:
        Scalar: mean over the batch of the Chamfer distance (squared metres).
    """
    pred, gt = _render_pair(pts, K, T_pred, T_gt, image_size, lengths, sigma, tau)
    return _cloud_term(pred, gt, K, min_coverage, num_queries=num_queries)[0]


class CalibLoss(nn.Module):
    """``L = lambda_t L_t + lambda_d L_d + lambda_p L_p`` with the paper's weights and schedule.

    ``lambda_d`` stays fixed; ``lambda_t`` and ``lambda_p`` decay by ``decay`` per epoch down to ``floor`` times their
    start ("keep lambda_d fixed and slowly reduce lambda_t and lambda_p"; the paper gives no rate, so it is a
    setting). A weight of 0 skips its term's computation.

    Args:
        lambda_t, lambda_d, lambda_p: initial weights (paper: 4, 1, 40).
        alpha: rotation/translation balance inside ``L_t``.
        decay: per-epoch factor of ``lambda_t`` and ``lambda_p``.
        floor: smallest fraction of their initial value.
        sigma, tau: soft rasterizer settings of ``L_d`` and ``L_p``.
        max_depth: depth normalisation of ``L_d`` (metres).
        min_coverage: coverage above which a soft-rendered pixel is back-projected for ``L_p``.
        chamfer_queries: query points per cloud and direction of ``L_p`` (``None``: exact Chamfer); an unbiased
            stochastic estimate that makes ``L_p`` several times cheaper on a CPU.
    """

    def __init__(
        self,
        lambda_t: float = 4.0,
        lambda_d: float = 1.0,
        lambda_p: float = 40.0,
        alpha: float = 1.0,
        decay: float = 0.9,
        floor: float = 0.1,
        sigma: float = 0.25,
        tau: float = 0.1,
        max_depth: float = 80.0,
        min_coverage: float = 0.5,
        chamfer_queries: int | None = None,
    ) -> None:
        super().__init__()
        for name, value in (("lambda_t", lambda_t), ("lambda_d", lambda_d), ("lambda_p", lambda_p), ("alpha", alpha)):
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self.initial = {"t": lambda_t, "d": lambda_d, "p": lambda_p}
        self.alpha, self.decay, self.floor = alpha, decay, floor
        self.sigma, self.tau, self.max_depth, self.min_coverage = sigma, tau, max_depth, min_coverage
        self.chamfer_queries = chamfer_queries
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Move the schedule to ``epoch`` (0-based)."""
        self.epoch = int(epoch)

    @property
    def weights(self) -> dict[str, float]:
        """Current ``{"t": lambda_t, "d": lambda_d, "p": lambda_p}``."""
        factor = max(self.floor, self.decay**self.epoch)
        return {"t": self.initial["t"] * factor, "d": self.initial["d"], "p": self.initial["p"] * factor}

    def forward(
        self,
        rvec: torch.Tensor,
        tvec: torch.Tensor,
        batch: dict,
    ) -> dict[str, torch.Tensor]:
        """Loss terms for predictions ``rvec, tvec (B, 3)`` of a :func:`kcalib.data.collate_calibration` batch.

        The batch supplies ``T_target`` (the true correction), ``T_init``, ``T_cam_lidar``, ``points``, ``lengths``
        and ``K``, and the rendered size is that of ``batch["depth"]``.

        Returns:
            ``{"loss", "transformation", "depth", "point_cloud", "point_cloud_skipped"}`` (terms with weight 0 are
            reported as 0). A sample whose predicted depth map has no covered pixel (every point moved out of the
            image, which happens early in training) has no point-cloud term; ``point_cloud_skipped`` counts them.
        """
        weights = self.weights
        r_gt, t_gt = transform_to_vec(batch["T_target"].to(rvec.dtype))
        zero = rvec.new_zeros(())
        terms = {
            "transformation": transformation_loss(rvec, tvec, r_gt, t_gt, self.alpha),
            "depth": zero,
            "point_cloud": zero,
            "point_cloud_skipped": zero,
        }
        if weights["d"] > 0 or weights["p"] > 0:
            # Render the prediction and the truth once; both image-space terms share them.
            T_pred = vec_to_transform(rvec, tvec) @ batch["T_init"].to(rvec.dtype)
            size = tuple(batch["depth"].shape[-2:])
            pts, K, lengths = batch["points"], batch["K"].to(rvec.dtype), batch.get("lengths")
            pred, gt = _render_pair(pts, K, T_pred, batch["T_cam_lidar"], size, lengths, self.sigma, self.tau)
            if weights["d"] > 0:
                terms["depth"] = _depth_term(pred[0], gt[0], self.max_depth)
            if weights["p"] > 0:
                terms["point_cloud"], skipped = _cloud_term(
                    pred, gt, K, self.min_coverage, skip_empty=True, num_queries=self.chamfer_queries
                )
                terms["point_cloud_skipped"] = torch.tensor(float(skipped))
        terms["loss"] = (
            weights["t"] * terms["transformation"] + weights["d"] * terms["depth"] + weights["p"] * terms["point_cloud"]
        )
        return terms

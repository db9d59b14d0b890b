"""NMI of LiDAR reflectance and image intensity over the frames of one rig, batched over candidate poses.

The search (:mod:`kcalib.refine.search`) and the health check (:mod:`kcalib.refine.landscape`) score hundreds of
candidate extrinsics per step, so this objective scores ``P`` poses on ``F`` frames in one call (the poses a few
dozen at a time, ``POSE_POINT_BUDGET``: larger batches outgrow the CPU's caches):

- **Reflectance bins by rank.** Each cloud's intensity is binned by its own quantiles, so 0-1, 0-255 and 0-65535
  intensities (KITTI, nuScenes, Ouster) give the same histogram; a cloud whose intensity is constant carries no
  information for NMI and is an error that names the frame.
- **Image intensity by linear binning** into a joint histogram built with ``scatter_add``: two taps per point, so the
  score is piecewise smooth (and differentiable) in the pose, and ``O(P * N)``, not ``O(P * N * bins)``.
- **Occlusion.** The LiDAR sees surfaces the camera cannot (it sits 0.27 m behind and above KITTI's camera): such a
  point lands on the pixel of the occluder in front of it and pairs the occluder's grey value with the hidden
  surface's reflectance. :meth:`RigObjective.set_reference` keeps only points that are the nearest return within
  a small image window at a reference pose.
- **A blur pyramid** (Gaussian sigma in pixels) widens the basin for the coarse search.
- **Near and far points** (``range_split_m``, optional) can each have a joint histogram of their own, the frame's
  score the mean of the two NMIs, so the few far points, which fix the rotation, weigh as much as the many near
  ones, which fix the translation.
- **Cues** (``cues``): what of a point is matched with the grey level. ``"reflectance"`` (the default) is its
  intensity; ``"incidence"`` how squarely its surface faces the LiDAR (:func:`kcalib.geometry.surface_incidence`),
  the scene's shape alone, needing no intensity. Each cue has a joint histogram of its own and a frame's score is
  the mean of their NMIs. The incidence places the rotation nearly as well as the reflectance and the translation
  far worse (5 KITTI development frames from +-2 deg / +-10 cm: 0.17 deg / 9.0 cm against 0.09 deg / 1.20 cm; both
  together 0.10 deg / 3.3 cm, Z 5.8 cm), but other poses fool it than fool the reflectance, so with one or two
  frames :func:`kcalib.refine.calibrate_rig` refuses a result it scores no higher than the start
  (``incidence_veto``), and scans without intensity are scored by it alone (:func:`cues_for`).
- **Sample size.** A histogram of few samples overestimates mutual information (Miller-Madow corrects the entropies
  to first order), so a pose that pushes most points out of the image would look well aligned. A frame's excess
  ``NMI - 1`` is scaled by ``min(1, n / (coverage * n_ref))``, where ``n`` counts its points in the image and
  ``n_ref`` those in the image at ``T_ref``, the pose the objective was built around (fixed: a search that
  drifts cannot lower it).

Studholme's NMI ``(H(g) + H(r)) / H(g, r)`` lies in ``[1, 2]``; higher is better aligned. A frame with fewer than
``min_points`` points in the image scores 1 (independent).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from kornia.filters import gaussian_blur2d

from kcalib._checks import check_transform
from kcalib.data.frame import Frame
from kcalib.geometry.lidar import surface_incidence
from kcalib.render import window_min

POSE_POINT_BUDGET = 250_000
"""Poses times points scored in one batch (see :meth:`RigObjective.scores`)."""

RANGE_SPLIT_M = 15.0
"""Range (m) at which the rig search's local stage and the health check split each frame's points in two (see
:class:`RigObjective`'s ``range_split_m``)."""

CUES = ("reflectance", "incidence")
"""What :class:`RigObjective` can match with the grey level: the points' intensity, their surfaces' incidence."""


def cues_for(frames: Sequence[Frame]) -> tuple[str, ...]:
    """Choose the cues :class:`RigObjective` scores ``frames`` by: their reflectance, or without it their surfaces.

    ``("reflectance",)`` when every frame's scan has an intensity that varies; else ``("incidence",)`` (the
    surfaces' incidence, :func:`kcalib.geometry.surface_incidence`, which places the rotation and not the
    translation), with a warning that names the frames without intensity.

    Example:
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(2000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> cues_for([Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))])
        ('reflectance',)
    """
    bare = [f.name or f"frame {i}" for i, f in enumerate(frames) if f.intensity_unit in ("none", "constant")]
    if not bare:
        return ("reflectance",)
    warnings.warn(
        f"{len(bare)} of {len(frames)} scans have no intensity (or a constant one): {', '.join(bare[:5])}"
        + (" ..." if len(bare) > 5 else "")
        + "; the rotation is calibrated from the surfaces' incidence, and the translation stays at the start (with the "
        "incidence alone it ended 9 cm off on 5 KITTI frames)",
        stacklevel=3,
    )
    return ("incidence",)


def range_split_for(frames: int, range_split_m: float | None = RANGE_SPLIT_M) -> float | None:
    """Return the range split to use with ``frames`` frames (``None``: one histogram of all points).

    :func:`kcalib.refine.calibrate_rig`'s local search and the health check (:func:`kcalib.refine.health_check`)
    split only with 3 or more frames: on one or two the far points' noisier rotation cost single development frames
    0.09 deg.

    Example:
        >>> range_split_for(5), range_split_for(2), range_split_for(5, None)
        (15.0, None, None)
    """
    return range_split_m if frames >= 3 else None


def _entropy(p: torch.Tensor) -> torch.Tensor:
    return -(p * torch.log(p.clamp_min(1e-12))).sum(-1)


def reflectance_bins(intensity: torch.Tensor, bins: int, name: str = "points") -> torch.Tensor:
    """Bin an intensity channel by its own quantiles into ``bins`` classes, whatever its scale.

    Args:
        intensity: ``(N,)`` LiDAR intensity or reflectance in any unit.
        bins: number of classes.
        name: what to call the cloud in errors.

    Returns:
        ``(N,)`` int64 bin indices in ``[0, bins)``.

    Raises:
        ValueError: if the intensity is constant (NMI then has nothing to match).

    Example:
        >>> reflectance_bins(torch.tensor([0.0, 10.0, 200.0, 255.0]), 2)
        tensor([0, 0, 1, 1])
    """
    if intensity.numel() == 0 or float(intensity.max() - intensity.min()) == 0.0:
        raise ValueError(
            f"{name}: the intensity channel is constant, so NMI has nothing to match, and no "
            "substitute places the translation (NMI of grey level against range left all six axes unobservable on 5 "
            "KITTI frames, against the surfaces' incidence the translation 9 cm off); give points with intensity or "
            "reflectance, or score the surfaces' incidence alone for the rotation (cues=('incidence',))"
        )
    sorted_values, _ = torch.sort(intensity)
    # Equal intensities share the bin of their first rank, so ties (KITTI's many zeros) are not split at random.
    first = torch.searchsorted(sorted_values, intensity.contiguous())
    return (first.double() / len(intensity) * bins).long().clamp(0, bins - 1)


class RigObjective:
    """NMI of reflectance and grey level over frames that share one extrinsic, for many poses at once.

    Args:
        frames: frames of one rig (their own ``T_cam_lidar`` is ignored); image ``(3, H, W)`` in ``[0, 1]``, points
            ``(N, 4)`` with intensity in any unit.
        T_ref: ``(4, 4)`` extrinsic (LiDAR -> camera) around which poses will be scored; points that cannot reach
            the image within ``margin_deg`` and ``reach_m`` of it are dropped once, here.
        bins: histogram bins per axis.
        margin_deg: angular margin around the field of view for that preselection.
        reach_m: how far the poses scored may shift the camera from ``T_ref`` along any axis, metres (0: rotation
            only): a near point outside the view at ``T_ref`` enters it when the camera backs away or steps aside.
        max_points: at most this many points per frame are kept (a fixed random subset; ``None`` keeps all).
        occlusion_window: window (pixels, odd) of the visibility test; 0 disables it.
        seed: seed of the subsets.
        min_points: a frame with fewer points in the image scores 1.
        coverage: fraction of the reference pose's in-image points below which a frame's score is scaled down.
        mounts: ``(F, 4, 4)`` for cameras of one rig that see one LiDAR: frame ``i`` is scored at ``mounts[i] @ T``,
            so the poses are the reference camera's extrinsic and ``mounts[i]`` maps the reference camera into camera
            ``i`` (:func:`camera_rig`); ``None``: every frame at ``T`` itself (frames of one camera).
        range_split_m: score a frame's points nearer than this range (metres from the LiDAR) and those beyond it
            with a joint histogram each (reflectance binned within each), and take the mean of the two NMIs:
            weighed by their count, the many near points rule, and along the ridges where a sideways shift trades
            with a turn they cannot tell the two apart; far points fix the rotation whatever the translation.
            ``None`` (default): one histogram of all points. The occlusion test sees all points either way.
        cues: what of the points is matched with the grey level, each with its own histograms (see the module
            docstring): ``"reflectance"`` (the intensity column) and ``"incidence"``
            (:func:`kcalib.geometry.surface_incidence`, computed on the points kept around ``T_ref``, before any
            ``max_points`` subset, about 0.1 s per 30k points).

    Example:
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> pts = torch.rand(2000, 4) * torch.tensor([4.0, 2.0, 1.0, 1.0]) + torch.tensor([-2.0, -1.0, 5.0, 0.0])
        >>> frame = Frame(torch.rand(3, 64, 128), pts, K, torch.eye(4))
        >>> objective = RigObjective([frame], torch.eye(4))
        >>> objective.scores(torch.eye(4).expand(3, 4, 4), blur_px=2.0).shape  # (poses, frames)
        torch.Size([3, 1])
    """

    def __init__(
        self,
        frames: Sequence[Frame],
        T_ref: torch.Tensor,
        bins: int = 32,
        margin_deg: float = 15.0,
        max_points: int | None = None,
        occlusion_window: int = 5,
        seed: int = 0,
        min_points: int = 32,
        coverage: float = 0.5,
        mounts: torch.Tensor | None = None,
        reach_m: float = 0.0,
        range_split_m: float | None = None,
        cues: Sequence[str] = ("reflectance",),
    ) -> None:
        if len(frames) == 0:
            raise ValueError("frames is empty")
        check_transform(T_ref, "T_ref")
        if T_ref.shape != (4, 4):
            raise ValueError(f"T_ref must be one (4, 4) transform, got {tuple(T_ref.shape)}")
        self.mounts = rig_mounts(mounts, len(frames))
        if bins < 2:
            raise ValueError(f"bins must be >= 2, got {bins}")
        if not reach_m >= 0:
            raise ValueError(f"reach_m must be >= 0, got {reach_m}")
        if occlusion_window < 0 or (occlusion_window and occlusion_window % 2 == 0):
            raise ValueError(f"occlusion_window must be 0 or an odd number of pixels, got {occlusion_window}")
        if range_split_m is not None and not range_split_m > 0:
            raise ValueError(f"range_split_m must be None or > 0, got {range_split_m}")
        self.frames = list(frames)
        self.bins = bins
        self.occlusion_window = occlusion_window
        self.min_points = min_points
        self.coverage = coverage
        generator = torch.Generator().manual_seed(seed)
        self.points: list[torch.Tensor] = []
        self.rbins: list[torch.Tensor] = []
        self.range_split_m = range_split_m
        self.cues = tuple(cues)
        unknown = [c for c in self.cues if c not in CUES]
        if unknown or not self.cues or len(set(self.cues)) != len(self.cues):
            raise ValueError(f"cues must be distinct names from {CUES}, got {cues!r}")
        self.parts = 1 if range_split_m is None else 2
        self.part_of: list[torch.Tensor | None] = []  # per point: 0 near, 1 far (None: one part)
        self._gray = [f.image.float().mean(0) for f in self.frames]
        self._blurred: dict[tuple[int, float], torch.Tensor] = {}
        for i, frame in enumerate(self.frames):
            name = f"points of frame {frame.name!r}" if frame.name else "points"
            if frame.points.shape[1] < 4 and "reflectance" in self.cues:
                raise ValueError(
                    f"{name} have no intensity column (shape {tuple(frame.points.shape)}); NMI needs "
                    "it and no substitute places the translation without it (see reflectance_bins; cues=('incidence',) "
                    "scores the surfaces alone, for the rotation)"
                )
            keep = self._within_view(frame, self.mounts[i] @ T_ref.float(), margin_deg, reach_m)
            pts = frame.points[keep].float()
            values = [pts[:, 3] if cue == "reflectance" else surface_incidence(pts) for cue in self.cues]
            if max_points is not None and len(pts) > max_points:
                chosen = torch.randperm(len(pts), generator=generator)[:max_points]
                pts, values = pts[chosen], [v[chosen] for v in values]
            self.points.append(pts[:, :3].contiguous())
            part = None
            if range_split_m is not None:
                part = (pts[:, :3].norm(dim=1) >= range_split_m).long()
            self.rbins.append(torch.stack([self._point_bins(v, part, name) for v in values]))
            self.part_of.append(part)
        self.visible = [torch.ones(len(p), dtype=torch.bool) for p in self.points]
        # Frames with lens distortion project through kcalib.geometry.Camera; pinhole ones take the folded fast path.
        self._lenses = [f.camera.to(torch.float32) if f.camera.is_distorted else None for f in self.frames]
        self._to_grid = []
        for frame in self.frames:
            h, w = frame.image_size
            # grid = (u + 0.5) / w * 2 - 1 with u = K_0 . p / z: a linear map of p followed by the division by z.
            norm = torch.tensor([[2.0 / w, 0.0, 1.0 / w - 1.0], [0.0, 2.0 / h, 1.0 / h - 1.0], [0.0, 0.0, 1.0]])
            self._to_grid.append(norm @ frame.K.float())
        self.set_reference(T_ref)
        self.reference_counts = self.in_image_counts(T_ref)

    def _point_bins(self, values: torch.Tensor, part: torch.Tensor | None, name: str) -> torch.Tensor:
        """Bin one cue's ``values (N,)`` by quantiles, each range part by its own when it has enough points."""
        binned = reflectance_bins(values, self.bins, name)
        if part is not None:
            for k in range(2):
                chosen = part == k
                # Each part binned by its own quantiles (far returns are weaker); too few keep the frame's bins.
                if int(chosen.sum()) >= self.min_points and float(values[chosen].max() - values[chosen].min()) > 0:
                    binned[chosen] = reflectance_bins(values[chosen], self.bins, name)
        return binned

    @staticmethod
    def _within_view(frame: Frame, T: torch.Tensor, margin_deg: float, reach_m: float = 0.0) -> torch.Tensor:
        """Mark the points that can be in view from a camera turned by up to ``margin_deg``, moved by ``reach_m``."""
        cam = frame.points[:, :3].float() @ T[:3, :3].T + T[:3, 3]
        h, w = frame.image_size
        K = frame.K.float()
        half_u = math.atan(max(float(K[0, 2]), w - float(K[0, 2])) / float(K[0, 0])) + math.radians(margin_deg)
        half_v = math.atan(max(float(K[1, 2]), h - float(K[1, 2])) / float(K[1, 1])) + math.radians(margin_deg)
        # The smallest angle off the axis a move within reach_m per axis can give: nearer the axis, farther ahead.
        z = cam[:, 2] + reach_m
        ok = z > 0.5
        lateral = torch.atan2((cam[:, 0].abs() - reach_m).clamp_min(0.0), z) < min(half_u, math.radians(89))
        vertical = torch.atan2((cam[:, 1].abs() - reach_m).clamp_min(0.0), z) < min(half_v, math.radians(89))
        return ok & lateral & vertical

    def set_reference(self, T_cam_lidar: torch.Tensor, relative_depth: float = 0.1) -> None:
        """Set the pose at which occlusion is decided (see the module docstring).

        A point is hidden when a return at least ``relative_depth`` (fraction of its depth) nearer lands within the
        ``occlusion_window x occlusion_window`` pixels around it at ``T_cam_lidar`` (``(4, 4)``, LiDAR -> camera).
        Points outside the image there stay, since another pose may bring them in.

        ``T_cam_lidar`` may also be ``(C, 4, 4)``, one reference per pose: :meth:`scores` then takes ``C`` poses
        and judges pose ``c`` with the occlusion seen from reference ``c`` (several searches in one batch).
        """
        T = T_cam_lidar.detach().float()
        T = T[None] if T.dim() == 2 else T
        if T.dim() != 3 or T.shape[1:] != (4, 4) or len(T) == 0:
            raise ValueError(f"T_cam_lidar must have shape (4, 4) or (C, 4, 4), got {tuple(T_cam_lidar.shape)}")
        masks = []
        for i, (frame, pts) in enumerate(zip(self.frames, self.points, strict=True)):
            h, w = frame.image_size
            uv, z, inside = self._project(i, pts, T)
            visible = torch.ones_like(inside)
            if self.occlusion_window:
                r = self.occlusion_window // 2
                for c in range(len(T)):
                    u, v = uv[c, :, 0].round().long(), uv[c, :, 1].round().long()
                    pix = v.clamp(0, h - 1) * w + u.clamp(0, w - 1)
                    seen = inside[c]
                    nearest = torch.full((h * w,), math.inf).scatter_reduce(0, pix[seen], z[c, seen], "amin")
                    nearest = window_min(nearest.view(h, w), 2 * r + 1).view(-1)
                    visible[c] = ~seen | (z[c] <= nearest[pix] * (1 + relative_depth))
            self.visible[i] = visible.any(0)
            masks.append(visible[:, self.visible[i]].contiguous())
        self._active = [
            (p[v].T.contiguous(), r[:, v].contiguous(), None if k is None else k[v].contiguous())
            for p, r, k, v in zip(self.points, self.rbins, self.part_of, self.visible, strict=True)
        ]
        # With one reference every active point is visible; with several, each pose keeps its own reference's points.
        self._masks = masks if len(T) > 1 else None
        self._reference = T
        self._columns: list[torch.Tensor] | None = None  # computed when a column partition is first asked for

    def _column_positions(self) -> list[torch.Tensor]:
        """Where each active point lands across its image at the reference pose, ``[0, 1)`` per frame."""
        if self._masks is not None:
            raise ValueError("a column partition needs one reference pose (set_reference with a (4, 4) pose)")
        if self._columns is None:
            self._columns = []
            for i, (pts, _, _) in enumerate(self._active):
                uv, _, _ = self._project(i, pts.T, self._reference)
                self._columns.append((uv[0, :, 0] / self.frames[i].image_size[1]).clamp(0.0, 1.0 - 1e-6))
        return self._columns

    def in_image_counts(self, T_cam_lidar: torch.Tensor) -> torch.Tensor:
        """``(F,)`` number of kept, visible points of each frame that land in its image at ``T_cam_lidar (4, 4)``."""
        T = T_cam_lidar.detach().float()[None]
        counts = []
        for i in range(len(self.frames)):
            _, _, inside = self._project(i, self.points[i][self.visible[i]], T)
            counts.append(float(inside.sum()))
        return torch.tensor(counts)

    def _project(self, i: int, pts: torch.Tensor, T: torch.Tensor):
        """Project points ``(N, 3)`` of frame ``i`` at poses ``(P, 4, 4)``: pixels ``(P, N, 2)``, depths, in-image."""
        h, w = self.frames[i].image_size
        T = self.mounts[i] @ T
        cam = pts[None] @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]  # (P, N, 3)
        z = cam[..., 2]
        if self._lenses[i] is not None:
            uv, _, valid = self._lenses[i].project(cam)
            u, v = uv.unbind(-1)
        else:
            K = self.frames[i].K.float()
            zc = z.clamp_min(1e-3)
            u = K[0, 0] * cam[..., 0] / zc + K[0, 1] * cam[..., 1] / zc + K[0, 2]
            v = K[1, 1] * cam[..., 1] / zc + K[1, 2]
            valid = torch.ones_like(z, dtype=torch.bool)
        inside = valid & (z > 0.5) & (u > 0) & (u < w - 1) & (v > 0) & (v < h - 1)
        return torch.stack([u, v], -1), z, inside

    def gray(self, frame_index: int, blur_px: float) -> torch.Tensor:
        """Return the grey image of frame ``frame_index`` blurred by a Gaussian of ``blur_px`` pixels, ``(H, W)``."""
        key = (frame_index, float(blur_px))
        if key not in self._blurred:
            gray = self._gray[frame_index]
            if blur_px > 0:
                size = 2 * math.ceil(3 * blur_px) + 1
                gray = gaussian_blur2d(gray[None, None], (size, size), (blur_px, blur_px))[0, 0]
            self._blurred[key] = gray
        return self._blurred[key]

    def scores(
        self, T_cam_lidar: torch.Tensor, blur_px: float = 1.0, folds: int = 1, partition: str = "interleaved"
    ) -> torch.Tensor:
        """NMI of every frame at every pose.

        Args:
            T_cam_lidar: ``(P, 4, 4)`` or ``(4, 4)`` candidate extrinsics (LiDAR -> camera).
            blur_px: image blur of the pyramid level, pixels (0: the image as given).
            folds: score each frame on this many disjoint subsets of its points, e.g. to judge whether a gain holds
                across independent samples of one frame.
            partition: how the points are split into ``folds``: ``"interleaved"`` (every ``folds``-th point, subsets
                that sample the same structures) or ``"columns"`` (``folds`` vertical strips of the image, left to
                right, by where the points land at the reference pose: subsets that share no structure).

        Returns:
            ``(P, F * folds)`` scores in ``[1, 2]``, frame-major (``(F * folds,)`` for one ``(4, 4)`` pose);
            differentiable w.r.t. the poses.
        """
        single = T_cam_lidar.dim() == 2
        T = (T_cam_lidar[None] if single else T_cam_lidar).float()
        if T.dim() != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"T_cam_lidar must have shape (P, 4, 4) or (4, 4), got {tuple(T_cam_lidar.shape)}")
        if folds < 1:
            raise ValueError(f"folds must be >= 1, got {folds}")
        if partition not in ("interleaved", "columns"):
            raise ValueError(f'partition must be "interleaved" or "columns", got {partition!r}')
        if self._masks is not None and len(T) != len(self._reference):
            raise ValueError(
                f"T_cam_lidar must hold one pose per reference ({len(self._reference)}) after set_reference with "
                f"several poses, got {len(T)}"
            )
        columns = []
        poses = T
        for i, fold in ((i, k) for i in range(len(self.frames)) for k in range(folds)):
            pts, rbins, part = self._active[i]
            seen = None if self._masks is None else self._masks[i]
            if folds > 1 and partition == "interleaved":
                pts, rbins = pts[:, fold::folds], rbins[:, fold::folds]
                part = None if part is None else part[fold::folds]
                seen = None if seen is None else seen[:, fold::folds]
            elif folds > 1:
                strip = (self._column_positions()[i] * folds).long() == fold
                pts, rbins = pts[:, strip], rbins[:, strip]
                part = None if part is None else part[strip]
            reference = self.coverage * float(self.reference_counts[i]) / folds
            # Poses a few dozen at a time: the (poses x points) intermediates of larger batches outgrow the CPU's
            # caches, and a pose then costs up to 3 times as much (benchmarks/rig_objective.py).
            step = max(1, POSE_POINT_BUDGET // max(1, pts.shape[1]))
            columns.append(
                torch.cat(
                    [
                        self._frame_scores(
                            i,
                            self.mounts[i] @ poses[k : k + step],
                            pts,
                            rbins,
                            part,
                            None if seen is None else seen[k : k + step],
                            blur_px,
                            reference,
                        )
                        for k in range(0, max(1, len(poses)), step)  # no poses: one empty chunk, (0,) scores
                    ]
                )
            )
        out = torch.stack(columns, dim=1)
        return out[0] if single else out

    def _frame_scores(
        self,
        i: int,
        T: torch.Tensor,
        pts: torch.Tensor,
        rbins: torch.Tensor,
        part: torch.Tensor | None,
        seen: torch.Tensor | None,
        blur_px: float,
        reference: float,
    ) -> torch.Tensor:
        """NMI ``(P,)`` of frame ``i`` at its camera poses ``T (P, 4, 4)``, on points ``(3, N)`` with their bins.

        ``part`` ``(N,)`` puts each point in one of the range parts (``range_split_m``), whose NMIs are averaged;
        ``seen`` ``(P, N)`` marks the points visible from each pose's own reference; ``reference`` is the point
        count at which a frame's excess NMI is no longer scaled down (see the module docstring).
        """
        frame = self.frames[i]
        h, w = frame.image_size
        if self._lenses[i] is None:
            # K and the pixel -> grid_sample normalisation folded into one matrix: q = M (R p + t),
            # grid = q_xy / q_z.
            M = self._to_grid[i]
            q = torch.matmul(M @ T[:, :3, :3], pts) + M @ T[:, :3, 3:]  # (P, 3, N): 5x faster than (N, 3)
            z = q[:, 2]
            depth = z.clamp_min(0.5)
            gx, gy = q[:, 0] / depth, q[:, 1] / depth
            valid = z > 0.5
        else:
            cam = torch.matmul(T[:, :3, :3], pts) + T[:, :3, 3:]
            uv, z, valid = self._lenses[i].project(cam.transpose(1, 2))
            gx, gy = (uv[..., 0] + 0.5) * (2.0 / w) - 1.0, (uv[..., 1] + 0.5) * (2.0 / h) - 1.0
            valid = valid & (z > 0.5)
        inside = valid & (gx.abs() < 1.0 - 1.0 / w) & (gy.abs() < 1.0 - 1.0 / h)
        if seen is not None:
            inside = inside & seen
        grid = torch.stack([gx, gy], -1)[None]  # (1, P, N, 2): one image for every pose, not P copies of it
        gray = self.gray(i, blur_px)
        g = F.grid_sample(gray[None, None], grid, align_corners=False)[0, 0]
        weight = inside.to(g.dtype)
        level = g.clamp(0, 1) * (self.bins - 1)
        low = level.detach().floor().clamp_(0, self.bins - 2)
        frac = level - low
        cells = self.bins * self.bins
        index = low.long().mul_(self.bins)
        if part is not None:
            index = index + part * cells  # each range part has a joint histogram of its own
        histograms = len(rbins) * self.parts
        if len(rbins) > 1:  # and each cue has its own (one per range part): the same samples, other bins
            index = torch.cat([index + (rbins[c] + c * self.parts * cells) for c in range(len(rbins))], 1)
            weight = weight.repeat(1, len(rbins))
            frac = frac.repeat(1, len(rbins))
        else:
            index = index + rbins[0]
        upper = frac * weight
        hist = torch.zeros(len(T), histograms * cells, dtype=g.dtype)
        hist.scatter_add_(1, index, weight - upper).scatter_add_(1, index + self.bins, upper)
        hist = hist.view(len(T), histograms, cells)
        count = hist.sum(2, keepdim=True)
        p = hist / count.clamp_min(1e-9)
        joint = p.view(len(T), histograms, self.bins, self.bins)
        rows, columns = joint.sum(3), joint.sum(2)
        marginals = _entropy(rows) + _entropy(columns)
        # Miller-Madow: a histogram of n samples underestimates entropy by (occupied bins - 1) / 2n, most of
        # all the joint one; without it, poses that push points out of the image score higher.
        n = count[..., 0].clamp_min(1.0)
        occupied = lambda q: (q > 0).sum(-1).to(q.dtype) - 1  # noqa: E731
        marginals = marginals + (occupied(rows) + occupied(columns)) / (2 * n)
        nmi = marginals / (_entropy(p) + occupied(p) / (2 * n)).clamp_min(1e-9)  # (P, parts)
        # A part with too few points in the image carries no information: it scores 1 (independent).
        nmi = torch.where(count[..., 0] >= self.min_points, nmi, torch.ones_like(nmi)).mean(1)
        total = count.sum(1)[:, 0] / len(rbins)
        share = (total / max(1.0, reference)).clamp(max=1.0)
        nmi = 1.0 + (nmi - 1.0) * share
        return torch.where(total >= self.min_points, nmi, torch.ones_like(nmi))

    def __len__(self) -> int:
        return len(self.frames)


def rig_mounts(mounts: torch.Tensor | None, frames: int) -> torch.Tensor:
    """Check ``mounts`` (``(F, 4, 4)`` or ``None`` for frames of one camera) and return them as float32 ``(F, 4, 4)``.

    Example:
        >>> rig_mounts(None, 2).shape
        torch.Size([2, 4, 4])
    """
    if mounts is None:
        return torch.eye(4).expand(frames, 4, 4).contiguous()
    check_transform(mounts, "mounts")
    if mounts.shape != (frames, 4, 4):
        raise ValueError(f"mounts must have shape ({frames}, 4, 4), one per frame, got {tuple(mounts.shape)}")
    return mounts.detach().float().contiguous()


def camera_rig(frames: Sequence[Frame], reference: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Mounts of the cameras of one rig, from the frames' own extrinsics, for :class:`RigObjective` ``mounts``.

    Several cameras that see one LiDAR share one unknown, the LiDAR's pose: with the camera-to-camera transforms
    known (from the cameras' calibration), ``T_cam_i_lidar = mounts[i] @ T_ref_lidar`` for the reference camera's
    extrinsic ``T_ref_lidar``. A forward shift of the front camera is a sideways shift for a side camera, so the
    cameras together see translation that none sees alone.

    Args:
        frames: one frame per camera, each with its ``T_cam_lidar``.
        reference: index of the reference camera.

    Returns:
        ``(mounts (F, 4, 4), T_ref_lidar (4, 4))`` with ``mounts[i] = T_i @ T_ref^-1`` (``mounts[reference]`` is
        the identity).

    Example:
        >>> K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
        >>> side = torch.tensor([[0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0, 0, 0, 1.0]])
        >>> frames = [Frame(torch.rand(3, 64, 128), torch.rand(100, 4), K, T) for T in (torch.eye(4), side)]
        >>> mounts, T_ref = camera_rig(frames)
        >>> torch.allclose(mounts[1] @ T_ref, side)
        True
    """
    if len(frames) == 0:
        raise ValueError("frames is empty")
    if not 0 <= reference < len(frames):
        raise ValueError(f"reference must index one of the {len(frames)} frames, got {reference}")
    T_ref = frames[reference].T_cam_lidar.double()
    inverse = torch.linalg.inv(T_ref)
    mounts = torch.stack([f.T_cam_lidar.double() @ inverse for f in frames])
    return mounts.float(), T_ref.float()

"""Training and test pairs made as the paper makes them: a random ``T_rand`` applied to a calibrated frame."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import torch
from torch.utils.data import Dataset

from kcalib.data.frame import Frame
from kcalib.data.resize import FITS, prepare_network_inputs
from kcalib.geometry import invert_transform, random_miscalibration, transform_to_vec, vec_to_transform

PERTURBATION_COLUMNS = ("sample", "frame", "rx_rad", "ry_rad", "rz_rad", "tx_m", "ty_m", "tz_m")


def save_perturbations(
    path: str | Path, frame_index: torch.Tensor, T_rand: torch.Tensor, overwrite: bool = False
) -> None:
    """Write a fixed test split's perturbations to CSV: one row per sample, ``T_rand`` as rotation vector + translation.

    Args:
        path: CSV file to write; an existing file is only replaced when ``overwrite`` is true.
        frame_index: index of each sample's frame in the frame source, ``(S,)``.
        T_rand: perturbations ``(S, 4, 4)``, applied as ``T_init = T_rand @ T_cam_lidar``.
        overwrite: allow replacing an existing file.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    rvec, tvec = transform_to_vec(T_rand.double())
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(PERTURBATION_COLUMNS)
        for i, (frame, r, t) in enumerate(zip(frame_index.tolist(), rvec.tolist(), tvec.tolist(), strict=True)):
            writer.writerow([i, frame, *(f"{v:.17g}" for v in (*r, *t))])


def load_perturbations(path: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Read a CSV written by :func:`save_perturbations`; returns ``(frame_index (S,), T_rand (S, 4, 4) float64)``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"perturbation file not found: {path}")
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if tuple(header or ()) != PERTURBATION_COLUMNS:
            raise ValueError(f"{path}: header must be {','.join(PERTURBATION_COLUMNS)}, got {header}")
        frames, vecs = [], []
        for line, row in enumerate(reader, start=2):
            try:
                frames.append(int(row[1]))
                vecs.append([float(v) for v in row[2:8]])
            except (ValueError, IndexError):
                raise ValueError(f"{path}:{line}: malformed row {row}") from None
            if len(row) != len(PERTURBATION_COLUMNS) or not all(math.isfinite(v) for v in vecs[-1]):
                raise ValueError(f"{path}:{line}: expected {len(PERTURBATION_COLUMNS)} finite values, got {row}")
    vec = torch.tensor(vecs, dtype=torch.float64).view(-1, 6)
    return torch.tensor(frames, dtype=torch.int64), vec_to_transform(vec[:, :3], vec[:, 3:])


class CalibrationDataset(Dataset):
    """Miscalibrated samples of calibrated frames, as CalibDNN trains and tests on them.

    Each sample takes a frame with its true ``T_cam_lidar``, draws ``T_rand`` (each rotation-vector component
    uniform in ``+-max_rot_deg``, each translation component in ``+-max_trans_m``; see
    :func:`kcalib.geometry.random_miscalibration`), and returns the depth map projected with
    ``T_init = T_rand @ T_cam_lidar``. The network's target is the correction ``T_target = T_rand^-1``, which maps
    ``T_init`` back: ``T_target @ T_init = T_cam_lidar``.

    Training (``perturbations=None``): the draw depends on ``(seed, epoch, index)`` only, so it is new every epoch
    (call :meth:`set_epoch`), reproducible, and the same in any DataLoader worker. Test: pass ``perturbations``, a
    CSV path or a ``(frame_index, T_rand)`` pair, typically from :meth:`fixed_perturbations`, so every evaluation sees
    the same inputs.

    Args:
        frames: any sequence of :class:`~kcalib.data.frame.Frame` (KITTI, folder, simulator).
        image_size: network input size ``(H, W)``; frames of another size are resized (``fit="resize"``) or
            zero-padded (``fit="pad"``) with ``K`` adjusted. ``None`` keeps each frame's size.
        max_rot_deg, max_trans_m: miscalibration range (paper: 10 deg, 0.25 m).
        samples_per_epoch: number of samples; default one per frame.
        densify_kernel: max-pool window of the semi-sparse depth map (1 disables).
        seed: base seed of the training draws.
        perturbations: fixed test perturbations (see above).
        fit: ``"resize"`` or ``"pad"``.

    Each item is a dict: ``image (3, H, W)``, ``depth (1, H, W)`` (sparse, metres), ``depth_dense (1, H, W)``,
    ``points (N, 4)``, ``K (3, 3)``, ``T_init``, ``T_cam_lidar``, ``T_target``, ``T_rand`` (each ``(4, 4)``),
    ``index`` and ``name``. Batch them with :func:`collate_calibration`.
    """

    def __init__(
        self,
        frames: Sequence[Frame],
        image_size: tuple[int, int] | None = None,
        max_rot_deg: float = 10.0,
        max_trans_m: float = 0.25,
        samples_per_epoch: int | None = None,
        densify_kernel: int = 5,
        seed: int = 0,
        perturbations: str | Path | tuple[torch.Tensor, torch.Tensor] | None = None,
        fit: str = "resize",
    ) -> None:
        if len(frames) == 0:
            raise ValueError("frames is empty")
        if fit not in FITS:
            raise ValueError(f"fit must be one of {FITS}, got {fit!r}")
        self.frames, self.image_size, self.fit = frames, image_size, fit
        self.max_rot_deg, self.max_trans_m = max_rot_deg, max_trans_m
        self.densify_kernel, self.seed, self.epoch = densify_kernel, seed, 0
        if perturbations is not None:
            frame_index, T_rand = (
                load_perturbations(perturbations) if isinstance(perturbations, (str, Path)) else perturbations
            )
            if frame_index.numel() and (int(frame_index.max()) >= len(frames) or int(frame_index.min()) < 0):
                raise ValueError(f"perturbations refer to frame {int(frame_index.max())}, but there are {len(frames)}")
            self.fixed: tuple[torch.Tensor, torch.Tensor] | None = (frame_index, T_rand)
            self.length = len(frame_index)
        else:
            self.fixed = None
            self.length = len(frames) if samples_per_epoch is None else int(samples_per_epoch)

    def fixed_perturbations(self, num_samples: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw a fixed test split once: ``(frame_index (S,), T_rand (S, 4, 4))``, frames taken in turn."""
        generator = torch.Generator().manual_seed(seed)
        T_rand = random_miscalibration(num_samples, self.max_rot_deg, self.max_trans_m, generator, torch.float64)
        return torch.arange(num_samples) % len(self.frames), T_rand

    def set_epoch(self, epoch: int) -> None:
        """Select the training draws of ``epoch`` (no effect on a fixed split)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.length

    def _draw(self, index: int) -> tuple[int, torch.Tensor]:
        if self.fixed is not None:
            return int(self.fixed[0][index]), self.fixed[1][index]
        generator = torch.Generator().manual_seed(hash((self.seed, self.epoch, index)) & 0x7FFF_FFFF_FFFF_FFFF)
        return index % len(self.frames), random_miscalibration(
            1, self.max_rot_deg, self.max_trans_m, generator, torch.float64
        )[0]

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} samples")
        frame_index, T_rand = self._draw(index)
        frame = self.frames[frame_index]
        T_rand = T_rand.to(frame.T_cam_lidar.dtype)
        T_init = T_rand @ frame.T_cam_lidar
        inputs = prepare_network_inputs(
            frame.image[None],
            frame.points[None],
            frame.camera,
            T_init[None],
            self.image_size or frame.image_size,
            self.densify_kernel,
            fit=self.fit,
        )
        return {
            "image": inputs.image[0],
            "depth": inputs.depth[0],
            "depth_dense": inputs.depth_dense[0],
            "points": frame.points,
            "K": inputs.K.K.reshape(3, 3),
            "T_init": T_init,
            "T_cam_lidar": frame.T_cam_lidar,
            "T_target": invert_transform(T_rand),
            "T_rand": T_rand,
            "index": index,
            "name": frame.name,
        }


def collate_calibration(samples: list[dict]) -> dict:
    """Batch samples of :class:`CalibrationDataset`: tensors stacked, points zero-padded with ``lengths (B,)``."""
    if not samples:
        raise ValueError("samples is empty")
    sizes = {tuple(s["image"].shape) for s in samples}
    if len(sizes) > 1:
        raise ValueError(f"images of one batch must share a size, got {sorted(sizes)}; set image_size on the dataset")
    lengths = torch.tensor([s["points"].shape[0] for s in samples], dtype=torch.int64)
    points = torch.zeros(
        len(samples), int(lengths.max()), samples[0]["points"].shape[1], dtype=samples[0]["points"].dtype
    )
    for i, s in enumerate(samples):  # a handful of frames per batch
        points[i, : s["points"].shape[0]] = s["points"]
    batch = {
        key: torch.stack([s[key] for s in samples]) for key in samples[0] if key not in ("points", "index", "name")
    }
    batch.update(
        points=points,
        lengths=lengths,
        index=torch.tensor([s["index"] for s in samples]),
        name=[s["name"] for s in samples],
    )
    return batch

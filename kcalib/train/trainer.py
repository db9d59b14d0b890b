"""The training loop: Adam with step decay, the CalibDNN loss, validation, checkpoints, exact resume and DDP.

Run it through ``kcalib train`` (or :func:`train` from Python). Under ``torchrun --nproc_per_node=N`` the same
command trains with DistributedDataParallel and a DistributedSampler (gloo on CPU, NCCL on GPU).
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler
from tqdm import tqdm

from kcalib.data import CalibrationDataset, Frame, SimulatorConfig, SyntheticFrames, open_frames, split_seed
from kcalib.data.dataset import collate_calibration
from kcalib.geometry import pose_errors, vec_to_transform
from kcalib.models import CalibDNN
from kcalib.train.config import TrainConfig
from kcalib.train.state import TrainState, save_atomic

METRIC_COLUMNS = (
    "epoch",
    "step",
    "lr",
    "loss",
    "transformation",
    "depth",
    "point_cloud",
    "point_cloud_skipped",
    "samples_per_s",
    "elapsed_s",
    "val_roll_deg",
    "val_pitch_deg",
    "val_yaw_deg",
    "val_x_m",
    "val_y_m",
    "val_z_m",
    "val_angle_deg",
    "val_translation_m",
    "val_input_angle_deg",
    "val_input_translation_m",
)


def load_frames(config: TrainConfig, validation: bool) -> Sequence[Frame]:
    """Load the frames of a run: simulated scenes (validation scenes have other seeds), or a KITTI/folder dataset."""
    if config.data == "synthetic":
        sim = SimulatorConfig.kitti_like(config.model.image_size)
        split, count = ("validation", config.val_scenes) if validation else ("train", config.num_scenes)
        seed = split_seed(split, config.seed)
        scenes = SyntheticFrames(count, seed=seed, config=sim)
        return [scenes[i] for i in range(count)]  # simulate once; every epoch re-perturbs these
    return open_frames(config.data)


def _resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def validate(model: CalibDNN, loader: DataLoader, device: torch.device) -> dict[str, float]:
    """Mean errors of the prediction and of the input miscalibration over a fixed validation set."""
    model.eval()
    sums: dict[str, float] = {}
    count = 0
    with torch.no_grad():
        for batch in loader:
            batch = _to_device(batch, device)
            rvec, tvec = model(batch["image"], batch["depth_dense"])
            T_pred = vec_to_transform(rvec, tvec) @ batch["T_init"]
            e = pose_errors(T_pred, batch["T_cam_lidar"])
            e_in = pose_errors(batch["T_init"], batch["T_cam_lidar"])
            values = {
                "val_roll_deg": e.roll,
                "val_pitch_deg": e.pitch,
                "val_yaw_deg": e.yaw,
                "val_x_m": e.x,
                "val_y_m": e.y,
                "val_z_m": e.z,
                "val_angle_deg": e.angle,
                "val_translation_m": e.translation,
                "val_input_angle_deg": e_in.angle,
                "val_input_translation_m": e_in.translation,
            }
            for key, value in values.items():
                sums[key] = sums.get(key, 0.0) + float(value.sum())
            count += len(rvec)
    return {k: v / max(count, 1) for k, v in sums.items()}


def train_step(
    net: torch.nn.Module,
    batch: dict,
    criterion: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    amp: bool = False,
    grad_clip: float = 0.0,
) -> dict[str, torch.Tensor]:
    """One optimiser step on a batch of :func:`kcalib.data.collate_calibration` already on the model's device.

    On CUDA the inputs go channels-last (the model should be too) and ``amp`` runs the forward pass in bfloat16
    autocast; the loss is computed in float32.

    Returns:
        The loss terms of :class:`~kcalib.losses.CalibLoss`, plus ``"rvec"`` ``(B, 3)``, the predictions.
    """
    image, depth = batch["image"], batch["depth_dense"]
    if image.device.type == "cuda":
        image = image.contiguous(memory_format=torch.channels_last)
        depth = depth.contiguous(memory_format=torch.channels_last)
    with torch.autocast(image.device.type, dtype=torch.bfloat16, enabled=amp):
        rvec, tvec = net(image, depth)
    terms = criterion(rvec.float(), tvec.float(), batch)
    optimizer.zero_grad(set_to_none=True)
    terms["loss"].backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
    optimizer.step()
    return {**terms, "rvec": rvec.detach()}


def train(config: TrainConfig, out_dir: str | Path, resume: bool = False, max_steps: int | None = None) -> Path:
    """Train a CalibDNN; returns the path of the final model checkpoint (``<out_dir>/model.pt``).

    Writes ``<out_dir>/metrics.csv`` (one row per epoch: loss terms, samples/s, validation errors of the prediction
    and of the input), ``<out_dir>/last.pt`` (full training state, every epoch and every
    ``config.checkpoint_every`` steps) and, at the end, ``model.pt`` (weights + configuration for
    :meth:`CalibDNN.load`). ``resume=True`` continues from ``last.pt`` exactly: weights, optimizer, scheduler, loss
    schedule, epoch, position in the epoch and RNG state, so an interrupted run ends with the weights of an
    uninterrupted one. Without ``resume`` an ``out_dir`` that already holds a run is refused.

    Args:
        config: the run's settings.
        out_dir: output folder.
        resume: continue the run in ``out_dir``.
        max_steps: stop (after checkpointing) once this many optimizer steps are done in total; for tests and for
            splitting a run.
    """
    out_dir = Path(out_dir)
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    device = _resolve_device(config.device)
    if distributed and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    rank = dist.get_rank() if distributed else 0
    world = dist.get_world_size() if distributed else 1
    if device.type == "cuda" and distributed:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    last = out_dir / "last.pt"
    if rank == 0:
        if not resume and last.exists():
            raise FileExistsError(f"{out_dir} already holds a run (last.pt); resume it or choose another output folder")
        out_dir.mkdir(parents=True, exist_ok=True)

    torch.manual_seed(config.seed)
    model = CalibDNN(config.model).to(device)
    if config.init_from:
        model.load_state_dict(CalibDNN.load(config.init_from).state_dict())
    if device.type == "cuda":
        model = model.to(memory_format=torch.channels_last)
    net = DistributedDataParallel(model) if distributed else model
    optimizer = torch.optim.Adam(
        net.parameters(), lr=config.lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=config.weight_decay
    )
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=config.lr_step, gamma=config.lr_gamma)
    criterion = config.make_loss()
    start_epoch, start_step, global_step = 0, 0, 0
    if resume:
        state = TrainState.load(last, map_location=device)
        model.load_state_dict(state.model["state_dict"])
        optimizer.load_state_dict(state.optimizer)
        scheduler.load_state_dict(state.scheduler)
        start_epoch, start_step, global_step = state.epoch, state.step_in_epoch, state.global_step
        torch.set_rng_state(state.rng.cpu())

    train_set = CalibrationDataset(
        load_frames(config, False),
        config.model.image_size,
        config.max_rot_deg,
        config.max_trans_m,
        config.samples_per_epoch,
        config.model.densify_kernel,
        seed=config.seed,
        fit=config.model.fit,
    )
    val_frames = load_frames(config, True) if config.data == "synthetic" else train_set.frames
    probe = CalibrationDataset(val_frames, config.model.image_size, config.max_rot_deg, config.max_trans_m)
    val_set = CalibrationDataset(
        val_frames,
        config.model.image_size,
        densify_kernel=config.model.densify_kernel,
        perturbations=probe.fixed_perturbations(config.val_samples, seed=config.seed + 1),
        fit=config.model.fit,
    )
    # DataLoaders get their own generators: creating an iterator must not draw from the global RNG (dropout's),
    # or a resumed run would diverge from an uninterrupted one.
    val_loader = DataLoader(
        val_set,
        batch_size=config.batch_size,
        collate_fn=collate_calibration,
        generator=torch.Generator().manual_seed(config.seed),
    )
    steps_per_epoch = math.ceil(len(train_set) / (config.batch_size * world))

    def save_state(epoch: int, step_in_epoch: int) -> None:
        if rank == 0:
            TrainState(
                model.checkpoint(),
                optimizer.state_dict(),
                scheduler.state_dict(),
                epoch,
                step_in_epoch,
                global_step,
                torch.get_rng_state(),
                config.to_dict(),
            ).save(last)

    metrics_path = out_dir / "metrics.csv"
    use_amp = config.amp and device.type == "cuda"
    started = time.perf_counter()
    for epoch in range(start_epoch, config.epochs):
        train_set.set_epoch(epoch)
        criterion.set_epoch(epoch)
        if distributed:
            sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=config.seed)
            sampler.set_epoch(epoch)
            order = list(sampler)
        else:
            order = torch.randperm(
                len(train_set), generator=torch.Generator().manual_seed(config.seed * 1009 + epoch)
            ).tolist()
        skip = start_step if epoch == start_epoch else 0
        loader = DataLoader(
            train_set,
            batch_size=config.batch_size,
            sampler=order[skip * config.batch_size :],
            collate_fn=collate_calibration,
            num_workers=config.num_workers,
            generator=torch.Generator().manual_seed(config.seed + epoch),
        )
        net.train()
        sums = {"loss": 0.0, "transformation": 0.0, "depth": 0.0, "point_cloud": 0.0}
        skipped = 0
        seen, epoch_start = 0, time.perf_counter()
        bar = tqdm(
            loader,
            desc=f"epoch {epoch + 1}/{config.epochs}",
            disable=rank != 0,
            initial=skip,
            total=steps_per_epoch,
            unit="batch",
            leave=False,
        )
        step_in_epoch = skip
        for batch in bar:
            batch = _to_device(batch, device)
            terms = train_step(net, batch, criterion, optimizer, use_amp, config.grad_clip)
            rvec = terms["rvec"]
            skipped += int(terms["point_cloud_skipped"].item())
            global_step += 1
            step_in_epoch += 1
            seen += len(rvec)
            for key in sums:
                sums[key] += terms[key].item() * len(rvec)
            rate = seen * world / max(time.perf_counter() - epoch_start, 1e-9)
            bar.set_postfix(loss=f"{terms['loss'].item():.3f}", samples_s=f"{rate:.1f}")
            if config.checkpoint_every and global_step % config.checkpoint_every == 0:
                save_state(epoch, step_in_epoch)
            if max_steps is not None and global_step >= max_steps:
                save_state(epoch, step_in_epoch)
                return last
        scheduler.step()
        save_state(epoch + 1, 0)
        if rank == 0:
            row = {
                "epoch": epoch + 1,
                "step": global_step,
                "lr": optimizer.param_groups[0]["lr"],
                **{k: v / max(seen, 1) for k, v in sums.items()},
                "point_cloud_skipped": skipped,
                "samples_per_s": seen * world / max(time.perf_counter() - epoch_start, 1e-9),
                "elapsed_s": time.perf_counter() - started,
                **validate(model, val_loader, device),
            }
            new_file = not metrics_path.exists()
            with metrics_path.open("a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=METRIC_COLUMNS)
                if new_file:
                    writer.writeheader()
                writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
            tqdm.write(
                f"epoch {epoch + 1}: loss {row['loss']:.4f}, val angle {row['val_angle_deg']:.2f} deg "
                f"(input {row['val_input_angle_deg']:.2f}), val translation {100 * row['val_translation_m']:.1f} cm "
                f"(input {100 * row['val_input_translation_m']:.1f}), {row['samples_per_s']:.1f} samples/s"
            )
    final = out_dir / "model.pt"
    if rank == 0:
        save_atomic(model.checkpoint(), final)
    if distributed:
        dist.barrier()
    return final

"""Evaluate any calibrator (a CalibDNN, a Cascade, a refinement pipeline) on a fixed test set and write the report."""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from kcalib.data.dataset import CalibrationDataset, collate_calibration
from kcalib.eval.metrics import concat_errors, summarize_errors
from kcalib.geometry import PoseErrors, pose_errors, transform_to_vec
from kcalib.models.calibrator import Calibrator


@dataclass
class EvalReport:
    """Per-sample errors of the prediction and of the input miscalibration, their summaries and the runtime.

    Attributes:
        predicted, initial: per-sample :class:`~kcalib.geometry.PoseErrors`.
        summary: ``{"predicted": {...}, "initial": {...}}`` from :func:`summarize_errors`.
        seconds_per_frame: mean wall time of ``calibrate()`` per frame (batched).
        names: frame name of each sample.
        T_pred: predicted extrinsics ``(S, 4, 4)``.
        T_rand: the test perturbations ``(S, 4, 4)``.
    """

    predicted: PoseErrors
    initial: PoseErrors
    summary: dict
    seconds_per_frame: float
    names: list[str]
    T_pred: torch.Tensor
    T_rand: torch.Tensor


def evaluate(model: Calibrator, dataset: CalibrationDataset, batch_size: int = 4, progress: bool = True) -> EvalReport:
    """Run ``model.calibrate`` on every sample of ``dataset`` (use a fixed split) and measure the errors."""
    loader = DataLoader(dataset, batch_size=batch_size, collate_fn=collate_calibration)
    predicted, initial, names, preds, rands = [], [], [], [], []
    elapsed = 0.0
    for batch in tqdm(loader, desc="eval", disable=not progress, unit="batch", leave=False):
        start = time.perf_counter()
        T_pred = model.calibrate(batch["image"], batch["points"], batch["K"], batch["T_init"], lengths=batch["lengths"])
        elapsed += time.perf_counter() - start
        T_gt = batch["T_cam_lidar"].to(T_pred.dtype)
        predicted.append(pose_errors(T_pred, T_gt))
        initial.append(pose_errors(batch["T_init"].to(T_pred.dtype), T_gt))
        names += batch["name"]
        preds.append(T_pred.cpu())
        rands.append(batch["T_rand"].cpu())
    predicted_all, initial_all = concat_errors(predicted), concat_errors(initial)
    summary = {"predicted": summarize_errors(predicted_all), "initial": summarize_errors(initial_all)}
    return EvalReport(
        predicted_all, initial_all, summary, elapsed / max(len(names), 1), names, torch.cat(preds), torch.cat(rands)
    )


def format_table(report: EvalReport) -> str:
    """Format the paper's table (and the other named statistics) of the input and the prediction as text."""
    rows = [("", "roll", "pitch", "yaw", "X", "Y", "Z", "mean rot", "mean trans", "geodesic", "|t|", "<=1deg/2.5cm")]
    for label in ("initial", "predicted"):
        s = report.summary[label]
        rows.append(
            (
                label,
                *(f"{s[k]:.3f}" for k in ("roll_deg", "pitch_deg", "yaw_deg")),
                *(f"{100 * s[k]:.2f}" for k in ("x_m", "y_m", "z_m")),
                f"{s['mean_rotation_deg']:.3f}",
                f"{100 * s['mean_translation_m']:.2f}",
                f"{s['angle_mean_deg']:.3f}",
                f"{100 * s['translation_mean_m']:.2f}",
                f"{100 * s['success_1deg_2.5cm']:.1f}%",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return (
        "rotation in degrees, translation in centimetres (mean absolute error per axis; geodesic and |t| are means)\n"
        + "\n".join(lines)
        + f"\n{report.summary['predicted']['samples']:.0f} samples, {1000 * report.seconds_per_frame:.1f} ms per frame"
    )


def save_report(report: EvalReport, out_dir: str | Path, overwrite: bool = False) -> list[Path]:
    """Write ``metrics.json`` (summaries + runtime) and ``samples.csv`` (per-sample errors) into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "metrics.json", out_dir / "samples.csv"]
    existing = [p for p in paths if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing[0]} exists; not overwritten")
    payload = {
        **report.summary,
        "seconds_per_frame": report.seconds_per_frame,
        "conventions": {
            "rotation": "abs roll/pitch/yaw of R_pred^T R_gt (extrinsic xyz, degrees)",
            "translation": "abs per-axis difference of T_cam_lidar translations (m)",
        },
    }
    paths[0].write_text(json.dumps(payload, indent=2))
    r_rand, t_rand = transform_to_vec(report.T_rand.double())
    with paths[1].open("w", newline="") as f:
        writer = csv.writer(f)
        fields = list(PoseErrors._fields)
        rand = ["rand_rx", "rand_ry", "rand_rz", "rand_tx", "rand_ty", "rand_tz"]
        writer.writerow(
            ["sample", "name", "input_angle_deg", "input_translation_m", *[f"pred_{k}" for k in fields], *rand]
        )
        for i, name in enumerate(report.names):
            initial = (float(report.initial.angle[i]), float(report.initial.translation[i]))
            pred = (float(getattr(report.predicted, k)[i]) for k in fields)
            vec = (*r_rand[i].tolist(), *t_rand[i].tolist())
            writer.writerow([i, name, *(f"{v:.6g}" for v in (*initial, *pred, *vec))])
    return paths

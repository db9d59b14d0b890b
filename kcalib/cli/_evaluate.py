"""``kcalib eval``, ``eval-refine`` and ``eval-check``: measurements on frames with a known calibration."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from kcalib.cli._shared import (
    camera_mounts,
    frame_names,
    load_model_option,
    pictures,
    range_split_option,
    reach_option,
    say_written,
    truth_frames,
    write_json,
)


def _test_frames(data: str, count: int, seed: int, image_size: tuple[int, int]):
    from kcalib.data import SimulatorConfig, SyntheticFrames, open_frames, split_seed

    if data == "synthetic":
        sim = SimulatorConfig.kitti_like(image_size)
        scenes = SyntheticFrames(count, seed=split_seed("test", seed), config=sim)
        return [scenes[i] for i in range(count)]
    return open_frames(data)


def cmd_eval(args: argparse.Namespace) -> int:
    """Run ``kcalib eval``: the paper's table on a fixed test set, with figures."""
    import torch

    from kcalib.data import CalibrationDataset, save_perturbations
    from kcalib.eval import evaluate, format_table, plot_error_histograms, plot_error_vs_miscalibration, save_report

    model, checkpoint = load_model_option(args.model)
    size = model.config.image_size
    frames = _test_frames(args.data, args.scenes, args.seed, size)
    common = dict(image_size=size, densify_kernel=model.config.densify_kernel, fit=model.config.fit)
    if args.perturbations:
        dataset = CalibrationDataset(frames, perturbations=args.perturbations, **common)
    else:
        probe = CalibrationDataset(frames, max_rot_deg=args.max_rot_deg, max_trans_m=args.max_trans_m)
        fixed = probe.fixed_perturbations(args.samples, seed=args.seed)
        dataset = CalibrationDataset(frames, perturbations=fixed, **common)
    out = Path(args.out)
    if args.no_network and not args.refine:
        raise ValueError("--no-network needs --refine (without either nothing would be estimated)")
    calibrator = model
    if args.refine:
        from kcalib.refine import PerFrameRefinement

        network = None if args.no_network else model
        calibrator = PerFrameRefinement(
            network, objective=args.refine, scales=tuple(args.refine_scales), steps_per_scale=args.refine_steps
        )
    report = evaluate(calibrator, dataset, batch_size=args.batch_size)
    written = save_report(report, out, overwrite=args.force)
    if not args.perturbations:
        save_perturbations(out / "perturbations.csv", *dataset.fixed, overwrite=args.force)
        written.append(out / "perturbations.csv")
    written.append(plot_error_vs_miscalibration(report, out / "error_vs_miscalibration.png", overwrite=args.force))
    written.append(plot_error_histograms(report, out / "error_histograms.png", overwrite=args.force))
    # The median and the worst sample, by the larger of rotation / 1 deg and translation / 5 cm, as pictures.
    badness = torch.maximum(report.predicted.angle, report.predicted.translation / 0.05)
    order = torch.argsort(badness)
    for label, i in (("median", int(order[len(order) // 2])), ("worst", int(order[-1]))):
        frame = dataset.frames[int(dataset.fixed[0][i])]
        T_gt = frame.T_cam_lidar
        T_init = report.T_rand[i].to(T_gt.dtype) @ T_gt
        written += pictures(frame, T_init, report.T_pred[i].to(T_gt.dtype), T_gt, out / f"sample_{label}", args.force)
    estimator = f"no network (input size of {checkpoint})" if args.no_network else f"model {checkpoint}"
    refined = f", then per-frame {args.refine} refinement at scales {args.refine_scales}" if args.refine else ""
    print(f"{estimator}{refined}, data {args.data}")
    print(format_table(report))
    print(say_written(written))
    return 0


def cmd_eval_check(args: argparse.Namespace) -> int:
    """Run ``kcalib eval-check``: the check at the frames' calibration and at it moved along each axis."""
    from kcalib.eval import evaluate_check, format_check_table

    frames = truth_frames(args, group=not args.camera_rig)
    mounts = camera_mounts(frames) if args.camera_rig else None
    out = Path(args.out)
    path = out / "check_eval.json"
    if path.exists() and not args.force:
        raise FileExistsError(f"{path} exists; not overwritten")
    start = time.perf_counter()
    report = evaluate_check(
        frames,
        rot_deg=args.rot_deg,
        trans_m=args.trans_m,
        blur_px=args.blur,
        axes=args.axes,
        mounts=mounts,
        seed=args.seed,
        **range_split_option(args),
    )
    print(f"kcalib check on {len(frames)} frame(s) ({frame_names(report.frames)}), at their calibration and moved by")
    print(f"+-{args.rot_deg} deg / +-{100 * args.trans_m:g} cm along each axis, {time.perf_counter() - start:.0f} s")
    print(format_check_table(report))
    out.mkdir(parents=True, exist_ok=True)
    written = write_json(path, report.to_dict(), args.force)
    print(f"wrote {written}")
    return 0


def cmd_eval_refine(args: argparse.Namespace) -> int:
    """Run ``kcalib eval-refine``: the refinement protocol (seeded starts) on frames of one calibration."""
    import json

    from kcalib.eval import evaluate_refinement, evaluate_rig, format_refine_table
    from kcalib.refine.rig_objective import RANGE_SPLIT_M, range_split_for

    if args.camera_rig and args.method != "rig":
        raise ValueError("--camera-rig needs --method rig")
    if args.hold and args.method != "rig":
        raise ValueError("--hold needs --method rig")
    if args.range_split is not None and args.method != "rig":
        raise ValueError("--range-split needs --method rig")
    if args.reach is not None and args.method != "rig":
        raise ValueError("--reach needs --method rig")
    reach = reach_option(args)
    group = truth_frames(args, group=not args.camera_rig)
    mounts = camera_mounts(group) if args.camera_rig else None
    model = load_model_option(args.model)[0] if args.model else None
    out = Path(args.out)
    path = out / "refine_metrics.json"
    if path.exists() and not args.force:
        raise FileExistsError(f"{path} exists; not overwritten")
    # The protocol both evaluators share: the frames, the seeded starts and whether single frames run too.
    protocol = (group, args.samples, args.max_rot_deg, args.max_trans_m, args.seed)
    if args.method == "rig":
        report = evaluate_rig(
            *protocol,
            single_frame=not args.no_single,
            model=model,
            mounts=mounts,
            grid_candidates=args.grid_candidates,
            veto_restarts=args.veto_restarts,
            hold=args.hold,
            restarts=args.restarts,
            reach=(reach["max_rot_deg"], reach["max_trans_m"]) if reach else None,
            **range_split_option(args),
        )
    else:
        initializer = None
        if model is not None:

            def initializer(frame, T):
                return model.calibrate(frame.image, frame.points, frame.camera, T)

        report = evaluate_refinement(
            *protocol,
            single_frame=not args.no_single,
            initializer=initializer,
            objective=args.objective,
            restarts=args.restarts,
            steps_per_scale=args.steps,
        )
    method = "calibrate_rig (candidates, search)" if args.method == "rig" else f"gradient ascent of {args.objective}"
    if args.hold:
        method += f", {', '.join(args.hold)} known (held at the truth)"
    split = None
    if args.method == "rig":
        split = range_split_for(len(group), range_split_option(args).get("range_split_m", RANGE_SPLIT_M))
    if split:
        method += f", near and far points split at {split:g} m"
    if args.method == "rig" and args.restarts:
        method += f", {args.restarts} extra local search{'es' if args.restarts > 1 else ''}"
    if reach:
        method += f", reach +-{reach['max_rot_deg']:g} deg / +-{reach['max_trans_m']:g} m"
    what = "frames of one calibration"
    if args.camera_rig:
        what = f"cameras of one rig (errors of {group[0].name}'s extrinsic)"
    print(
        f"{len(group)} {what} ({frame_names([f.name for f in group])}), {args.samples} "
        f"perturbations within +-{args.max_rot_deg} deg / +-{args.max_trans_m} m, {method}"
    )
    print(format_refine_table(report))
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "frames": len(group),
        "camera_rig": args.camera_rig,
        "samples": args.samples,
        "max_rot_deg": args.max_rot_deg,
        "max_trans_m": args.max_trans_m,
        "held_axes": list(args.hold),
        "range_split_m": split,
        "restarts": args.restarts,
        "reach": args.reach,
        "objective": args.objective,
        "seconds_per_refinement": report.seconds_per_refinement,
        **report.summary,
        "runs": report.runs,
    }
    path.write_text(json.dumps(payload, indent=2))
    print(f"wrote {path}")
    return 0

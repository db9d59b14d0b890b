"""The ``kcalib`` command line."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

TRAIN_EXAMPLES = """examples:
  kcalib train --preset cpu-small --out runs/cpu-small          # simulated data, 2 CPU cores, <= 30 min
  kcalib train --preset cpu-small --out runs/cpu-small --resume # continue a killed run where it stopped
  kcalib train --preset paper --data /data/kitti/training --out runs/paper --device cuda
  torchrun --nproc_per_node=2 -m kcalib.cli train --preset cpu-small --out runs/ddp
  kcalib train --preset cpu-small --max-rot-deg 2 --max-trans-m 0.1 --init-from runs/stage0/model.pt --out runs/stage1
  kcalib train --preset cpu-small-fine --out runs/fine  # a 2nd stage: kcalib cascade A/model.pt runs/fine/model.pt
  kcalib train --preset cpu-small --set model.fusion_stage=4 --set lambda_p=0 --out runs/late-fusion  # any setting
"""


def _cmd_train(args: argparse.Namespace) -> int:

    from kcalib.train import TrainConfig, TrainState, apply_overrides, preset, train

    if args.resume:
        config = TrainConfig.from_dict(TrainState.load(Path(args.out) / "last.pt").config)
    else:
        overrides = {
            key: value
            for key, value in {
                "data": args.data,
                "epochs": args.epochs,
                "samples_per_epoch": args.samples_per_epoch,
                "batch_size": args.batch_size,
                "lr": args.lr,
                "weight_decay": args.weight_decay,
                "max_rot_deg": args.max_rot_deg,
                "max_trans_m": args.max_trans_m,
                "seed": args.seed,
                "device": args.device,
                "num_workers": args.workers,
                "checkpoint_every": args.checkpoint_every,
                "init_from": args.init_from,
                "num_scenes": args.num_scenes,
            }.items()
            if value is not None
        }
        config = preset(args.preset, **overrides)
        if args.image_size is not None:
            config = replace(config, model=replace(config.model, image_size=tuple(args.image_size)))
        config = apply_overrides(config, args.set or [])
    final = train(config, args.out, resume=args.resume, max_steps=args.max_steps)
    print(f"wrote {final}")
    return 0


def _load_model(path: str | None):
    from kcalib.models.checkpoint import DEFAULT_MODEL, load_model

    return load_model(path), Path(path) if path else DEFAULT_MODEL


def _test_frames(data: str, count: int, seed: int, image_size: tuple[int, int]):
    from kcalib.data import SimulatorConfig, SyntheticFrames, open_frames, split_seed

    if data == "synthetic":
        sim = SimulatorConfig.kitti_like(image_size)
        scenes = SyntheticFrames(count, seed=split_seed("test", seed), config=sim)
        return [scenes[i] for i in range(count)]
    return open_frames(data)


def _cmd_eval(args: argparse.Namespace) -> int:
    import torch

    from kcalib.data import CalibrationDataset, save_perturbations
    from kcalib.eval import evaluate, format_table, plot_error_histograms, plot_error_vs_miscalibration, save_report

    model, checkpoint = _load_model(args.model)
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
        written += _pictures(frame, T_init, report.T_pred[i].to(T_gt.dtype), T_gt, out / f"sample_{label}", args.force)
    estimator = f"no network (input size of {checkpoint})" if args.no_network else f"model {checkpoint}"
    refined = f", then per-frame {args.refine} refinement at scales {args.refine_scales}" if args.refine else ""
    print(f"{estimator}{refined}, data {args.data}")
    print(format_table(report))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _pictures(frame, T_init, T_pred, T_gt, stem: Path, force: bool, title: str | None = None) -> list[Path]:
    """Write ``{stem}_overlay.png`` (depth over the image) and ``{stem}_edges.png`` (edges on a zoomed crop)."""
    from kcalib.eval import plot_edge_check, plot_overlays, pose_error_title
    from kcalib.render import depth_map

    poses = {"start (T_init)": T_init, "result": T_pred} | ({"ground truth": T_gt} if T_gt is not None else {})
    if T_gt is not None:
        title = pose_error_title(T_init, T_gt, "start") + "; " + pose_error_title(T_pred, T_gt)
    depths = {name: depth_map(frame.points, frame.camera, T, frame.image_size) for name, T in poses.items()}
    overlay = plot_overlays(frame.image, depths, f"{stem}_overlay.png", overwrite=force, title=title)
    edges = plot_edge_check(
        frame.image, frame.points, frame.camera, poses, f"{stem}_edges.png", overwrite=force, title=title
    )
    return [overlay, edges]


def _cmd_demo(args: argparse.Namespace) -> int:
    import torch

    from kcalib.data import SimulatorConfig, SyntheticFrames, split_seed, write_calibration
    from kcalib.eval import format_table
    from kcalib.eval.evaluate import EvalReport
    from kcalib.eval.metrics import summarize_errors
    from kcalib.geometry import pose_errors, random_miscalibration

    model, checkpoint = _load_model(args.model)
    size = model.config.image_size
    frame = SyntheticFrames(1, seed=split_seed("test", 10_000 + args.seed), config=SimulatorConfig.kitti_like(size))[0]
    T_rand = random_miscalibration(1, 10.0, 0.25, generator=torch.Generator().manual_seed(args.seed))[0]
    T_init = T_rand @ frame.T_cam_lidar
    start = time.perf_counter()
    T_pred = model.calibrate(frame.image, frame.points, frame.camera, T_init)
    seconds = time.perf_counter() - start
    before, after = (
        pose_errors(T_init[None], frame.T_cam_lidar[None]),
        pose_errors(T_pred[None], frame.T_cam_lidar[None]),
    )
    report = EvalReport(
        after,
        before,
        {"initial": summarize_errors(before), "predicted": summarize_errors(after)},
        seconds,
        [frame.name],
        T_pred[None],
        T_rand[None],
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figures = _pictures(frame, T_init, T_pred, frame.T_cam_lidar, out / "demo", args.force)
    result = write_calibration(out / "demo_calibration.json", T_pred, overwrite=args.force)
    print(f"kcalib demo: simulated scene {frame.name}, a random +-10 deg / +-0.25 m miscalibration (seed {args.seed}),")
    print(f"calibrated with {checkpoint}")
    print(format_table(report))
    print(
        f"wrote {figures[0]} (RGB; depth with T_init, predicted, ground truth), {figures[1]} (image and LiDAR "
        f"depth edges on a crop) and {result}"
    )
    return 0


def _add_output_options(p: argparse.ArgumentParser, default: str | None = None, what: str = "output folder") -> None:
    if default is None:
        p.add_argument("--out", required=True, help=what)
    else:
        p.add_argument("--out", default=default, help=f"{what} (default: {default})")
    p.add_argument("--force", action="store_true", help="replace existing outputs (never done without it)")


def _add_frame_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        help="a KITTI object split or raw drive, a nuScenes keyframe or release (v1.0-*), or a folder (see "
        "kcalib.data.open_frames)",
    )
    p.add_argument("--ids", nargs="*", help="KITTI frame ids or nuScenes camera names (default: all)")


def _add_truth_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", help="a KITTI object split or raw drive, a nuScenes keyframe or release, or a folder")
    p.add_argument("--calib", help="with --bag: the calibration (K and/or the true extrinsic)")
    p.add_argument(
        "--ids",
        nargs="*",
        help="KITTI frame ids or nuScenes camera names (default: all; the largest calibration group is used)",
    )


def _add_bag_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("ROS bags (ROS 1 .bag or a ROS 2 sqlite3/MCAP folder; read with rosbags, no ROS needed)")
    g.add_argument("--bag", help="read the frames from this bag instead of files")
    g.add_argument("--image-topic", help="sensor_msgs/Image or CompressedImage topic")
    g.add_argument("--points-topic", help="sensor_msgs/PointCloud2 topic")
    g.add_argument(
        "--camera-info-topic",
        help="sensor_msgs/CameraInfo topic for K (default: --calib's K, else the CameraInfo beside the image topic)",
    )
    g.add_argument("--tolerance-ms", type=float, default=20.0, help="largest image/scan stamp difference of a pair")
    p.add_argument(
        "--max-frames",
        type=int,
        help="keep at most this many frames of --data or pairs of --bag, spread evenly from first to last",
    )
    p.add_argument(
        "--deskew",
        action="store_true",
        help="--data is a KITTI raw drive: bring each scan to the instant of its image with the drive's OXTS "
        "velocities (not measured on a real drive here; see kcalib.data.KittiRawFrames)",
    )


def _open_bag(args: argparse.Namespace, calib: str | None, init: str | None):
    from kcalib.data import open_bag

    missing = [f"--{n}" for n in ("image-topic", "points-topic") if not getattr(args, n.replace("-", "_"))]
    if missing:
        raise ValueError(f"--bag needs {' and '.join(missing)}")
    bag = open_bag(
        args.bag,
        args.image_topic,
        args.points_topic,
        calib=calib,
        init=init,
        camera_info_topic=args.camera_info_topic,
        tolerance_s=args.tolerance_ms / 1000.0,
        max_frames=args.max_frames,
        progress=sys.stderr.isatty(),
    )
    frames = [bag[i] for i in range(len(bag))]
    print(bag.report.summary())
    if bag.report.dropped_points:
        print(f"dropped {bag.report.dropped_points} non-finite points (no return) from the {len(frames)} scans")
    return frames, bag.report


def _calibrate_frames(args: argparse.Namespace):
    """Return the frames of ``kcalib calibrate``, the start, the output's frame names and the bag report."""
    from kcalib.data import read_calibration_file
    from kcalib.data.folder import open_image_scan_pairs

    if args.data:
        if args.bag or args.image or args.points:
            raise ValueError("give --data, --bag or --image/--points, one of them")
        from kcalib.data import read_extrinsic

        frames, camera_frame = _frames_of(args)
        _require_one_calibration(frames, args.camera_rig)
        T_init = read_extrinsic(args.init) if args.init else frames[0].T_cam_lidar
        camera = frames[0].name if args.camera_rig else camera_frame
        names = {"parent": camera, "child": "lidar", "K": frames[0].K}
        return frames, T_init, names, None
    if args.camera_rig:
        raise ValueError("--camera-rig needs --data (frames that carry each camera's calibration)")
    if args.bag:
        if args.image or args.points:
            raise ValueError("give --bag or --image/--points, not both")
        frames, report = _open_bag(args, args.calib, args.init)
        camera = report.camera_frame or (read_calibration_file(args.calib).camera_frame if args.calib else "camera")
        names = {"parent": camera, "child": report.lidar_frame or "lidar", "K": frames[0].K}
        return frames, frames[0].T_cam_lidar, names, report
    if not (args.image and args.points and args.calib):
        raise ValueError("give --image, --points and --calib (or --bag with its topics)")
    frames, camera_frame = open_image_scan_pairs(args.image, args.points, args.calib, args.init)
    names = {"parent": camera_frame, "child": "lidar", "K": frames[0].K}
    T_init = frames[0].T_cam_lidar
    return frames, T_init, names, None


def _require_one_calibration(frames: list, camera_rig: bool) -> None:
    from kcalib.eval import group_by_calibration

    groups = len(group_by_calibration(frames))
    if groups > 1 and not camera_rig:
        raise ValueError(
            f"--data: the {len(frames)} frames have {groups} different calibrations; give --camera-rig if they are "
            "cameras of one rig around one LiDAR, or --ids to pick frames of one calibration"
        )


def _camera_mounts(frames: list):
    from kcalib.refine import camera_rig

    return camera_rig(frames)[0]  # the camera-to-camera transforms, from each camera's calibration


def _add_camera_rig_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--camera-rig",
        action="store_true",
        help="the frames are cameras of one rig around one LiDAR (e.g. a nuScenes keyframe), their camera-to-camera "
        f"poses taken from their calibrations: {what}",
    )


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from kcalib.data import write_calibration_files

    if args.per_frame and args.no_network:
        raise ValueError("--per-frame gives the network's estimate per frame; it cannot be combined with --no-network")
    import torch

    model, checkpoint = _load_model(args.model)
    frames, T_init, names, bag_report = _calibrate_frames(args)
    out = Path(args.out)
    mounts = _camera_mounts(frames) if args.camera_rig else torch.eye(4).expand(len(frames), 4, 4)
    if args.per_frame:
        for frame, mount in zip(frames, mounts, strict=True):
            start = mount @ T_init
            T_pred = model.calibrate(frame.image, frame.points, frame.camera, start)
            stem = _file_stem(frame.name)
            written = write_calibration_files(
                out, T_pred, stem=f"{stem}_T_cam_lidar", overwrite=args.force, **{**names, "K": frame.K}
            )
            written += _pictures(frame, start, T_pred, None, out / stem, args.force, "network estimate")
            print(f"{frame.name}: wrote " + ", ".join(str(p) for p in written))
        print(f"model {checkpoint}")
        return 0
    from kcalib.eval import plot_landscape
    from kcalib.refine import calibrate_rig

    model = None if args.no_network else model
    result = calibrate_rig(
        frames,
        T_init,
        model=model,
        seed=args.seed,
        mounts=mounts if args.camera_rig else None,
        grid_candidates=args.grid_candidates,
    )
    _print_rig(result, len(frames), None if args.no_network else checkpoint)
    record = {"rig_calibration": result.to_dict()}
    if bag_report is not None:
        record["bag"] = asdict(bag_report)
    written = write_calibration_files(out, result.T_cam_lidar, extra=record, overwrite=args.force, **names)
    if args.camera_rig:  # every other camera's extrinsic follows through its mount, once per camera
        cameras = [torch.eye(4, dtype=mounts.dtype)]
        for frame, mount in zip(frames, mounts, strict=True):
            if any(torch.allclose(mount, seen, atol=1e-6) for seen in cameras):
                continue  # the reference camera, or a camera already written (keyframes of a nuScenes release)
            cameras.append(mount)
            written += write_calibration_files(
                out,
                mount @ result.T_cam_lidar,
                stem=f"{_file_stem(frame.name)}_T_cam_lidar",
                overwrite=args.force,
                **{**names, "parent": frame.name, "K": frame.K},
            )
    written.append(_write_json(out / "check.json", result.check.to_dict(), args.force))
    written.append(plot_landscape(result.check, out / "check.png", overwrite=args.force))
    verdict = result.check.summary().splitlines()[0]
    title = f"rig result ({result.winner}): {verdict}"
    for frame, mount in zip(frames, mounts, strict=True):
        start, end = mount @ T_init, mount @ result.T_cam_lidar
        written += _pictures(frame, start, end, None, out / _file_stem(frame.name), args.force, title)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _file_stem(name: str) -> str:
    """Turn a frame name into a file name (KITTI frames are named ``training/000001``)."""
    return name.replace("/", "_").replace("\\", "_")


def _write_text(path: Path, text: str, force: bool) -> Path:
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; not overwritten")
    path.write_text(text)
    return path


def _write_json(path: Path, payload: dict, force: bool) -> Path:
    import json

    return _write_text(path, json.dumps(payload, indent=2), force)


def _print_rig(result, count: int, checkpoint) -> None:
    source = f"start and network {checkpoint} on every frame" if checkpoint else "start only (no network)"
    grid = sum(name.startswith("rotation grid") for name in result.candidates)
    if grid:
        source += f", and the {grid} best of a rotation grid about the start"
    print(f"one extrinsic from {count} frame(s), candidates: {source}")
    print(f"winner: {result.winner}; score {result.start_score:.5f} -> {result.score:.5f} in {result.seconds:.1f} s")
    move = result.correction
    if result.accepted and move:
        translation = ", ".join(f"{axis} {move[axis]:+.2f}" for axis in ("tx", "ty", "tz"))
        rotation = ", ".join(f"{axis} {move[axis]:+.3f}" for axis in ("rx", "ry", "rz"))
        print(
            f"moved from the start by {move['angle']:.2f} deg / {move['translation']:.2f} cm "
            f"({translation} cm; {rotation} deg; camera axes: x right, y down, z forward)"
        )
    if result.disagreeing_frames and count >= 3:
        print(
            f"{len(result.disagreeing_frames)} of {count} frames score the search result below the start: "
            + ", ".join(result.disagreeing_frames)
            + " (a moving object, a time offset or a false maximum there; look at their overlays)"
        )
    if result.check is not None:
        print(result.check.summary())
        if not result.reliable:
            needed = max((a.frames_needed or 0 for a in result.check.axes.values()), default=0)
            more = f"about {needed} frames like these in all, " if needed else ""
            print(
                "warning: not every axis is observable from these frames; the result is unreliable along them "
                f"(add frames: {more}with near structure on both sides of the image)"
            )


def _cmd_check(args: argparse.Namespace) -> int:
    from kcalib.data import read_extrinsic
    from kcalib.eval import plot_edge_check, plot_landscape
    from kcalib.refine import RigObjective, landscape

    if args.bag:
        if not args.calib:
            raise ValueError("--bag needs --calib: the extrinsic to check (and K unless the bag has camera info)")
        frames, _ = _open_bag(args, args.calib, None)
        T = frames[0].T_cam_lidar
    else:
        frames, _ = _frames_of(args)
        _require_one_calibration(frames, args.camera_rig)
        T = read_extrinsic(args.calib) if args.calib else frames[0].T_cam_lidar
    mounts = _camera_mounts(frames) if args.camera_rig else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    check = landscape(RigObjective(frames, T, mounts=mounts), T, blur_px=args.blur)
    print(
        f"kcalib check: {len(frames)} frame(s) of {args.bag or args.data} around "
        f"{'--calib ' + args.calib if args.calib else 'the data calibration'}"
    )
    print(check.summary())
    written = [
        _write_json(out / "check.json", check.to_dict(), args.force),
        plot_landscape(check, out / "check.png", overwrite=args.force),
    ]
    verdict = check.summary().splitlines()[0]
    for i, frame in enumerate(frames):
        written.append(
            plot_edge_check(
                frame.image,
                frame.points,
                frame.camera,
                {"checked extrinsic": T if mounts is None else mounts[i] @ T},
                out / f"{_file_stem(frame.name)}_edges.png",
                overwrite=args.force,
                title=verdict,
            )
        )
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _frames_of(args: argparse.Namespace) -> tuple[list, str]:
    """Open the frames of ``--data`` (``--ids``, ``--max-frames``); return them and their camera frame's name."""
    from kcalib.data import open_frames

    if not args.data:
        raise ValueError("give --data (a folder of frames) or --bag with its topics")
    source = open_frames(args.data, ids=args.ids, max_frames=args.max_frames, deskew=args.deskew)
    frames = [source[i] for i in range(len(source))]
    if args.max_frames is not None:
        print(f"{len(frames)} frames of {len(source.source)} in {args.data}, spread evenly (--max-frames)")
    if args.deskew:
        print("each scan moved to the instant its image was taken, with the drive's OXTS velocity and turn rate")
    return frames, getattr(source, "camera_frame", "camera")


def _print_refinement(result) -> None:
    curvature = ", ".join(f"{v:.3g}" for v in result.curvature.tolist())
    print(
        f"refinement: score {result.initial_score:.4f} -> {result.score:.4f} in {result.seconds:.1f} s; "
        f"curvature (tx, ty, tz, rx, ry, rz) [{curvature}]; restart spread {result.restart_spread_deg:.2f} deg / "
        f"{100 * result.restart_spread_m:.1f} cm"
    )


def _cmd_refine(args: argparse.Namespace) -> int:
    from kcalib.data import read_extrinsic, write_calibration_files
    from kcalib.refine import calibrate_and_refine, refine

    if args.bag:
        frames, report = _open_bag(args, args.calib, args.init)
        camera_frame, lidar_frame = report.camera_frame or "camera", report.lidar_frame or "lidar"
    else:
        frames, camera_frame = _frames_of(args)
        lidar_frame = "lidar"
    T_init = read_extrinsic(args.init) if args.init else frames[0].T_cam_lidar
    kwargs = {"objective": args.objective, "restarts": args.restarts, "steps_per_scale": args.steps}
    if args.model:
        model, _ = _load_model(args.model)
        result = calibrate_and_refine(model, frames, T_init, **kwargs)
    else:
        result = refine(frames, T_init, **kwargs)
    _print_refinement(result)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    quality = {"refinement": {"objective": args.objective, "frames": len(frames), **result.to_dict()}}
    names = {"parent": camera_frame, "child": lidar_frame, "K": frames[0].K}
    written = write_calibration_files(out, result.T_cam_lidar, extra=quality, overwrite=args.force, **names)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _truth_frames(args: argparse.Namespace, group: bool = True) -> list:
    """Return the largest calibration group of ``--data`` or ``--bag`` (all frames with ``group=False``)."""
    from kcalib.eval import group_by_calibration

    if args.bag:
        if not args.calib:
            raise ValueError("--bag needs --calib: the extrinsic taken as the truth (and K unless the bag has one)")
        frames, _ = _open_bag(args, args.calib, None)
    else:
        if args.calib:
            raise ValueError("--calib is for --bag; a --data folder brings its own calibration")
        frames, _ = _frames_of(args)
    return max(group_by_calibration(frames), key=len) if group else frames


def _cmd_eval_check(args: argparse.Namespace) -> int:
    from kcalib.eval import evaluate_check, format_check_table

    frames = _truth_frames(args, group=not args.camera_rig)
    mounts = _camera_mounts(frames) if args.camera_rig else None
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
    )
    print(f"kcalib check on {len(frames)} frame(s) ({', '.join(report.frames)}), at their calibration and moved by")
    print(f"+-{args.rot_deg} deg / +-{100 * args.trans_m:g} cm along each axis, {time.perf_counter() - start:.0f} s")
    print(format_check_table(report))
    out.mkdir(parents=True, exist_ok=True)
    written = _write_json(path, report.to_dict(), args.force)
    print(f"wrote {written}")
    return 0


def _cmd_eval_refine(args: argparse.Namespace) -> int:
    import json

    from kcalib.eval import evaluate_refinement, evaluate_rig, format_refine_table

    if args.camera_rig and args.method != "rig":
        raise ValueError("--camera-rig needs --method rig")
    group = _truth_frames(args, group=not args.camera_rig)
    mounts = _camera_mounts(group) if args.camera_rig else None
    model = _load_model(args.model)[0] if args.model else None
    out = Path(args.out)
    path = out / "refine_metrics.json"
    if path.exists() and not args.force:
        raise FileExistsError(f"{path} exists; not overwritten")
    if args.method == "rig":
        report = evaluate_rig(
            group,
            args.samples,
            args.max_rot_deg,
            args.max_trans_m,
            args.seed,
            single_frame=not args.no_single,
            model=model,
            mounts=mounts,
            grid_candidates=args.grid_candidates,
        )
    else:
        initializer = None
        if model is not None:

            def initializer(frame, T):
                return model.calibrate(frame.image, frame.points, frame.camera, T)

        report = evaluate_refinement(
            group,
            args.samples,
            args.max_rot_deg,
            args.max_trans_m,
            args.seed,
            single_frame=not args.no_single,
            initializer=initializer,
            objective=args.objective,
            restarts=args.restarts,
            steps_per_scale=args.steps,
        )
    method = "calibrate_rig (candidates, search)" if args.method == "rig" else f"gradient ascent of {args.objective}"
    what = "frames of one calibration"
    if args.camera_rig:
        what = f"cameras of one rig (errors of {group[0].name}'s extrinsic)"
    print(
        f"{len(group)} {what} ({', '.join(f.name for f in group)}), {args.samples} "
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
        "objective": args.objective,
        "seconds_per_refinement": report.seconds_per_refinement,
        **report.summary,
        "runs": report.runs,
    }
    path.write_text(json.dumps(payload, indent=2))
    print(f"wrote {path}")
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from kcalib.data import SimulatorConfig, SyntheticFrames, write_kitti_object

    size = tuple(args.image_size)
    frames = SyntheticFrames(args.frames, seed=args.seed, config=SimulatorConfig.kitti_like(size))
    ids = write_kitti_object([frames[i] for i in range(len(frames))], args.out, overwrite=args.force)
    print(f"wrote {len(ids)} simulated frames to {args.out} (KITTI object layout: image_2/, velodyne/, calib/)")
    return 0


def _cmd_cascade(args: argparse.Namespace) -> int:
    from kcalib.models import CalibDNN, Cascade

    cascade = Cascade([CalibDNN.load(path) for path in args.stages])
    cascade.save(args.out, overwrite=args.force)
    print(f"wrote {args.out}: a cascade of {len(cascade)} stages ({', '.join(args.stages)})")
    return 0


REFINE_OBJECTIVES = ("nmi", "edges", "soft_edges")  # kcalib.refine.OBJECTIVES, without importing torch to parse
CHECK_AXES = ("tx", "ty", "tz", "rx", "ry", "rz")  # kcalib.refine.AXES, likewise


def _add_grid_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--grid-candidates",
        type=int,
        metavar="N",
        help="the N best poses of a 5-deg rotation grid about the start join the candidates (default: 3 when the "
        "cameras look around, with --camera-rig two cameras 90 deg or more apart, else 0; kcalib.refine.rotation_grid)",
    )


def _add_refine_options(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--refine", nargs="?", const="nmi", choices=REFINE_OBJECTIVES, help=f"{what}; default nmi")
    p.add_argument("--refine-steps", type=int, default=40, help="optimiser steps per coarse-to-fine scale")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of every ``kcalib`` command."""
    parser = argparse.ArgumentParser(prog="kcalib", description="CalibDNN LiDAR-camera extrinsic calibration.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "train",
        help="train a CalibDNN model",
        epilog=TRAIN_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--preset",
        default="cpu-small",
        help="paper, cpu-small (default), cpu-small-fine (a second cascade stage) or cpu-small-late",
    )
    p.add_argument("--out", required=True, help="output folder (metrics.csv, last.pt, model.pt)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    p.add_argument("--data", help='"synthetic", a KITTI object split, or a folder (see kcalib.data.FolderFrames)')
    p.add_argument("--epochs", type=int)
    p.add_argument("--samples-per-epoch", type=int)
    p.add_argument("--num-scenes", type=int, help="simulated training scenes")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--weight-decay", type=float, help="L2 regularisation (the paper uses it on RELLIS-3D)")
    p.add_argument("--max-rot-deg", type=float, help="miscalibration range, degrees per rotation-vector component")
    p.add_argument("--max-trans-m", type=float, help="miscalibration range, metres per translation component")
    p.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--init-from", help="initialise the weights from this model checkpoint (cascade stages)")
    p.add_argument("--seed", type=int)
    p.add_argument("--device", help="cpu, cuda or auto")
    p.add_argument("--workers", type=int, help="DataLoader workers")
    p.add_argument("--checkpoint-every", type=int, help="also checkpoint every N steps")
    p.add_argument("--max-steps", type=int, help="stop after this many optimizer steps in total")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override any setting of kcalib.train.TrainConfig, or model.<setting> of CalibDNNConfig "
        "(value as JSON); repeatable",
    )
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser(
        "eval",
        help="evaluate a model on a fixed test set (paper metrics, JSON/CSV, figures)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""examples:
  kcalib eval --out runs/eval-sim                                  # shipped checkpoint, 200 simulated samples
  kcalib eval --data ../shared/data/kitti_object/training --samples 70 --out runs/eval-kitti
  kcalib eval --model runs/cpu-small/model.pt --perturbations runs/eval-sim/perturbations.csv --out runs/eval2
  kcalib eval --model kcalib/checkpoints/cpu-small.pt --refine --out runs/eval-sim-refined   # network, then NMI
  kcalib eval --model kcalib/checkpoints/cpu-small.pt --refine --no-network --out runs/eval-sim-nmi   # NMI alone
""",
    )
    p.add_argument("--model", help="CalibDNN or Cascade checkpoint (default: the shipped cpu-small model)")
    p.add_argument("--data", default="synthetic", help='"synthetic" (held-out scenes), a KITTI split or a folder')
    p.add_argument("--scenes", type=int, default=40, help="simulated test scenes")
    p.add_argument("--samples", type=int, default=200, help="test pairs (frames taken in turn)")
    p.add_argument("--perturbations", help="CSV of fixed perturbations (as written by a previous eval)")
    p.add_argument("--max-rot-deg", type=float, default=10.0)
    p.add_argument("--max-trans-m", type=float, default=0.25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=4)
    _add_refine_options(p, "after the network, refine each sample on its own frame (no training)")
    p.add_argument(
        "--refine-scales",
        type=float,
        nargs="+",
        default=[4.0, 2.0, 1.0],
        help="coarse-to-fine smoothing, pixels (fine: the network estimate is close)",
    )
    p.add_argument(
        "--no-network",
        action="store_true",
        help="with --refine: refine from the perturbed start (--model sets the input size)",
    )
    _add_output_options(p)
    p.set_defaults(func=_cmd_eval)

    raw = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser(
        "demo",
        help="calibrate a simulated, randomly miscalibrated frame with the shipped model",
        epilog="example:\n  kcalib demo --seed 3 --out demo",
        formatter_class=raw,
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model", help="CalibDNN or cascade checkpoint (default: the shipped model)")
    _add_output_options(p, "kcalib-demo")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "calibrate",
        help="calibrate your own frame(s)",
        formatter_class=raw,
        epilog="""examples:
  kcalib calibrate --image 000001.png --points 000001.bin --calib calib/000001.txt --out result
  kcalib calibrate --image images/ --points scans/ --calib calib.yaml --init T_init.json --out results
  kcalib calibrate --image images/ --points scans/ --calib calib.yaml --per-frame --out per-frame
  kcalib calibrate --data ../shared/data/nuscenes_keyframe --camera-rig --out rig   # six cameras, one LiDAR
  kcalib calibrate --data 2011_09_26/2011_09_26_drive_0005_sync --max-frames 20 --out drive5   # KITTI raw drive
  kcalib calibrate --bag run.bag --image-topic /camera/image_raw --points-topic /velodyne_points \\
      --init T_init.yaml --max-frames 20 --out result          # K from the bag's /camera/camera_info

A folder of frames (or a bag) gives one extrinsic for the rig (T_cam_lidar.json/.yaml/.txt), the ROS commands and
URDF joint that publish it (T_cam_lidar_ros.txt), the health check of it (check.json, check.png) and an overlay
per frame.
""",
    )
    p.add_argument("--image", help="image file, or a folder of images")
    p.add_argument("--points", help="scan (.bin/.npy/.pcd/.ply), or a folder of scans (matched by name)")
    p.add_argument(
        "--data",
        help="instead of --image/--points/--calib: a KITTI object split or raw drive, a folder of frames, a "
        "nuScenes keyframe or a nuScenes release (v1.0-* tables and samples/), whose calibration is the start",
    )
    p.add_argument("--ids", nargs="*", help="with --data: KITTI frame ids or nuScenes camera names (default: all)")
    _add_camera_rig_option(p, "with --data, one extrinsic (the first camera's; --init) is searched")
    p.add_argument(
        "--calib",
        help="K and T_cam_lidar: KITTI object/raw .txt, K:/D:/T: text, or JSON/YAML (see kcalib.data.calibration_io);"
        " or a calib/ folder with one file per frame, matched by name (with --bag: optional, K and/or the start)",
    )
    p.add_argument("--init", help="initial T_cam_lidar (JSON/YAML/KITTI txt); default: the one in --calib")
    p.add_argument("--model")
    p.add_argument(
        "--per-frame",
        action="store_true",
        help="the network's estimate for every frame on its own, instead of one extrinsic for the rig",
    )
    p.add_argument("--no-network", action="store_true", help="search from --init alone (no network candidates)")
    _add_grid_option(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the search")
    _add_output_options(p, "kcalib-calibration")
    _add_bag_options(p)
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser(
        "check",
        help="is this extrinsic right? the score around it along each axis, with a verdict",
        formatter_class=raw,
        epilog="""examples:
  kcalib check --data ../shared/data/kitti_object/training --ids 000001 000002 000003 --out check
  kcalib check --data my_rig_folder --calib result/T_cam_lidar.json --out check
  kcalib check --bag run_ros2/ --image-topic /cam/image --points-topic /points --calib result/T_cam_lidar.yaml \\
      --max-frames 10 --out check
""",
    )
    _add_frame_options(p)
    p.add_argument("--calib", help="T_cam_lidar to check (JSON/YAML/KITTI txt); default: the data's calibration")
    p.add_argument("--blur", type=float, default=1.0, help="image blur of the check, pixels")
    _add_camera_rig_option(p, "checked as one extrinsic, the first camera's (--calib)")
    _add_output_options(p, "kcalib-check")
    _add_bag_options(p)
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser(
        "refine",
        help="refine an extrinsic over frames that share it (no training)",
        formatter_class=raw,
        epilog="""examples:
  kcalib refine --data ../shared/data/kitti_object/training --ids 000001 000002 000003 --init T.json --out r
  kcalib refine --data my_rig_folder --model runs/cpu-small/model.pt --out r   # CalibDNN first, then refine
""",
    )
    _add_frame_options(p)
    p.add_argument("--init", help="initial T_cam_lidar (JSON/YAML/KITTI txt); default: the data's calibration")
    p.add_argument("--calib", help="with --bag: a calibration file with K and/or the starting extrinsic")
    p.add_argument("--model", help="run this CalibDNN on every frame first and refine from its best estimate")
    p.add_argument("--objective", default="nmi", choices=REFINE_OBJECTIVES)
    p.add_argument("--restarts", type=int, default=2, help="extra perturbed starts (their spread is reported)")
    p.add_argument("--steps", type=int, default=40, help="optimiser steps per coarse-to-fine scale")
    _add_output_options(p, "kcalib-refinement")
    _add_bag_options(p)
    p.set_defaults(func=_cmd_refine)

    p = sub.add_parser(
        "eval-refine",
        help="measure refinement on fixed miscalibrations of one calibration",
        formatter_class=raw,
        epilog="""examples:
  kcalib eval-refine --data ../shared/data/kitti_object/training --ids 000001 000002 000003 000004 000005 \\
      --samples 8 --max-rot-deg 2 --max-trans-m 0.1 --out runs/dev-small          # the fixed protocol, small start
  kcalib eval-refine --data ../shared/data/kitti_object/training --out runs/refine-small
  kcalib eval-refine --data ../shared/data/kitti_object/training --max-rot-deg 10 --max-trans-m 0.25 \\
      --model runs/cpu-small/model.pt --out runs/refine-paper
  kcalib eval-refine --bag run.bag --image-topic /cam/image --points-topic /points --calib truth.yaml \\
      --max-frames 6 --out runs/refine-bag                     # --calib: the extrinsic taken as the truth
  kcalib eval-refine --data ../shared/data/nuscenes_keyframe --camera-rig --samples 8 --out runs/refine-nuscenes
""",
    )
    _add_truth_options(p)
    p.add_argument(
        "--method",
        default="rig",
        choices=("rig", "ascent"),
        help="rig: kcalib.refine.calibrate_rig (default); ascent: gradient ascent (kcalib.refine.refine)",
    )
    p.add_argument("--samples", type=int, default=10)
    p.add_argument("--max-rot-deg", type=float, default=2.0)
    p.add_argument("--max-trans-m", type=float, default=0.1)
    p.add_argument("--objective", default="nmi", choices=REFINE_OBJECTIVES)
    p.add_argument("--restarts", type=int, default=0)
    p.add_argument("--steps", type=int, default=40, help="optimiser steps per coarse-to-fine scale")
    p.add_argument("--model", help="start from this CalibDNN's per-frame estimates")
    p.add_argument("--no-single", action="store_true", help="skip the single-frame refinements")
    _add_grid_option(p)
    _add_camera_rig_option(p, "one unknown, the first camera's extrinsic")
    p.add_argument("--seed", type=int, default=0)
    _add_output_options(p)
    _add_bag_options(p)
    p.set_defaults(func=_cmd_eval_refine)

    p = sub.add_parser(
        "eval-check",
        help="does kcalib check tell the true calibration from one moved along an axis?",
        formatter_class=raw,
        epilog="""examples:
  kcalib eval-check --data ../shared/data/kitti_object/training --ids 000001 000002 000003 000004 000005 --out ec
  kcalib eval-check --bag run.bag --image-topic /cam/image --points-topic /points --calib truth.yaml --out ec
""",
    )
    _add_truth_options(p)
    p.add_argument("--rot-deg", type=float, default=1.0, help="rotation move per axis, degrees")
    p.add_argument("--trans-m", type=float, default=0.05, help="translation move per axis, metres")
    p.add_argument("--blur", type=float, default=1.0, help="image blur of the check, pixels")
    p.add_argument("--axes", nargs="+", default=list(CHECK_AXES), choices=CHECK_AXES, help="axes to move (default all)")
    _add_camera_rig_option(p, "the first camera's extrinsic is moved")
    p.add_argument("--seed", type=int, default=0)
    _add_output_options(p)
    _add_bag_options(p)
    p.set_defaults(func=_cmd_eval_check)

    p = sub.add_parser(
        "cascade",
        help="join trained models into one cascade checkpoint (applied in the given order)",
        formatter_class=raw,
        epilog="""example:
  kcalib cascade runs/stage0/model.pt runs/stage1/model.pt --out runs/cascade.pt
  kcalib eval --model runs/cascade.pt --out runs/eval-cascade
""",
    )
    p.add_argument("stages", nargs="+", help="CalibDNN checkpoints (model.pt or last.pt), largest range first")
    _add_output_options(p, what="cascade checkpoint to write")
    p.set_defaults(func=_cmd_cascade)

    p = sub.add_parser(
        "synth",
        help="write simulated frames in the KITTI object layout",
        formatter_class=raw,
        epilog="example:\n  kcalib synth --frames 10 --out sim/training",
    )
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--image-size", type=int, nargs=2, default=(375, 1242), metavar=("H", "W"))
    _add_output_options(p)
    p.set_defaults(func=_cmd_synth)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: user mistakes (missing files, bad values) print one line and exit with status 2."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except FileExistsError as err:
        hint = " (pass --force to overwrite)" if hasattr(args, "force") else ""
        if args.command == "train":
            hint = " (pass --resume to continue that run, or another --out)"
        print(f"kcalib {args.command}: error: {err}{hint}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as err:
        print(f"kcalib {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""``kcalib train``, ``cascade``, ``synth`` and ``demo``: the network and the simulator."""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from kcalib.cli._shared import load_model_option, pictures


def cmd_train(args: argparse.Namespace) -> int:
    """Run ``kcalib train``: a preset with the given overrides, or a resumed run."""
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


DEMO_IMAGE_SIZE = (188, 621)


def cmd_demo(args: argparse.Namespace) -> int:
    """Run ``kcalib demo``: the network on one simulated frame, then the rig calibration over several, with pictures."""
    import torch

    from kcalib.data import SimulatorConfig, SyntheticFrames, split_seed, write_calibration
    from kcalib.eval import format_table
    from kcalib.eval.evaluate import EvalReport
    from kcalib.eval.metrics import summarize_errors
    from kcalib.geometry import pose_errors, random_miscalibration

    if args.frames < 0:
        raise ValueError(f"--frames must be >= 0, got {args.frames}")
    model, checkpoint = load_model_option(args.model)
    # Half KITTI's size: the network resizes what it is given, and the rig search gains from the detail (4 frames of
    # seeds 0-3: 0.02-0.05 deg / 0.9-1.9 cm at this size, `kcalib demo --seed N`; 0.14-0.32 deg / 2.3-5.3 cm at the
    # network's 96 x 320, a script not kept).
    config = SimulatorConfig.kitti_like(DEMO_IMAGE_SIZE)
    if args.frames:  # scenes of one rig: no per-scene mount, lever arm or focal jitter
        config = replace(config, mount_rot_deg=0.0, lever_arm_m=0.0, focal_jitter=0.0)
    scenes = SyntheticFrames(max(1, args.frames), seed=split_seed("test", 10_000 + args.seed), config=config)
    frames = [scenes[i] for i in range(len(scenes))]
    frame = frames[0]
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
    for path in (out / "demo_overlay.png", out / "demo_edges.png", out / "demo_calibration.json"):
        if path.exists() and not args.force:
            raise FileExistsError(f"{path} exists")
    print(f"kcalib demo: simulated scene {frame.name}, a random +-10 deg / +-0.25 m miscalibration (seed {args.seed}),")
    print(f"calibrated with {checkpoint}")
    print(format_table(report))
    T_result, label = T_pred, "network"
    if args.frames:
        from kcalib.refine import calibrate_rig

        rig = calibrate_rig(frames, T_init, model=model, check=False)
        T_result, label = rig.T_cam_lidar, "rig calibration"
        print(
            f"rig calibration over {len(frames)} frames of this rig (kcalib.refine.calibrate_rig, the network's "
            f"estimates among the candidates): {_say_errors(pose_errors(T_result[None], frame.T_cam_lidar[None]))} "
            f"in {rig.seconds:.1f} s; winner: {rig.winner}"
        )
    figures = pictures(frame, T_init, T_result, frame.T_cam_lidar, out / "demo", args.force, label=label)
    result = write_calibration(out / "demo_calibration.json", T_result, overwrite=args.force)
    print(
        f"wrote {figures[0]} (RGB; depth with T_init, the {label}, ground truth), {figures[1]} (image and LiDAR "
        f"depth edges on a crop) and {result}"
    )
    return 0


def _say_errors(errors) -> str:
    """One pose's errors as ``0.05 deg / 0.4 cm (roll ..., X ... cm)``."""
    rotation = ", ".join(f"{k} {float(getattr(errors, k)):.2f}" for k in ("roll", "pitch", "yaw"))
    translation = ", ".join(f"{k.upper()} {100 * float(getattr(errors, k)):.1f}" for k in ("x", "y", "z"))
    size = f"{float(errors.angle):.2f} deg / {100 * float(errors.translation):.1f} cm"
    return f"{size} ({rotation} deg; {translation} cm)"


def cmd_synth(args: argparse.Namespace) -> int:
    """Run ``kcalib synth``: write simulated frames in the KITTI object layout."""
    from kcalib.data import SimulatorConfig, SyntheticFrames, write_kitti_object

    size = tuple(args.image_size)
    frames = SyntheticFrames(args.frames, seed=args.seed, config=SimulatorConfig.kitti_like(size))
    ids = write_kitti_object([frames[i] for i in range(len(frames))], args.out, overwrite=args.force)
    print(f"wrote {len(ids)} simulated frames to {args.out} (KITTI object layout: image_2/, velodyne/, calib/)")
    return 0


def cmd_cascade(args: argparse.Namespace) -> int:
    """Run ``kcalib cascade``: join trained models into one cascade checkpoint."""
    from kcalib.models import CalibDNN, Cascade

    cascade = Cascade([CalibDNN.load(path) for path in args.stages])
    cascade.save(args.out, overwrite=args.force)
    print(f"wrote {args.out}: a cascade of {len(cascade)} stages ({', '.join(args.stages)})")
    return 0

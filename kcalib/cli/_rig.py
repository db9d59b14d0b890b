"""``kcalib calibrate``, ``check`` and ``refine``: one extrinsic for a rig, and its health check."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from kcalib.cli._shared import (
    bag_frames,
    camera_mounts,
    file_stem,
    frames_of,
    leave_out_repeats,
    load_model_option,
    picture_indices,
    pictures,
    range_split_option,
    reach_option,
    require_one_calibration,
    say_repeats,
    say_written,
    with_lidar_elevation,
    write_json,
)

UNCERTAINTY_NOTE = (
    "(+-: the spread of each peak over the frames, a bootstrap; with one frame a quarter of the peak's width. An error "
    "that every frame shares does not show in it: read it as a lower bound)"
)


def _calibrate_frames(args: argparse.Namespace):
    """Return the frames of ``kcalib calibrate``, the start, the output's frame names and the bag report."""
    from kcalib.data import read_calibration_file
    from kcalib.data.folder import open_image_scan_pairs

    if args.data:
        if args.bag or args.image or args.points:
            raise ValueError("give --data, --bag or --image/--points, one of them")
        from kcalib.data import read_extrinsic

        frames, camera_frame = frames_of(args)
        require_one_calibration(frames, args.camera_rig)
        T_init = read_extrinsic(args.init) if args.init else frames[0].T_cam_lidar
        camera = frames[0].name if args.camera_rig else camera_frame
        names = {"parent": camera, "child": "lidar", **_lens_of(frames[0])}
        return frames, T_init, names, None
    if args.camera_rig:
        raise ValueError("--camera-rig needs --data (frames that carry each camera's calibration)")
    if args.bag:
        if args.image or args.points:
            raise ValueError("give --bag or --image/--points, not both")
        frames, report = bag_frames(args, args.calib, args.init)
        camera = report.camera_frame or (read_calibration_file(args.calib).camera_frame if args.calib else "camera")
        names = {"parent": camera, "child": report.lidar_frame or "lidar", **_lens_of(frames[0])}
        return frames, frames[0].T_cam_lidar, names, report
    if not (args.image and args.points and args.calib):
        raise ValueError("give --image, --points and --calib (or --bag with its topics)")
    frames, camera_frame = open_image_scan_pairs(args.image, args.points, args.calib, args.init)
    frames = with_lidar_elevation(frames, args)
    names = {"parent": camera_frame, "child": "lidar", **_lens_of(frames[0])}
    T_init = frames[0].T_cam_lidar
    return frames, T_init, names, None


def _lens_of(frame) -> dict:
    """Return a frame's camera as :func:`kcalib.data.write_calibration_files` takes it: K, distortion, model."""
    return {"K": frame.K, "distortion": frame.distortion, "model": frame.camera_model}


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Run ``kcalib calibrate``: one extrinsic for the rig (or the network per frame), its check and pictures."""
    from dataclasses import asdict

    from kcalib.data import write_calibration_files

    if args.per_frame and args.no_network:
        raise ValueError("--per-frame gives the network's estimate per frame; it cannot be combined with --no-network")
    if args.per_frame and args.hold:
        raise ValueError("--per-frame gives the network's estimate per frame; --hold applies to the rig calibration")
    if args.per_frame and args.restarts:
        raise ValueError(
            "--per-frame gives the network's estimate per frame; --restarts applies to the rig calibration"
        )
    if args.restarts < 0:
        raise ValueError(f"--restarts must be >= 0, got {args.restarts}")
    if args.per_frame and args.reach is not None:
        raise ValueError("--per-frame gives the network's estimate per frame; --reach applies to the rig calibration")
    if args.per_frame and args.range_split is not None:
        raise ValueError(
            "--per-frame gives the network's estimate per frame; --range-split applies to the rig calibration"
        )
    import torch

    model, checkpoint = load_model_option(args.model)
    frames, T_init, names, bag_report = _calibrate_frames(args)
    out = Path(args.out)
    mounts = camera_mounts(frames) if args.camera_rig else torch.eye(4).expand(len(frames), 4, 4)
    if args.per_frame:
        for frame, mount in zip(frames, mounts, strict=True):
            start = mount @ T_init
            T_pred = model.calibrate(frame.image, frame.points, frame.camera, start)
            stem = file_stem(frame.name)
            written = write_calibration_files(
                out, T_pred, stem=f"{stem}_T_cam_lidar", overwrite=args.force, **{**names, **_lens_of(frame)}
            )
            written += pictures(frame, start, T_pred, None, out / stem, args.force, "network estimate")
            print(f"{frame.name}: wrote " + ", ".join(str(p) for p in written))
        print(f"model {checkpoint}")
        return 0
    from kcalib.eval import plot_landscape
    from kcalib.refine import calibrate_rig

    model = None if args.no_network else model
    with warnings.catch_warnings():  # print_rig names the frames left out as repeats, in its own words
        warnings.filterwarnings("ignore", message=".*repeat an earlier frame's scene")
        result = calibrate_rig(
            frames,
            T_init,
            model=model,
            seed=args.seed,
            mounts=mounts if args.camera_rig else None,
            grid_candidates=args.grid_candidates,
            veto_restarts=args.veto_restarts,
            hold=args.hold,
            restarts=args.restarts,
            **reach_option(args),
            **range_split_option(args),
        )
    print_rig(result, len(frames), None if args.no_network else checkpoint)
    record = {"rig_calibration": result.to_dict()}
    if args.lidar_elevation:
        record["lidar_elevation_deg"] = args.lidar_elevation
        record["lidar_elevation_note"] = (
            "this extrinsic maps the LiDAR points with every elevation raised by lidar_elevation_deg "
            "(kcalib.geometry.raise_elevation); apply the same to the scans that use it"
        )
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
                stem=f"{file_stem(frame.name)}_T_cam_lidar",
                overwrite=args.force,
                **{**names, "parent": frame.name, **_lens_of(frame)},
            )
    written.append(write_json(out / "check.json", result.check.to_dict(), args.force))
    written.append(plot_landscape(result.check, out / "check.png", overwrite=args.force))
    verdict = result.check.summary().splitlines()[0]
    title = f"rig result: {result.winner}; the check: {verdict}"
    drawn = picture_indices([f.name for f in frames], args.pictures, first=result.disagreeing_frames)
    shown, label = drawn_result(result)
    for i in drawn:
        start, end = mounts[i] @ T_init, mounts[i] @ shown
        written += pictures(frames[i], start, end, None, out / file_stem(frames[i].name), args.force, title, label)
    print(say_written(written, [file_stem(f.name) for f in frames]))
    _say_pictures(len(drawn), len(frames))
    return 0


def drawn_result(result):
    """Return the pose to draw beside the start and its panel's name: a kept start beside what the search proposed.

    So the user can judge what the frames would not support. ``result`` is a :class:`kcalib.refine.RigCalibration`.
    """
    import torch

    searched = result.T_searched
    if result.accepted or searched is None or result.T_init is None or torch.equal(searched, result.T_init):
        return result.T_cam_lidar, "result"
    return searched, "the search's result (not taken)"


def _say_pictures(drawn: int, count: int) -> None:
    if 0 < drawn < count:  # none: asked for with --pictures 0
        print(f"pictures of {drawn} of {count} frames (--pictures N for more; each costs a few seconds)")


def _say_move(move: dict[str, float]) -> str:
    """``move`` (:func:`kcalib.geometry.extrinsic_change`) as ``size (per axis)`` in cm and deg, camera axes."""
    translation = ", ".join(f"{axis} {move[axis]:+.2f}" for axis in ("tx", "ty", "tz"))
    rotation = ", ".join(f"{axis} {move[axis]:+.3f}" for axis in ("rx", "ry", "rz"))
    return (
        f"{move['angle']:.2f} deg / {move['translation']:.2f} cm "
        f"({translation} cm; {rotation} deg; camera axes: x right, y down, z forward)"
    )


def print_rig(result, count: int, checkpoint) -> None:
    source = f"start and network {checkpoint} on every frame" if checkpoint else "start only (no network)"
    # The restarts' grid poses (named "... (worst frame)") are not candidates of the first search; said below.
    grid = sum(name.startswith("rotation grid") and "(worst frame)" not in name for name in result.candidates)
    if grid:
        source += f", and the {grid} best of a rotation grid about the start"
    if result.repeats:
        print(say_repeats(result.repeats, count))
    print(f"one extrinsic from {count - len(result.repeats)} frame(s), candidates: {source}")
    print(f"winner: {result.winner}; score {result.start_score:.5f} -> {result.score:.5f} in {result.seconds:.1f} s")
    move = result.correction
    if result.accepted and move:
        print(f"moved from the start by {_say_move(move)}")
    proposed = result.searched_correction
    if not result.accepted and proposed and proposed["angle"] + proposed["translation"] > 0:
        print(
            f"kept the start; the search's result, not taken, lay {_say_move(proposed)} from it "
            "(search_result_T_cam_lidar in the calibration file)"
        )
    if result.unseen_rotation:
        tried = ""
        if result.veto_restarts:
            plural = "s" * (result.veto_restarts > 1)
            tried = f" (and {result.veto_restarts} restart{plural} from a rotation grid found none)"
        elif result.restart_poses:
            tried = f" (and none of {result.restart_poses} poses of a rotation grid climbed to one the frames see)"
        print(
            f"warning: the frames cannot see the search result's {', '.join(result.unseen_rotation)}: it sits on a "
            f"false maximum, so the start was kept{tried}; the start is probably farther off than the search reaches "
            "from it: give a start within a few degrees, or the network's estimates (--model; the default unless "
            "--no-network)"
        )
    elif result.veto_restarts and result.accepted:
        print(
            "the first search's result was refused as a false maximum (the frames could not see its rotation, or it "
            f"moved far without paying); this result comes from restart {result.veto_restarts}, from the best of "
            f"{result.restart_poses} poses of a rotation grid about the start whose rotation the frames see"
        )
    if result.at_reach_edge:
        print(
            f"warning: the search's result lies at the edge of its reach along {', '.join(result.at_reach_edge)}: the "
            "start may be farther off than the reach allows (--reach), or the search ran into a false maximum there"
        )
    if result.disagreeing_frames and count >= 3:
        print(
            f"{len(result.disagreeing_frames)} of {count} frames score the search result below the start: "
            + ", ".join(result.disagreeing_frames)
            + " (a moving object, a time offset or a false maximum there; look at their overlays)"
        )
    if result.check is not None:
        print(result.check.summary())
        print(UNCERTAINTY_NOTE)
        unsearched = [a for a in result.kept_axes if a not in result.held]
        if unsearched:
            print(
                f"{', '.join(unsearched)} stayed at the start (not searched from these frames): their lines say "
                "whether the frames see them off, not that the start is right there"
            )
        if result.check.unseen_rotation:
            if not result.unseen_rotation:  # else said above, of the search result the start replaced
                print(
                    "warning: the frames disagree about this extrinsic's rotation: it is probably off by a degree or "
                    "more; give a start within a few degrees, or the network's estimates (--model)"
                )
        elif not result.reliable:
            needed = max(
                (a.frames_needed or 0 for name, a in result.check.axes.items() if name not in result.held), default=0
            )
            more = f"about {needed} frames like these in all, " if needed else ""
            print(
                "warning: not every axis is observable from these frames; the result is unreliable along them "
                f"(add frames: {more}with near structure on both sides of the image)"
            )
            unseen = [
                a
                for a in ("tx", "ty", "tz")
                if result.check.axes[a].verdict.startswith("not observable") and a not in result.kept_axes
            ]
            if result.accepted and move and unseen:
                moves = ", ".join(f"{a} {move[a]:+.2f} cm" for a in unseen)
                print(
                    f"the search moved {moves} from the start, along what these frames cannot observe; if the "
                    f"start's value is measured on the rig, keep it there: --hold {' '.join(unseen)}"
                )


def cmd_check(args: argparse.Namespace) -> int:
    """Run ``kcalib check``: the score along each axis around an extrinsic, with a verdict per axis."""
    from kcalib.data import read_extrinsic
    from kcalib.eval import plot_edge_check, plot_landscape
    from kcalib.refine import health_check

    if args.image or args.points:
        if args.bag or args.data or not (args.image and args.points and args.calib):
            raise ValueError("give --image, --points and --calib (K and the extrinsic to check), or --data, or --bag")
        from kcalib.data.folder import open_image_scan_pairs

        frames, _ = open_image_scan_pairs(args.image, args.points, args.calib)
        frames = with_lidar_elevation(frames, args)
        T = frames[0].T_cam_lidar
    elif args.bag:
        if not args.calib:
            raise ValueError("--bag needs --calib: the extrinsic to check (and K unless the bag has camera info)")
        frames, _ = bag_frames(args, args.calib, None)
        T = frames[0].T_cam_lidar
    else:
        frames, _ = frames_of(args)
        require_one_calibration(frames, args.camera_rig)
        T = read_extrinsic(args.calib) if args.calib else frames[0].T_cam_lidar
    frames, mounts = leave_out_repeats(frames, camera_mounts(frames) if args.camera_rig else None)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    check = health_check(frames, T, mounts, blur_px=args.blur, **range_split_option(args))
    print(
        f"kcalib check: {len(frames)} frame(s) of {args.bag or args.data or args.image} around "
        f"{'--calib ' + args.calib if args.calib else 'the data calibration'}"
    )
    print(check.summary())
    print(UNCERTAINTY_NOTE)
    record = check.to_dict()
    if args.lidar_elevation:
        record["lidar_elevation_deg"] = args.lidar_elevation
    if args.elevation_profile:
        from kcalib.refine import elevation_profile

        profile = elevation_profile(frames, T, mounts=mounts)
        record["lidar_elevation"] = profile.to_dict()
        print(say_elevation(profile, args.lidar_elevation))
    written = [
        write_json(out / "check.json", record, args.force),
        plot_landscape(check, out / "check.png", overwrite=args.force),
    ]
    verdict = check.summary().splitlines()[0]
    drawn = picture_indices([f.name for f in frames], args.pictures)
    for i in drawn:
        frame = frames[i]
        written.append(
            plot_edge_check(
                frame.image,
                frame.points,
                frame.camera,
                {"checked extrinsic": T if mounts is None else mounts[i] @ T},
                out / f"{file_stem(frame.name)}_edges.png",
                overwrite=args.force,
                title=verdict,
            )
        )
    print(say_written(written, [file_stem(f.name) for f in frames]))
    _say_pictures(len(drawn), len(frames))
    return 0


def say_elevation(profile, given: float) -> str:
    """Say what an elevation profile found, for points already raised by ``given`` degrees (``--lidar-elevation``)."""
    gains = ", ".join(f"{d:+.1f}: {1e3 * g:+.2f}" for d, g in zip(profile.degrees, profile.gains, strict=True))
    lines = [f"LiDAR elevation offset (deg: score gain x 1e-3 over none, the pose searched again at each): {gains}"]
    if profile.best_deg != 0.0 and profile.significant:
        lines.append(
            f"the scan fits better with its elevation raised by {profile.best_deg:+.1f} deg more (significant over "
            f"the frames): calibrate again with --lidar-elevation {given + profile.best_deg:g}"
        )
    else:
        lines.append(f"no elevation offset fits significantly better (best {profile.best_deg:+.1f} deg)")
    return "\n".join(lines)


def _print_refinement(result) -> None:
    curvature = ", ".join(f"{v:.3g}" for v in result.curvature.tolist())
    print(
        f"refinement: score {result.initial_score:.4f} -> {result.score:.4f} in {result.seconds:.1f} s; "
        f"curvature (tx, ty, tz, rx, ry, rz) [{curvature}]; restart spread {result.restart_spread_deg:.2f} deg / "
        f"{100 * result.restart_spread_m:.1f} cm"
    )


def cmd_refine(args: argparse.Namespace) -> int:
    """Run ``kcalib refine``: gradient ascent of one objective over the frames."""
    from kcalib.data import read_extrinsic, write_calibration_files
    from kcalib.refine import calibrate_and_refine, refine

    if args.bag:
        frames, report = bag_frames(args, args.calib, args.init)
        camera_frame, lidar_frame = report.camera_frame or "camera", report.lidar_frame or "lidar"
    else:
        frames, camera_frame = frames_of(args)
        lidar_frame = "lidar"
    T_init = read_extrinsic(args.init) if args.init else frames[0].T_cam_lidar
    kwargs = {"objective": args.objective, "restarts": args.restarts, "steps_per_scale": args.steps}
    if args.model:
        model, _ = load_model_option(args.model)
        result = calibrate_and_refine(model, frames, T_init, **kwargs)
    else:
        result = refine(frames, T_init, **kwargs)
    _print_refinement(result)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    quality = {"refinement": {"objective": args.objective, "frames": len(frames), **result.to_dict()}}
    names = {"parent": camera_frame, "child": lidar_frame, **_lens_of(frames[0])}
    written = write_calibration_files(out, result.T_cam_lidar, extra=quality, overwrite=args.force, **names)
    print(say_written(written, [file_stem(f.name) for f in frames]))
    return 0

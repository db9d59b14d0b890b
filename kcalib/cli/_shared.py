"""What the commands share: opening frames (``--data``, ``--bag``), the model, and writing outputs."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from kcalib.data.frame import evenly_spaced


def load_model_option(path: str | None):
    """Load the model of ``--model`` (a checkpoint path; ``None``: the default); return it and where it came from."""
    from kcalib.models.checkpoint import DEFAULT_MODEL, load_model

    return load_model(path), Path(path) if path else DEFAULT_MODEL


def pictures(
    frame, T_init, T_pred, T_gt, stem: Path, force: bool, title: str | None = None, label: str = "result"
) -> list[Path]:
    """Write ``{stem}_overlay.png`` (depth over the image) and ``{stem}_edges.png`` (edges on a zoomed crop).

    The panels show ``T_init``, ``T_pred`` (named ``label``) and ``T_gt`` when given, each ``(4, 4)``.
    """
    from kcalib.eval import plot_edge_check, plot_overlays, pose_error_title
    from kcalib.render import depth_map

    poses = {"start (T_init)": T_init, label: T_pred} | ({"ground truth": T_gt} if T_gt is not None else {})
    if T_gt is not None:
        title = pose_error_title(T_init, T_gt, "start") + "; " + pose_error_title(T_pred, T_gt)
    depths = {name: depth_map(frame.points, frame.camera, T, frame.image_size) for name, T in poses.items()}
    overlay = plot_overlays(frame.image, depths, f"{stem}_overlay.png", overwrite=force, title=title)
    edges = plot_edge_check(
        frame.image, frame.points, frame.camera, poses, f"{stem}_edges.png", overwrite=force, title=title
    )
    return [overlay, edges]


def bag_frames(args: argparse.Namespace, calib: str | None, init: str | None):
    """Open the frames of ``--bag`` (``calib``, ``init`` go to :func:`kcalib.data.open_bag`); print its report."""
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
    return with_lidar_elevation(frames, args), bag.report


def range_split_option(args: argparse.Namespace) -> dict:
    """``calibrate_rig``'s ``range_split_m`` from ``--range-split`` (not given: its default; 0: no split)."""
    if args.range_split is None:
        return {}
    if args.range_split < 0:
        raise ValueError(f"--range-split must be >= 0 metres (0: one histogram), got {args.range_split:g}")
    return {"range_split_m": args.range_split or None}


def reach_option(args: argparse.Namespace) -> dict:
    """``calibrate_rig``'s ``max_rot_deg`` and ``max_trans_m`` from ``--reach DEG M`` (not given: its defaults)."""
    if args.reach is None:
        return {}
    degrees, metres = args.reach
    if not (degrees > 0 and metres > 0):
        raise ValueError(f"--reach must be two positive numbers, degrees and metres, got {degrees:g} {metres:g}")
    return {"max_rot_deg": degrees, "max_trans_m": metres}


def with_lidar_elevation(frames: list, args: argparse.Namespace) -> list:
    """Return the frames with every point's elevation raised by ``--lidar-elevation`` degrees (when given)."""
    degrees = getattr(args, "lidar_elevation", 0.0)
    if not degrees:
        return frames
    import dataclasses

    from kcalib.geometry import raise_elevation

    print(f"every LiDAR point's elevation raised by {degrees:+g} deg (--lidar-elevation)")
    return [dataclasses.replace(f, points=raise_elevation(f.points, degrees)) for f in frames]


def frames_of(args: argparse.Namespace) -> tuple[list, str]:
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
    return with_lidar_elevation(frames, args), getattr(source, "camera_frame", "camera")


def truth_frames(args: argparse.Namespace, group: bool = True) -> list:
    """Return the largest calibration group of ``--data`` or ``--bag`` (all frames with ``group=False``)."""
    from kcalib.eval import group_by_calibration

    if args.bag:
        if not args.calib:
            raise ValueError("--bag needs --calib: the extrinsic taken as the truth (and K unless the bag has one)")
        frames, _ = bag_frames(args, args.calib, None)
    else:
        if args.calib:
            raise ValueError("--calib is for --bag; a --data folder brings its own calibration")
        frames, _ = frames_of(args)
    return max(group_by_calibration(frames), key=len) if group else frames


def require_one_calibration(frames: list, camera_rig: bool) -> None:
    from kcalib.eval import group_by_calibration

    groups = len(group_by_calibration(frames))
    if groups > 1 and not camera_rig:
        raise ValueError(
            f"--data: the {len(frames)} frames have {groups} different calibrations; give --camera-rig if they are "
            "cameras of one rig around one LiDAR, or --ids to pick frames of one calibration"
        )


def camera_mounts(frames: list):
    from kcalib.refine import camera_rig

    return camera_rig(frames)[0]  # the camera-to-camera transforms, from each camera's calibration


def frame_names(names: list[str], most: int = 8) -> str:
    """``names`` joined by commas, or with more than ``most`` of them the first and last few and how many."""
    if len(names) <= most:
        return ", ".join(names)
    return ", ".join([*names[:3], "...", *names[-2:]]) + f" ({len(names)} frames)"


def leave_out_repeats(frames: list, mounts=None) -> tuple[list, object]:
    """Leave out, and name, the frames whose image nearly repeats an earlier one's of the same camera.

    They are not the independent samples the check's bootstrap takes (see ``kcalib.data.repeated_scenes``). Returns
    the frames kept and their ``mounts`` (``None`` stays ``None``).
    """
    from kcalib.data import repeated_scenes

    later = repeated_scenes(frames, mounts=mounts)
    if not later:
        return frames, mounts
    print(say_repeats([frames[j].name for j in later], len(frames)))
    kept = [i for i in range(len(frames)) if i not in later]
    return [frames[i] for i in kept], None if mounts is None else mounts[kept]


def say_repeats(names: list[str], count: int) -> str:
    """Return the line that names the frames left out because they repeat an earlier frame's scene."""
    return (
        f"{len(names)} of {count} frames show nearly the same image as an earlier one of their camera (the rig "
        f"stood still, or a frame was given twice) and are left out, not being independent samples: "
        f"{frame_names(names)}"
    )


def picture_indices(names: list[str], most: int, first: Sequence[str] = ()) -> list[int]:
    """Return which frames to draw, at most ``most``: those named in ``first``, then others spread evenly."""
    if most < 0:
        raise ValueError(f"--pictures must be >= 0, got {most}")
    chosen = [names.index(name) for name in first if name in names][:most]
    rest = [i for i in range(len(names)) if i not in chosen]
    if most > len(chosen) and rest:
        chosen += [rest[i] for i in evenly_spaced(len(rest), most - len(chosen))]
    return sorted(chosen)


def file_stem(name: str) -> str:
    """Turn a frame name into a file name (KITTI frames are named ``training/000001``)."""
    return name.replace("/", "_").replace("\\", "_")


def write_text(path: Path, text: str, force: bool) -> Path:
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; not overwritten")
    path.write_text(text)
    return path


def write_json(path: Path, payload: dict, force: bool) -> Path:
    import json

    return write_text(path, json.dumps(payload, indent=2), force)


def say_written(paths: Sequence[Path], frame_stems: Sequence[str] = ()) -> str:
    """One line naming the files a command wrote, short enough to read with dozens of frames.

    Files of one folder are listed once, those that differ only in their suffix braced together
    (``T_cam_lidar.{json,yaml,txt}``), and the files that start with a frame's stem (:func:`file_stem`) as one
    pattern per kind of file, ``<frame>_overlay.png``, with how many frames have it.

    Example:
        >>> say_written([Path("out/T.json"), Path("out/T.yaml"), Path("out/a_edges.png"), Path("out/b_edges.png")],
        ...             ["a", "b"])
        'wrote 4 files to out/: T.{json,yaml}; for 2 frames <frame>_edges.png'
    """
    paths = [Path(p) for p in paths]
    folders = {p.parent for p in paths}
    if len(paths) < 2 or len(folders) > 1:
        return "wrote " + ", ".join(str(p) for p in paths)
    stems = sorted(set(frame_stems), key=len, reverse=True)  # "a_b" before "a": the longest prefix is the frame's
    shared: list[str] = []
    per_frame: dict[str, int] = {}
    for p in paths:
        stem = next((s for s in stems if p.name.startswith(s + "_")), None)
        if stem is None:
            shared.append(p.name)
        else:
            pattern = "<frame>" + p.name[len(stem) :]
            per_frame[pattern] = per_frame.get(pattern, 0) + 1
    parts = []
    if shared:
        parts.append(", ".join(_braced(shared)))
    by_count: dict[int, list[str]] = {}
    for pattern, count in per_frame.items():
        by_count.setdefault(count, []).append(pattern)
    for count, patterns in by_count.items():
        parts.append(f"for {count} frame{'s' if count > 1 else ''} " + ", ".join(_braced(patterns)))
    return f"wrote {len(paths)} files to {folders.pop()}/: " + "; ".join(parts)


def _braced(names: Sequence[str]) -> list[str]:
    """``["T.json", "T.yaml", "x.png"]`` -> ``["T.{json,yaml}", "x.png"]``, in the order first seen."""
    suffixes: dict[str, list[str]] = {}
    for name in names:
        stem, dot, suffix = name.rpartition(".")
        if not dot:  # no suffix: the name stands alone
            stem, suffix = name, ""
        suffixes.setdefault(stem, []).append(suffix)
    braced = []
    for stem, found in suffixes.items():
        if found == [""]:
            braced.append(stem)
        elif len(found) == 1:
            braced.append(f"{stem}.{found[0]}")
        else:
            braced.append(f"{stem}.{{{','.join(found)}}}")
    return braced

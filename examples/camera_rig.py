"""Cameras around one LiDAR see translation that a forward camera alone cannot: a simulated comparison.

Four simulated frames are calibrated as one rig twice, from the same seeded +-2 deg / +-10 cm starts:

- **forward**: four forward-looking cameras (the frames as simulated);
- **around**: the same four frames with their LiDAR frames turned by 0, 90, 180 and 270 deg about the vertical, so
  the one shared correction that is forward for the first camera is sideways or backward for the others, as on a
  car with cameras all around (nuScenes).

Both runs go through :func:`kcalib.refine.camera_rig` (the camera-to-camera poses from each frame's calibration) and
``mounts``, as ``kcalib calibrate --data D --camera-rig`` does; the errors are the first camera's extrinsic.

    python examples/camera_rig.py            # 8 starts per arrangement, about 2.5 minutes on 2 cores

With ``--paper-range`` it asks instead what the rotation grid (:func:`kcalib.refine.rotation_grid`, on by default
for cameras that look around) does from the paper's +-10 deg / +-0.25 m without a network: the "around" rigs of
``--scenes`` simulated scenes (seeds ``--seed``, ``--seed + 100``, ...), each from the same starts with the grid off
and on.

    python examples/camera_rig.py --paper-range --scenes 5   # about 12 minutes on 2 cores

A search whose result the frames cannot see the rotation of is restarted from the grid's poses ranked by their
worst frame, ascended together, from the best ends whose rotation the frames see
(:func:`kcalib.refine.calibrate_rig`'s ``veto_restarts``), with the grid among the candidates or not;
``--veto-restarts 0`` shows the grid alone.
"""

from __future__ import annotations

import argparse
import math

import torch

from kcalib.data import Frame, SimulatorConfig, SyntheticFrames
from kcalib.eval import evaluate_rig, format_refine_table
from kcalib.geometry import vec_to_transform
from kcalib.refine import camera_rig
from kcalib.refine.search import VETO_RESTARTS


def turned(frame: Frame, degrees: float, name: str) -> Frame:
    """The frame with its LiDAR frame turned by ``degrees`` about the LiDAR's vertical axis (same camera view)."""
    turn = vec_to_transform(torch.tensor([0.0, 0.0, math.radians(degrees)]), torch.zeros(3))
    points = frame.points.clone()
    points[:, :3] = frame.points[:, :3] @ torch.linalg.inv(turn)[:3, :3].T  # p' = turn^-1 p
    return Frame(frame.image, points, frame.K, frame.T_cam_lidar @ turn, name)  # T' p' = T p


def around_rig(seed: int) -> list[Frame]:
    """Four simulated frames with their LiDAR frames turned by 0, 90, 180 and 270 deg (cameras looking around)."""
    scenes = SyntheticFrames(4, seed=seed, config=SimulatorConfig.kitti_like((188, 621)))
    return [turned(scenes[i], 90.0 * i, f"camera {i}") for i in range(4)]


def compare_grid(samples: int, seed: int, scenes: int, veto_restarts: int = VETO_RESTARTS) -> None:
    """Print the rig results with the rotation grid off and on, per scene and over all of them."""
    totals: dict[str, list[float]] = {"off": [], "on": []}
    never_worse: dict[str, list[float]] = {"off": [], "on": []}
    for k in range(scenes):
        frames = around_rig(seed + 100 * k)
        mounts, _ = camera_rig(frames)
        for label, grid in (("off", 0), ("on", None)):
            report = evaluate_rig(
                frames,
                samples=samples,
                single_frame=False,
                mounts=mounts,
                grid_candidates=grid,
                veto_restarts=veto_restarts,
            )
            s = report.summary["multi_frame"]
            success = s["success_1deg_5cm"]
            totals[label].append(success)
            never_worse[label].append(s["never_worse"])
            print(
                f"scene {seed + 100 * k}, grid {label:>3}: {s['mean_rotation_deg']:.2f} deg / "
                f"{100 * s['mean_translation_m']:.2f} cm (Z {100 * s['z_m']:.2f}), success {success:.0%}, "
                f"never worse {s['never_worse']:.0%}, {report.seconds_per_refinement:.1f} s"
            )
    for label, rates in totals.items():
        kept = never_worse[label]
        print(
            f"all {scenes} scenes, grid {label}: success {sum(rates) / len(rates):.0%}, "
            f"never worse {sum(kept) / len(kept):.0%}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=8, help="seeded starts per arrangement")
    parser.add_argument("--seed", type=int, default=300, help="first simulated scene")
    parser.add_argument("--paper-range", action="store_true", help="the rotation grid off and on, +-10 deg / +-0.25 m")
    parser.add_argument("--scenes", type=int, default=1, help="with --paper-range: simulated rigs, 100 seeds apart")
    parser.add_argument(
        "--veto-restarts",
        type=int,
        default=VETO_RESTARTS,
        help=f"with --paper-range: restarts after a false maximum (default {VETO_RESTARTS}; 0: the grid alone)",
    )
    args = parser.parse_args()
    if args.paper_range:
        compare_grid(args.samples, args.seed, args.scenes, args.veto_restarts)
        return
    scenes = SyntheticFrames(4, seed=args.seed, config=SimulatorConfig.kitti_like((188, 621)))
    for arrangement, step in (("forward", 0.0), ("around", 90.0)):
        frames = [turned(scenes[i], step * i, f"camera {i}") for i in range(4)]
        mounts, _ = camera_rig(frames)
        report = evaluate_rig(frames, samples=args.samples, mounts=mounts, max_rot_deg=2.0, max_trans_m=0.1)
        print(f"=== {arrangement}: 4 cameras, one LiDAR, +-2 deg / +-10 cm")
        print(format_refine_table(report))


if __name__ == "__main__":
    main()
